"""People tracked over frames: position, velocity and their uncertainty, and the approach speed v_h they give.

One constant-velocity Kalman filter per person on the floor plane (x, y of the cluster's centroid in the base
frame): white-noise acceleration `acceleration_noise_mps2`, centroid noise `measurement_noise_m` (`[tracking]` of the
safety config). A cluster updates the track whose prediction lies nearest, within `gate_m`; otherwise it starts a
track with zero velocity and a velocity uncertainty of half ISO 13855's walking speed. Tracks not updated for
`forget_s` are dropped (a person who drops out of every frame is the person memory's, `PersonMemory`).

The tracker is updated only when the fused cloud changed (a frame arrived): a tick re-judging the same cloud must
not count as a second measurement of a person standing still. Pure arithmetic on the caller's `now`; no I/O.

`approach_mps` is v_h's measured part as ISO/TS 15066 defines it, the speed directed toward the robot: the track's
velocity along the line from the person's nearest point to the arm's nearest point, plus `velocity_sigmas` standard
deviations of it, never below the cluster's median Doppler approach (robust to a swinging limb, and immediate when
a walk turns into a run before the filter follows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.safety.config import TrackingConfig
from hil.safety.person import Person
from hil.safety.separation import ArmPose

#: A new track's velocity standard deviation (m/s): half ISO 13855's walking speed, so that a new track's
#: approach (two sigmas) starts at the walking speed; a runner shows in the median Doppler at once.
NEW_TRACK_SIGMA_MPS = 0.8


@dataclass
class Track:
    """One tracked person: state [x, y, vx, vy] (base frame, floor plane) and its covariance."""

    id: int
    state: np.ndarray
    covariance: np.ndarray
    updated_at: float
    updates: int = 1


@dataclass(frozen=True)
class Estimate:
    """What the tracker says about one person now."""

    track: int
    updates: int
    position: np.ndarray          # (2,)
    velocity: np.ndarray          # (2,)
    velocity_sigma_mps: float     # the largest standard deviation of the velocity
    directed_mps: float           # velocity toward the arm (+ approaching)
    approach_mps: float           # v_h's measured part: directed + sigmas, at least the median Doppler approach

    def summary(self) -> dict[str, object]:
        return {"track": self.track, "updates": self.updates, "velocity": np.round(self.velocity, 3).tolist(),
                "sigma_v": round(self.velocity_sigma_mps, 3), "directed_mps": round(self.directed_mps, 3),
                "approach_mps": round(self.approach_mps, 3)}


def _predict(x: np.ndarray, p: np.ndarray, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    dt = max(dt, 0.0)
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    g = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
    return f @ x, f @ p @ f.T + (q * q) * (g @ g.T)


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
                x, _ = _predict(track.state, track.covariance, now - track.updated_at, cfg.acceleration_noise_mps2)
                d = float(np.hypot(*(x[:2] - z)))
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
        r = self.config.measurement_noise_m ** 2
        track = Track(self._next_id, np.array([z[0], z[1], 0.0, 0.0]),
                      np.diag([r, r, NEW_TRACK_SIGMA_MPS ** 2, NEW_TRACK_SIGMA_MPS ** 2]), now)
        self._next_id += 1
        self.tracks.append(track)
        return track

    def _correct(self, track: Track, z: np.ndarray, now: float) -> None:
        x, p = _predict(track.state, track.covariance, now - track.updated_at, self.config.acceleration_noise_mps2)
        h = np.zeros((2, 4))
        h[0, 0] = h[1, 1] = 1.0
        s = h @ p @ h.T + np.eye(2) * self.config.measurement_noise_m ** 2
        k = p @ h.T @ np.linalg.inv(s)
        track.state = x + k @ (z - h @ x)
        track.covariance = (np.eye(4) - k @ h) @ p
        track.updated_at = now
        track.updates += 1

    def _estimate(self, track: Track, person: Person, pose: ArmPose, now: float) -> Estimate:
        x, p = _predict(track.state, track.covariance, now - track.updated_at, self.config.acceleration_noise_mps2)
        toward = nearest_arm_point(pose, person) - person.closest_point
        toward = toward[:2]
        norm = float(np.hypot(*toward))
        u = toward / norm if norm > 1e-9 else np.zeros(2)
        v = x[2:]
        directed = float(v @ u)
        sigma_along = float(math.sqrt(max(u @ p[2:, 2:] @ u, 0.0))) if norm > 1e-9 else \
            float(math.sqrt(max(np.linalg.eigvalsh(p[2:, 2:]).max(), 0.0)))
        sigma = float(math.sqrt(max(np.linalg.eigvalsh(p[2:, 2:]).max(), 0.0)))
        approach = max(0.0, directed + self.config.velocity_sigmas * sigma_along, person.median_approach_mps)
        return Estimate(track.id, track.updates, x[:2].copy(), v.copy(), sigma, directed, approach)


def nearest_arm_point(pose: ArmPose, person: Person) -> np.ndarray:
    """(3,) the point of the arm's nearest capsule axis closest to the person's nearest point."""
    m = pose.names.index(person.nearest_link)
    a, b = pose.start[m], pose.end[m]
    ab = b - a
    denom = float(ab @ ab)
    s = 0.0 if denom <= 0 else min(1.0, max(0.0, float((person.closest_point - a) @ ab) / denom))
    return a + s * ab
