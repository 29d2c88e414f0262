"""The tracker's velocity against the scene's ground truth: how well the path measures a person's speed.

For every decision in the window, every person the path judged with a track (`inputs.persons[].track`, tracked
for `[tracking] min_updates` updates) is matched to the scene's person whose floor centre lies nearest to the
person's closest point (within `MATCH_M`; farther, the track is clutter's or a ghost's and is counted apart). Against
that person's true velocity on the floor (the walk's, `PathState.velocity`):

- the velocity error's RMSE (m/s, both axes) and the RMSE of the directed part (the velocity toward the arm, along
  the direction the track logged, `toward`), which is what enters v_h;
- the coverage: the fraction of estimates whose directed error lies within `velocity_sigmas` of their own stated
  sigma (with 2 sigmas a calibrated filter covers about 95 %); too low means v_h's sigmas promise more than the
  track knows;
- the median stated sigma along `toward`.

Pure arithmetic on the decision log's records and the scene; the judge adds it to its verdict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.scenes.scene import Scene

#: A logged person farther than this from every true person's centre (floor plane) is not matched to anyone.
MATCH_M = 1.0


@dataclass(frozen=True)
class TrackFigures:
    """The tracker's velocity against truth over a window (NaN where nothing was tracked)."""

    estimates: int                # matched, tracked estimates
    unmatched: int                # tracked estimates with no true person near
    rmse_mps: float
    directed_rmse_mps: float
    coverage: float               # fraction with |directed error| <= k sigma
    sigma_p50_mps: float
    sigmas: float                 # k

    def as_dict(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return round(x, 4) if math.isfinite(x) else None
        return {"estimates": self.estimates, "unmatched": self.unmatched, "rmse_mps": r(self.rmse_mps),
                "directed_rmse_mps": r(self.directed_rmse_mps), "coverage": r(self.coverage),
                "sigma_p50_mps": r(self.sigma_p50_mps), "sigmas": self.sigmas}


def track_figures(records: list[dict[str, Any]], scene: Scene, t0: float, sigmas: float) -> TrackFigures:
    """The figures over the decision `records` (with `t`, monotonic) of a scene that started at `t0`."""
    rows = [(r["t"] - t0, p) for r in records for p in (r.get("inputs", {}).get("persons") or [])
            if p.get("tracked") and p.get("track") and "closest_point" in p and "toward" in p["track"]]
    if not rows or not scene.people:
        return TrackFigures(0, len(rows), math.nan, math.nan, math.nan, math.nan, sigmas)
    taus = np.array([tau for tau, _ in rows])
    centres, velocities = [], []
    for person in scene.people:
        _, _, _, states = person.skeletons(taus)
        centres.append(np.array([s.xy for s in states]))
        velocities.append(np.array([s.velocity[:2] for s in states]))
    centre = np.stack(centres)                                     # (people, N, 2)
    truth_v = np.stack(velocities)
    near = np.array([p["closest_point"][:2] for _, p in rows])
    gap = np.linalg.norm(centre - near[None], axis=2)              # (people, N)
    who = gap.argmin(axis=0)
    matched = gap[who, np.arange(len(rows))] <= MATCH_M
    est_v = np.array([p["track"]["velocity"] for _, p in rows])
    toward = np.array([p["track"]["toward"] for _, p in rows])
    sigma = np.array([p["track"]["sigma_v"] for _, p in rows])
    directed = np.array([p["track"]["directed_mps"] for _, p in rows])
    true_v = truth_v[who, np.arange(len(rows))]
    error = (est_v - true_v)[matched]
    directed_error = (directed - np.einsum("ij,ij->i", true_v, toward))[matched]
    n = int(matched.sum())
    if not n:
        return TrackFigures(0, len(rows), math.nan, math.nan, math.nan, math.nan, sigmas)
    return TrackFigures(
        estimates=n, unmatched=len(rows) - n,
        rmse_mps=float(np.sqrt((error ** 2).sum(axis=1).mean())),
        directed_rmse_mps=float(np.sqrt((directed_error ** 2).mean())),
        coverage=float((np.abs(directed_error) <= sigmas * sigma[matched] + 1e-9).mean()),
        sigma_p50_mps=float(np.median(sigma[matched])), sigmas=sigmas)
