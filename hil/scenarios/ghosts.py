"""What the path made of things that are not people, judged from a played scenario's ground truth: its stops for
nobody (a stop or a slowdown whose most constraining "person" lies far from every real body: a ghost, clutter,
leakage) and how often the real person was thin in the fused cloud.

The decision log gives each decision's persons (their nearest points) and mode; the scene gives where everyone
really was at that instant (the recording's `t0` is the scene clock's origin). Nothing here judges safety: that is
`hil.scenarios.judge`'s; these are the figures of the path's productivity against a messy sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.scenarios import logs
from hil.scenarios.world import Recording

#: A constraining person whose nearest point lies farther than this from every real body is nobody.
GHOST_M = 1.0
#: A person is thin in a frame when the fused cloud gives them fewer points than this (the reference's dropout).
THIN_POINTS = 10


@dataclass(frozen=True)
class GhostFigures:
    """A scenario's figures: slowdowns and stops decided for nobody, and the person's thin frames."""

    stops_for_nobody: int            # mode changes into STOP whose constraining person was nobody
    slowdowns_for_nobody: int        # changes into REDUCED (or a lower fraction) for nobody
    frames_with_person: int          # frame decisions while a real person was in the guarded range
    thin_frames: int                 # of them, the real person found with fewer than THIN_POINTS points, or not

    def as_dict(self) -> dict[str, int]:
        return {"stops_for_nobody": self.stops_for_nobody, "slowdowns_for_nobody": self.slowdowns_for_nobody,
                "frames_with_person": self.frames_with_person, "thin_frames": self.thin_frames}


def ghost_figures(recording: Recording, guarded_m: float = 6.0) -> GhostFigures:
    """The figures of one played scenario; `guarded_m` is how far from the arm's base a real person counts."""
    scene = recording.scene
    stops = slows = frames = thin = 0
    previous: tuple[str, float] | None = None
    for r in logs.decisions(recording.decision_log, recording.t0, recording.t_end):
        t = float(r["t"]) - recording.t0
        truth = scene.people_at(t)
        persons: list[dict[str, Any]] = r.get("inputs", {}).get("persons") or []
        mode, fraction = str(r["mode"]), float(r["speed_fraction"])
        if previous is not None and persons and "person" in str(r.get("reason", "")):
            worst = min(persons, key=lambda p: p["separation_m"] - p["s_p"]["s_p_m"])
            # A remembered person (unseen, kept where last seen) is a real one the radars lost, not a ghost.
            if not worst.get("unseen_s") and _is_nobody(np.asarray(worst["closest_point"], float), truth):
                if mode == "STOP" and previous[0] != "STOP":
                    stops += 1
                elif mode != "STOP" and fraction < previous[1] - 1e-9:
                    slows += 1
        previous = (mode, fraction)
        if r.get("event") != "frame":
            continue
        near = [p for p in truth if float(np.linalg.norm(p.centre[:2])) <= guarded_m]
        if not near:
            continue
        frames += 1
        found = [int(p["points"]) for p in persons if not _is_nobody(np.asarray(p["closest_point"], float), near)]
        thin += int(max(found, default=0) < THIN_POINTS)
    return GhostFigures(stops, slows, frames, thin)


def _is_nobody(point: np.ndarray, truth: list) -> bool:
    return all(p.min_distance(point) > GHOST_M for p in truth)
