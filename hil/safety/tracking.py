"""People tracked over frames: position, velocity and their uncertainty, and the approach speed v_h they give.

One constant-velocity Kalman filter per person on the floor plane (x, y of the cluster's centroid in the base
frame): continuous white-noise acceleration of spectral density `acceleration_noise_m2ps3`, centroid noise
`measurement_noise_m` (`[tracking]` of the safety config). The process noise is per unit time, not per update: half
a second adds the same velocity variance to a track updated three times as to one updated ninety times, where noise
added per update (q² dt²) would give the sparse track thirty times more and leave the dense one overconfident.
A cluster updates the track whose prediction lies nearest, within `gate_m`; otherwise it starts a track with zero
velocity and a velocity uncertainty of half ISO 13855's walking speed. Tracks not updated for `forget_s` are dropped
(a person who drops out of every frame is the person memory's, `PersonMemory`).

The tracker is updated only when the fused cloud changed (a frame arrived): a tick re-judging the same cloud must
not count as a second measurement of a person standing still. Pure arithmetic on the caller's `now`; no I/O.

`approach_mps` is v_h's measured part as ISO/TS 15066 defines it, the speed directed toward the robot: the track's
velocity along the line from the person's nearest point to the arm's nearest point, plus `velocity_sigmas` standard
deviations of it, never below the median Doppler approach of a cluster of `DOPPLER_MIN_POINTS` or more (robust to a
swinging limb, and immediate when a walk turns into a run before the filter follows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.safety.config import TrackingConfig
from hil.safety.person import Person
from hil.safety.separation import ArmPose

#: The cluster's median Doppler counts toward v_h only for a cluster of at least this many points: a few points split
#: off a walking body are a swinging limb (2-3 m/s), whose reach C holds, not the body's approach.
DOPPLER_MIN_POINTS = 8
#: A new track's velocity standard deviation (m/s): half ISO 13855's walking speed, so that a new track's
#: approach (two sigmas) starts at the walking speed; a runner shows in the median Doppler at once.
NEW_TRACK_SIGMA_MPS = 0.8


@dataclass
class Track:
    """One tracked person: position and velocity on the floor plane (base frame) and their covariance.

    Both axes run the same constant-velocity model with the same noises from the same start, so their 2x2
    covariances (position, velocity) are equal: one is kept, `pp`, `pv`, `vv` (m², m²/s, m²/s²)."""

    id: int
    position: np.ndarray          # (2,)
    velocity: np.ndarray          # (2,)
    pp: float
    pv: float
    vv: float
    updated_at: float
    updates: int = 1

    def predicted(self, t: float, q: float) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """(position, velocity, pp, pv, vv) predicted to `t` with white-noise acceleration of spectral density `q`
        (m²/s³)."""
        dt = max(t - self.updated_at, 0.0)
        pp = self.pp + 2 * dt * self.pv + dt * dt * self.vv + q * dt ** 3 / 3
        pv = self.pv + dt * self.vv + q * dt * dt / 2
        vv = self.vv + q * dt
        return self.position + self.velocity * dt, self.velocity, pp, pv, vv


@dataclass(frozen=True)
class Estimate:
    """What the tracker says about one person now."""

    track: int
    updates: int
    position: np.ndarray          # (2,)
    velocity: np.ndarray          # (2,)
    velocity_sigma_mps: float     # the velocity's standard deviation (the same along every direction)
    directed_mps: float           # velocity toward the arm (+ approaching)
    approach_mps: float           # v_h's measured part: directed + sigmas, at least the median Doppler approach

    def summary(self) -> dict[str, object]:
        return {"track": self.track, "updates": self.updates, "velocity": np.round(self.velocity, 3).tolist(),
                "sigma_v": round(self.velocity_sigma_mps, 3), "directed_mps": round(self.directed_mps, 3),
                "approach_mps": round(self.approach_mps, 3)}


class Tracker:
    """Tracks of the persons the detector finds, frame after frame."""

    def __init__(self, config: TrackingConfig) -> None:
        self.config = config
        self.tracks: list[Track] = []
        self._next_id = 0

    def update(self, now: float, persons: tuple[Person, ...], pose: ArmPose, *,
               measured: bool) -> list[Estimate | None]:
        """An estimate per person in `persons` (None for one remembered but unseen); `measured`: the persons come
        from a cloud that changed since the last update."""
        cfg = self.config
        self.tracks = [t for t in self.tracks if now - t.updated_at <= cfg.forget_s]
        out: list[Estimate | None] = []
        free = list(self.tracks)
        for person in persons:
            if person.unseen_s > 0:
                out.append(None)
                continue
            z = np.asarray(person.centroid[:2], float)
            best, best_d = None, math.inf
            for track in free:
                dt = max(now - track.updated_at, 0.0)
                d = float(math.hypot(*(track.position + track.velocity * dt - z)))
                if d < best_d:
                    best, best_d = track, d
            if best is not None and best_d <= cfg.gate_m:
                free.remove(best)
                if measured and now > best.updated_at:
                    self._correct(best, z, now)
                track = best
            else:
                track = self._start(z, now)
            out.append(self._estimate(track, person, pose, now))
        return out

    def _start(self, z: np.ndarray, now: float) -> Track:
        track = Track(self._next_id, z.copy(), np.zeros(2), self.config.measurement_noise_m ** 2, 0.0,
                      NEW_TRACK_SIGMA_MPS ** 2, now)
        self._next_id += 1
        self.tracks.append(track)
        return track

    def _correct(self, track: Track, z: np.ndarray, now: float) -> None:
        x, v, pp, pv, vv = track.predicted(now, self.config.acceleration_noise_m2ps3)
        s = pp + self.config.measurement_noise_m ** 2
        k_p, k_v = pp / s, pv / s
        innovation = z - x
        track.position = x + k_p * innovation
        track.velocity = v + k_v * innovation
        track.pp, track.pv, track.vv = (1 - k_p) * pp, (1 - k_p) * pv, vv - k_v * pv
        track.updated_at = now
        track.updates += 1

    def _estimate(self, track: Track, person: Person, pose: ArmPose, now: float) -> Estimate:
        x, v, _, _, vv = track.predicted(now, self.config.acceleration_noise_m2ps3)
        toward = (nearest_arm_point(pose, person) - person.closest_point)[:2]
        norm = float(math.hypot(*toward))
        directed = float(v @ toward) / norm if norm > 1e-9 else float(math.hypot(*v))
        sigma = math.sqrt(max(vv, 0.0))
        doppler = person.median_approach_mps if person.points >= DOPPLER_MIN_POINTS else 0.0
        approach = max(0.0, directed + self.config.velocity_sigmas * sigma, doppler)
        return Estimate(track.id, track.updates, x, v.copy(), sigma, directed, approach)


def nearest_arm_point(pose: ArmPose, person: Person) -> np.ndarray:
    """(3,) the point of the arm's nearest capsule axis closest to the person's nearest point."""
    m = pose.names.index(person.nearest_link)
    a, b = pose.start[m], pose.end[m]
    ab = b - a
    denom = float(ab @ ab)
    s = 0.0 if denom <= 0 else min(1.0, max(0.0, float((person.closest_point - a) @ ab) / denom))
    return a + s * ab
