"""The restart interlock: a person the path lost near the arm stays a person there until evidence clears them.

With clutterRemoval on, a person standing perfectly still gives the radars nothing (no Doppler, no point), so the
zone looking empty is no evidence that it is. The person memory (`hil.safety.person.PersonMemory`) bridges a person
dropping out of a few frames; when it forgets someone (`PersonMemory.expired`) who was last seen within
`latch_range_m` of the arm (`[restart] latch_range_m`, raised to the S_p the arm at full speed owes a person
standing there when that is more), alone (not a cluster split off another body), this holds them: where they were
last seen, re-judged against the arm at every decision, standing still (approach 0, so the walking-speed floor of
S_p applies), with no time limit. Evidence clears a held person, never time:

- seen again: a person found who accounts for nobody the memory remembers (`PersonMemory.new`: someone who starts
  to move where they stood) within `claim_radius_m` of where a held person was last seen, on the floor, is them; the
  tracker carries them from there, and one seen leaving is forgotten as any walker is. Each new person accounts
  for one held person, the nearest first;
- a reset (`reset`, with `[restart] reset = true`): an operator who overlooks the zone confirms it empty, as at a
  manual-restart cell; every held person is cleared.

Every clearance is kept (`cleared`: who, when lost, when and by what evidence) for the decision log. Pure
arithmetic on the caller's `now`; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.safety.config import RestartConfig
from hil.safety.person import Person, Sighting, rejudged
from hil.safety.separation import ArmPose

#: Clearances kept for the decision log (the newest).
CLEARANCES_KEPT = 16


@dataclass(frozen=True)
class Held:
    """A person the interlock holds: as last seen, and when the memory forgot them."""

    sighting: Sighting
    held_at: float

    @property
    def where(self) -> list[float]:
        return np.round(self.sighting.person.centroid[:2], 3).tolist()


@dataclass(frozen=True)
class Clearance:
    """How a held person was cleared."""

    where: list[float]            # floor position where last seen
    lost_at: float                # last seen (monotonic)
    held_at: float
    cleared_at: float
    evidence: str                 # "seen again" or "reset"
    by: list[float] | None = None  # seen again: where the person was found

    def summary(self) -> dict[str, object]:
        out: dict[str, object] = {"where": self.where, "lost_at": round(self.lost_at, 4),
                                  "held_at": round(self.held_at, 4), "cleared_at": round(self.cleared_at, 4),
                                  "evidence": self.evidence}
        if self.by is not None:
            out["by"] = self.by
        return out


class RestartInterlock:
    """Holds the persons lost near the arm until evidence clears them; see the module docstring."""

    def __init__(self, config: RestartConfig, latch_range_m: float | None = None) -> None:
        self.config = config
        self.latch_range_m = config.latch_range_m if latch_range_m is None else latch_range_m
        self.held: list[Held] = []
        self.cleared: list[Clearance] = []

    def update(self, now: float, expired: tuple[Sighting, ...], new: tuple[Person, ...],
               pose: ArmPose) -> tuple[Person, ...]:
        """Hold the persons the memory just forgot near the arm, clear the held ones found again among `new`, and
        return those still held, judged against `pose` (unseen since last seen, `held`)."""
        cfg = self.config
        if cfg.interlock:
            for sighting in expired:
                near = min(sighting.person.separation_m, rejudged(sighting.person, 1.0, pose).separation_m)
                if sighting.alone and near <= self.latch_range_m:
                    self.held.append(Held(sighting, now))
        if self.held and new:
            self._claim(now, new)
        return tuple(sorted((rejudged(h.sighting.person, max(now - h.sighting.t, 1e-6), pose, held=True)
                             for h in self.held), key=lambda p: p.separation_m))

    def reset(self, now: float) -> list[Clearance]:
        """A reset action: every held person cleared (none when `[restart] reset` is false)."""
        if not self.config.reset:
            return []
        out = [self._clear(h, now, "reset") for h in self.held]
        self.held = []
        return out

    def summary(self) -> dict[str, object]:
        return {"held": [{"where": h.where, "lost_at": round(h.sighting.t, 4), "held_at": round(h.held_at, 4)}
                         for h in self.held],
                "cleared": [c.summary() for c in self.cleared[-4:]]}

    def _claim(self, now: float, new: tuple[Person, ...]) -> None:
        radius = self.config.claim_radius_m
        pairs = sorted((d, i, j) for i, h in enumerate(self.held) for j, p in enumerate(new)
                       if (d := float(np.linalg.norm((p.centroid - h.sighting.person.centroid)[:2]))) <= radius)
        taken_held: set[int] = set()
        taken_new: set[int] = set()
        for _, i, j in pairs:
            if i in taken_held or j in taken_new:
                continue
            taken_held.add(i)
            taken_new.add(j)
            self._clear(self.held[i], now, "seen again", by=np.round(new[j].centroid[:2], 3).tolist())
        self.held = [h for i, h in enumerate(self.held) if i not in taken_held]

    def _clear(self, held: Held, now: float, evidence: str, *, by: list[float] | None = None) -> Clearance:
        c = Clearance(held.where, held.sighting.t, held.held_at, now, evidence, by)
        self.cleared = [*self.cleared[-(CLEARANCES_KEPT - 1):], c]
        return c
