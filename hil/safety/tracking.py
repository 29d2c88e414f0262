"""People tracked over frames: position, velocity and their uncertainty, and the approach speed v_h they give.

One constant-velocity Kalman filter per person on the floor plane, state (x, y, vx, vy) in the base frame with its
full covariance: continuous white-noise acceleration of spectral density `acceleration_noise_m2ps3`. Each frame
that saw the person gives two kinds of measurement (`[tracking]` of the safety config):

- the cluster's floor centroid, noise `measurement_noise_m` (a sparse cluster's centroid wanders by about that);
- with `doppler` on, each module's Doppler look (`hil.safety.person.DopplerLook`): the body's mean radial speed
  along that module's mean line of sight, r = u . v with u the line of sight's floor part, noise
  `doppler_noise_mps`. The radar measures velocity directly, so the velocity along each line of sight settles
  within a few frames to what the Doppler gives; across it the centroid still carries it. A look whose innovation
  lies beyond `DOPPLER_GATE_SIGMAS` of its prediction is left out (a stray's Doppler, or the track of someone
  else) and counted.

The process noise is per unit time, not per update: half a second adds the same velocity variance to a track updated
three times as to one updated ninety times. A cluster updates the track whose prediction lies nearest, within
`gate_m`; otherwise it starts a track with zero velocity and a velocity uncertainty of half ISO 13855's walking
speed. Tracks not updated for `forget_s` are dropped (a person who drops out of every frame is the person memory's,
`PersonMemory`).

The tracker is updated only when the fused cloud changed (a frame arrived): a tick re-judging the same cloud must
not count as a second measurement of a person standing still. Pure arithmetic on the caller's `now`; no I/O.

`approach_mps` is v_h's measured part as ISO/TS 15066 defines it, the speed directed toward the robot: the track's
velocity along the line from the person's nearest point to the arm's nearest point, plus `velocity_sigmas` standard
deviations of the velocity along that line, never below the median Doppler approach of a cluster of
`DOPPLER_MIN_POINTS` or more (robust to a swinging limb, and immediate when a walk turns into a run before the
filter follows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.safety.config import TrackingConfig
from hil.safety.person import DopplerLook, Person
from hil.safety.separation import ArmPose

#: The cluster's median Doppler counts toward v_h only for a cluster of at least this many points: a few points split
#: off a walking body are a swinging limb (2-3 m/s), whose reach C holds, not the body's approach.
DOPPLER_MIN_POINTS = 8
#: A new track's velocity standard deviation (m/s): half ISO 13855's walking speed, so that a new track's
#: approach (two sigmas) starts at the walking speed; a runner shows in the median Doppler at once.
NEW_TRACK_SIGMA_MPS = 0.8
#: A Doppler look is left out when its innovation exceeds this many of its predicted standard deviations.
DOPPLER_GATE_SIGMAS = 4.0


Matrix = list[list[float]]


@dataclass
class Track:
    """One tracked person: the state (x, y, vx, vy) on the floor plane (base frame) and its covariance, as plain
    floats (a 4-state filter in numpy spends its time in the calls, not the arithmetic)."""

    id: int
    state: list[float]            # x, y, vx, vy
    cov: Matrix                   # 4 x 4
    updated_at: float
    updates: int = 1
    doppler_looks: int = 0        # looks taken
    doppler_rejected: int = 0     # looks left out by the gate

    def predicted(self, t: float, q: float) -> tuple[list[float], Matrix]:
        """(state, covariance) predicted to `t` with white-noise acceleration of spectral density `q` (m²/s³):
        F P F^T + Q with F = [[I, dt I], [0, I]]."""
        dt = max(t - self.updated_at, 0.0)
        x0, x1, v0, v1 = self.state
        p = [row[:] for row in self.cov]
        for j in range(4):                       # F P: the position rows gain dt x the velocity rows
            p[0][j] += dt * p[2][j]
            p[1][j] += dt * p[3][j]
        for row in p:                            # (F P) F^T: the same for the columns
            row[0] += dt * row[2]
            row[1] += dt * row[3]
        qp, qc, qv = q * dt ** 3 / 3, q * dt * dt / 2, q * dt
        p[0][0] += qp
        p[1][1] += qp
        p[2][2] += qv
        p[3][3] += qv
        p[0][2] += qc
        p[2][0] += qc
        p[1][3] += qc
        p[3][1] += qc
        return [x0 + dt * v0, x1 + dt * v1, v0, v1], p


def _scalar_update(x: list[float], p: Matrix, h: tuple[float, ...], z: float, r: float) -> None:
    """Update (x, p) in place by the scalar measurement z = h . x + noise of variance r (> 0)."""
    ph = [sum(p[i][j] * h[j] for j in range(4)) for i in range(4)]
    spread = sum(h[i] * ph[i] for i in range(4)) + r
    innovation = z - sum(h[i] * x[i] for i in range(4))
    for i in range(4):
        gain = ph[i] / spread
        x[i] += gain * innovation
        for j in range(4):
            p[i][j] -= gain * ph[j]


def _sigmas_of(p: Matrix, h: tuple[float, ...], r: float) -> float:
    """The standard deviation of h . x + noise of variance r under covariance p."""
    return math.sqrt(max(sum(h[i] * p[i][j] * h[j] for i in range(4) for j in range(4)) + r, 0.0))


@dataclass(frozen=True)
class Estimate:
    """What the tracker says about one person now."""

    track: int
    updates: int
    position: np.ndarray          # (2,)
    velocity: np.ndarray          # (2,)
    velocity_sigma_mps: float     # the velocity's standard deviation along `toward`
    directed_mps: float           # velocity toward the arm (+ approaching)
    approach_mps: float           # v_h's measured part: directed + sigmas, at least the median Doppler approach
    toward: np.ndarray            # (2,) unit: from the person toward the arm
    doppler_looks: int            # Doppler looks the track took so far, and left out
    doppler_rejected: int

    def summary(self) -> dict[str, object]:
        return {"track": self.track, "updates": self.updates, "velocity": np.round(self.velocity, 3).tolist(),
                "sigma_v": round(self.velocity_sigma_mps, 3), "directed_mps": round(self.directed_mps, 3),
                "approach_mps": round(self.approach_mps, 3), "toward": np.round(self.toward, 3).tolist(),
                "doppler": [self.doppler_looks, self.doppler_rejected]}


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
                x0, x1, v0, v1 = track.state
                d = math.hypot(x0 + v0 * dt - float(z[0]), x1 + v1 * dt - float(z[1]))
                if d < best_d:
                    best, best_d = track, d
            if best is not None and best_d <= cfg.gate_m:
                free.remove(best)
                if measured and now > best.updated_at:
                    self._correct(best, z, now, person.doppler)
                track = best
            else:
                track = self._start(z, now)
            out.append(self._estimate(track, person, pose, now))
        return out

    def _start(self, z: np.ndarray, now: float) -> Track:
        c, v = self.config.measurement_noise_m ** 2, NEW_TRACK_SIGMA_MPS ** 2
        cov = [[c, 0.0, 0.0, 0.0], [0.0, c, 0.0, 0.0], [0.0, 0.0, v, 0.0], [0.0, 0.0, 0.0, v]]
        track = Track(self._next_id, [float(z[0]), float(z[1]), 0.0, 0.0], cov, now)
        self._next_id += 1
        self.tracks.append(track)
        return track

    def _correct(self, track: Track, z: np.ndarray, now: float, looks: tuple[DopplerLook, ...]) -> None:
        cfg = self.config
        x, p = track.predicted(now, cfg.acceleration_noise_m2ps3)
        r_c = cfg.measurement_noise_m ** 2
        _scalar_update(x, p, (1.0, 0.0, 0.0, 0.0), float(z[0]), r_c)     # the centroid, one axis at a time
        _scalar_update(x, p, (0.0, 1.0, 0.0, 0.0), float(z[1]), r_c)     # (its noise is independent per axis)
        if cfg.doppler:
            r = cfg.doppler_noise_mps ** 2
            for look in looks:
                h = (0.0, 0.0, float(look.los_xy[0]), float(look.los_xy[1]))
                predicted = h[2] * x[2] + h[3] * x[3]
                if abs(look.radial_mps - predicted) > DOPPLER_GATE_SIGMAS * _sigmas_of(p, h, r):
                    track.doppler_rejected += 1
                    continue
                _scalar_update(x, p, h, look.radial_mps, r)
                track.doppler_looks += 1
        for i in range(4):                       # keep it symmetric against rounding
            for j in range(i):
                p[i][j] = p[j][i] = (p[i][j] + p[j][i]) / 2
        track.state, track.cov = x, p
        track.updated_at = now
        track.updates += 1

    def _estimate(self, track: Track, person: Person, pose: ArmPose, now: float) -> Estimate:
        x, p = track.predicted(now, self.config.acceleration_noise_m2ps3)
        v = np.array(x[2:])
        toward = (nearest_arm_point(pose, person) - person.closest_point)[:2]
        norm = float(math.hypot(*toward))
        if norm > 1e-9:
            unit = toward / norm
            directed = float(v @ unit)
            sigma = _sigmas_of(p, (0.0, 0.0, float(unit[0]), float(unit[1])), 0.0)
        else:                                   # on top of the arm: any direction is toward it
            unit = np.zeros(2)
            directed = float(math.hypot(*v))
            sigma = math.sqrt(max(float(np.linalg.eigvalsh(np.array(p)[2:, 2:])[-1]), 0.0))
        doppler = person.median_approach_mps if person.points >= DOPPLER_MIN_POINTS else 0.0
        approach = max(0.0, directed + self.config.velocity_sigmas * sigma, doppler)
        return Estimate(track.id, track.updates, np.array(x[:2]), v, sigma, directed, approach, unit,
                        track.doppler_looks, track.doppler_rejected)


def nearest_arm_point(pose: ArmPose, person: Person) -> np.ndarray:
    """(3,) the point of the arm's nearest capsule axis closest to the person's nearest point."""
    m = pose.names.index(person.nearest_link)
    a, b = pose.start[m], pose.end[m]
    ab = b - a
    denom = float(ab @ ab)
    s = 0.0 if denom <= 0 else min(1.0, max(0.0, float((person.closest_point - a) @ ab) / denom))
    return a + s * ab
