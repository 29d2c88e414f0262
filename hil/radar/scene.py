"""The world the emulated radars see: people walking paths, static clutter, and the ground truth of both.

Frames. The world frame is the robot's base frame (z up, the floor at z = 0). A module's pose in the world is
`flange_pose(t) @ board.ring.ring_to_flange() @ slot.extrinsic()`, where a `PoseSource` gives the tool flange's pose
at monotonic time t (`JointStatePose` follows a moving arm's joint state). `StaticPose()` is the default: the flange 1.0 m above the floor at (0.5, 0, 1.0) with the tool
pointing down, so the ring is level at 1.045 m, slot 0 looks along +x, and slot k looks 60·k degrees clockwise from it
seen from above (slot 3 looks along -x). Scene time is seconds since the scene's `t0`, a `time.monotonic()` value
that a child process is handed, so every process agrees on where everyone is.

People. A person is a body of capsules (torso, head, two arms, two thighs, two shanks) whose gait follows the distance
walked along a path: legs and arms swing, the hips bob, the chest breathes with a heartbeat pulse on top (the
velocity spikes of about 0.15 m/s a standing person shows), and the body sways slowly about the ankles. Paths:
`BackAndForth` (pass-by, approach-and-leave) and `FigureEight` (the double figure-eight of 10 s laps) repeat;
`Standing`, `Route` (waypoints with waits) and `Intrusions` serve the scenarios.

What a radar reports. `Scene.detections` samples each body's surface, keeps what faces the module and lies in its
field of view, and groups the echoes into the firmware's range-Doppler cells: range quantised to the range bin,
radial velocity (relative to the moving module) quantised to the Doppler bin and aliased into ±v_max, angles
quantised to the angle-FFT grid, with noise before each quantisation. Echo power follows the radar equation (1/R^4,
-40 log10 R dB) and fluctuates frame to frame, a cell is detected when its SNR passes the CFAR threshold, a cell's
strongest angle gives a point (and, with multiObjBeamForming, a second angle as strong as its threshold).
clutterRemoval subtracts each range bin's mean over the frame: static clutter vanishes, and a slow reflector keeps
only what changes over the frame (`clutter_removed`). Occasional false detections appear; the cfarFovCfg and
aoaFovCfg windows, the max range and the firmware's point limit apply. The body is seen by its front surface, never
its centre. A scene may also hold the arm the ring rides on
(`ArmReflector`): its links reflect like any surface, so the safety path meets its own arm. Everything is vectorised
with numpy.

This module knows geometry and radar physics; it knows nothing of ports, frames on the wire or the CLI.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from hil.errors import InputError
from hil.radar.derived import MAX_POINTS     # the demo's output limit of detected points per frame
from hil.robot.kinematics import ArmModel, forward

if TYPE_CHECKING:
    from hil.radar.config import Subframe

#: SNR of the echo of a 1 m² reflector at 1 m, seen at boresight; sets the whole link budget.
REFERENCE_SNR_DB = 57.0
#: How directional a body's reflection is: power ∝ cos^k of the angle between the surface normal and the radar.
SPECULAR_EXPONENT = 4
#: The CFAR noise estimate the firmware reports in side info, in dB.
NOISE_FLOOR_DB = 52.0
_FD_STEP_S = 1e-3          # finite-difference step for surface velocities
_DB_PER_Q9 = 20.0 * math.log10(2.0) / 512.0   # profiles: Q9 log2 magnitude -> dB


# ---------------------------------------------------------------------------------------------------------- poses
class PoseSource(Protocol):
    """Where the robot's tool flange is: a 4x4 flange -> world transform at monotonic time t.

    The emulator asks for the instant a frame's chirps begin, a few milliseconds before it comes (it computes the
    frame ahead), and 2.5 ms either side of it for the module's own velocity: a live source (the UR emulator's
    state) answers with its latest pose, or extrapolates."""

    def flange_pose(self, t: float) -> np.ndarray: ...


#: The default flange pose: 1.0 m up at x = 0.5 m, tool pointing down; slot 0 of the ring then looks along +x.
DEFAULT_FLANGE_POSE = np.array([
    [0.0, -1.0, 0.0, 0.5],
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 1.0],
    [0.0, 0.0, 0.0, 1.0],
])


@dataclass(frozen=True)
class StaticPose:
    """A flange that does not move (default: `DEFAULT_FLANGE_POSE`)."""

    matrix: np.ndarray = field(default_factory=lambda: DEFAULT_FLANGE_POSE.copy())

    def flange_pose(self, t: float) -> np.ndarray:
        return self.matrix


JointState = tuple[Sequence[float], Sequence[float], float]     # q [rad], qd [rad/s], when it held (monotonic s)


class JointStatePose:
    """The flange of an arm that moves: forward kinematics of a live joint state (`state()` gives the newest q, qd
    and the monotonic time it held, e.g. from the robot's RTDE stream), extrapolated with qd to the instant asked,
    at most `horizon_s` either way (beyond that the state is too old to extrapolate from). So a frame's chirps see
    the arm where it is then, and the module's finite-difference velocity is the arm's own. `joints(t)` gives q and
    qd at t for whatever else follows the arm (`ArmReflector`)."""

    def __init__(self, arm: ArmModel, state: Callable[[], JointState | None], *, horizon_s: float = 0.05) -> None:
        self.arm = arm
        self.state = state
        self.horizon_s = horizon_s

    def joints(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        held = self.state()
        if held is None:
            raise InputError("no joint state yet: the arm's pose is unknown")
        q, qd, at = held
        qd = np.asarray(qd, float)
        dt = min(max(t - at, -self.horizon_s), self.horizon_s)
        return np.asarray(q, float) + qd * dt, qd

    def flange_pose(self, t: float) -> np.ndarray:
        return forward(self.arm, self.joints(t)[0])


# ---------------------------------------------------------------------------------------------------------- paths
@dataclass(frozen=True)
class PathState:
    """Where a walker is on its path: floor position, heading (rad, from +x), distance walked so far, speed."""

    xy: np.ndarray
    heading_rad: float
    walked_m: float
    speed_mps: float

    @property
    def velocity(self) -> np.ndarray:
        """(3,) the walker's velocity along the path [m/s]."""
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad), 0.0]) * self.speed_mps


class Path(Protocol):
    def at(self, t: float) -> PathState: ...


@dataclass(frozen=True)
class Standing:
    """Standing still at `xy`, facing `facing_rad` (from +x, counter-clockwise)."""

    xy: tuple[float, float]
    facing_rad: float = math.pi

    def at(self, t: float) -> PathState:
        return PathState(np.asarray(self.xy, float), self.facing_rad, 0.0, 0.0)


@dataclass(frozen=True)
class BackAndForth:
    """From `start` to `end` at `speed_mps`, back at `return_speed_mps` (default the same), pausing `dwell_s` at
    each end; repeats forever. A pass-by runs across the robot's view, an approach runs toward it."""

    start: tuple[float, float]
    end: tuple[float, float]
    speed_mps: float = 1.2
    return_speed_mps: float | None = None
    dwell_s: float = 0.0

    def __post_init__(self) -> None:
        if self.speed_mps <= 0 or (self.return_speed_mps is not None and self.return_speed_mps <= 0):
            raise ValueError("speeds must be positive")
        if self.length_m <= 0:
            raise ValueError("start and end must differ")

    @property
    def length_m(self) -> float:
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    @property
    def period_s(self) -> float:
        back = self.return_speed_mps or self.speed_mps
        return self.length_m / self.speed_mps + self.length_m / back + 2 * self.dwell_s

    def at(self, t: float) -> PathState:
        a, b = np.asarray(self.start, float), np.asarray(self.end, float)
        d = self.length_m
        out_s, back_v = d / self.speed_mps, self.return_speed_mps or self.speed_mps
        back_s = d / back_v
        laps, tau = divmod(t, self.period_s)
        walked = laps * 2 * d
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        if tau < out_s:
            return PathState(a + (b - a) * (tau / out_s), heading, walked + tau * self.speed_mps, self.speed_mps)
        tau -= out_s
        walked += d
        if tau < self.dwell_s:
            return PathState(b.copy(), heading, walked, 0.0)
        tau -= self.dwell_s
        heading += math.pi
        if tau < back_s:
            return PathState(b + (a - b) * (tau / back_s), heading, walked + tau * back_v, back_v)
        return PathState(a.copy(), heading, walked + d, 0.0)


class FigureEight:
    """A figure-eight (lemniscate of Gerono) around `centre`: `length_m` along `axis_rad` (toward and away from the
    robot when the axis points at it), `width_m` across, one lap of both loops every `lap_s` seconds."""

    def __init__(self, centre: tuple[float, float], *, length_m: float = 2.4, width_m: float = 1.6,
                 axis_rad: float = 0.0, lap_s: float = 10.0) -> None:
        self.centre, self.length_m, self.width_m = np.asarray(centre, float), length_m, width_m
        self.axis_rad, self.lap_s = axis_rad, lap_s
        theta = np.linspace(0.0, 2 * math.pi, 2049)
        xy = self._curve(theta)
        steps = np.hypot(*np.diff(xy, axis=0).T)
        self._theta, self._walked = theta, np.concatenate([[0.0], np.cumsum(steps)])
        self.lap_length_m = float(self._walked[-1])

    def _curve(self, theta: np.ndarray) -> np.ndarray:
        u = 0.5 * self.length_m * np.sin(theta)
        v = 0.5 * self.width_m * np.sin(theta) * np.cos(theta) * 2.0
        c, s = math.cos(self.axis_rad), math.sin(self.axis_rad)
        return self.centre + np.stack([u * c - v * s, u * s + v * c], axis=-1)

    def at(self, t: float) -> PathState:
        laps, tau = divmod(t, self.lap_s)
        theta = 2 * math.pi * tau / self.lap_s
        xy = self._curve(np.array([theta, theta + 1e-4]))
        step = xy[1] - xy[0]
        dtheta_dt = 2 * math.pi / self.lap_s
        speed = float(np.hypot(*step)) / 1e-4 * dtheta_dt
        walked = laps * self.lap_length_m + float(np.interp(theta, self._theta, self._walked))
        return PathState(xy[0], math.atan2(step[1], step[0]), walked, speed)


class Route:
    """A walk through waypoints: from `start`, each leg `(to, speed_mps, wait_s)` walks straight to `to` at that
    speed and stands there `wait_s` (a leg to where the walker already is only waits). Before time 0 the walker
    stands at `start`; after the last leg, at its end, or follows `then` from that path's time 0 (which should begin
    where the route ends). Scenarios use it to bring a person in from outside the guarded zone."""

    def __init__(self, start: tuple[float, float], legs: Sequence[tuple[tuple[float, float], float, float]], *,
                 then: Path | None = None) -> None:
        self.start = np.asarray(start, float)
        self.then = then
        self._segments: list[tuple[float, float, np.ndarray, np.ndarray, float, float]] = []
        t, walked, here, heading = 0.0, 0.0, self.start, 0.0
        for to, speed, wait in legs:
            to = np.asarray(to, float)
            length = float(np.hypot(*(to - here)))
            if length > 0:
                if speed <= 0:
                    raise ValueError("a leg that walks needs a positive speed")
                heading = math.atan2(to[1] - here[1], to[0] - here[0])
                self._segments.append((t, t + length / speed, here, to, heading, walked))
                t, walked = t + length / speed, walked + length
            if wait > 0:
                self._segments.append((t, t + wait, to, to, heading, walked))
                t += wait
            here = to
        self.duration_s = t
        self._end = (here, heading, walked)

    def at(self, t: float) -> PathState:
        if t < 0 or not self._segments:
            heading = self._segments[0][4] if self._segments else 0.0
            return PathState(self.start.copy(), heading, 0.0, 0.0)
        for t_a, t_b, a, b, heading, walked in self._segments:
            if t < t_b:
                span = t_b - t_a
                f = (t - t_a) / span if span > 0 else 0.0
                length = float(np.hypot(*(b - a)))
                return PathState(a + (b - a) * f, heading, walked + f * length, length / span if length else 0.0)
        if self.then is not None:
            state = self.then.at(t - self.duration_s)
            return PathState(state.xy, state.heading_rad, self._end[2] + state.walked_m, state.speed_mps)
        here, heading, walked = self._end
        return PathState(here.copy(), heading, walked, 0.0)


@dataclass(frozen=True)
class Intrusions:
    """Into view and out of it again, over and over: walking to and fro between `near` and `nearer` for `in_s`,
    then gone to `away` (out of the radars' reach) for `out_s` - a person stepping out from behind cover and back.
    Each entry is an intrusion whose first frame a stop-latency measurement can start from."""

    away: tuple[float, float]
    near: tuple[float, float]
    nearer: tuple[float, float]
    in_s: float = 0.8
    out_s: float = 1.2
    speed_mps: float = 1.3

    def at(self, t: float) -> PathState:
        tau = t % (self.in_s + self.out_s)
        if tau >= self.in_s:
            return PathState(np.asarray(self.away, float), math.pi, 0.0, 0.0)
        return BackAndForth(self.near, self.nearer, speed_mps=self.speed_mps).at(tau)


# ---------------------------------------------------------------------------------------------------------- bodies
PART_NAMES = ("torso", "head", "left_arm", "right_arm", "left_thigh", "right_thigh", "left_shank", "right_shank")


@dataclass(frozen=True)
class Body:
    """Body measurements of a person of `height_m` (segment lengths scale with height) and the reflectivity."""

    height_m: float = 1.75
    torso_radius_m: float = 0.14
    torso_forward_m: float = 0.06        # the torso's axis lies this far ahead of the spine (the skeleton)
    head_radius_m: float = 0.10
    arm_radius_m: float = 0.045
    thigh_radius_m: float = 0.075
    shank_radius_m: float = 0.055
    rcs_m2: float = 1.0                  # the whole body's radar cross-section at 60 GHz
    breath_amplitude_m: float = 0.005    # chest excursion of breathing, 0.25 Hz
    breath_period_s: float = 4.0
    heartbeat_peak_mps: float = 0.15     # chest surface speed at the peak of a heartbeat pulse
    heartbeat_period_s: float = 0.9
    # Postural sway of quiet standing: the body leans about the ankles, this far at the top of the head, in two slow
    # components (0.2 and 0.55 Hz); its peak speed, about 4 cm/s at the head, is what keeps a person standing still
    # visible through clutterRemoval (the reference rig saw at least 8 points per frame on a standing person).
    sway_m: float = 0.02


@dataclass(frozen=True)
class Capsule:
    """A body part: the points within `radius_m` of the segment a-b (a sphere when a == b)."""

    name: str
    a: np.ndarray
    b: np.ndarray
    radius_m: float


@dataclass(frozen=True)
class PersonTruth:
    """Where a person really is at one instant: the ground truth a safety test judges against."""

    id: int
    centre: np.ndarray           # (3,) the skeleton centre (on the spine, mid-torso), world frame [m]
    velocity: np.ndarray         # (3,) along the path [m/s]: posture (lean, bob, sway) left out, it steps at a halt
    heading_rad: float
    capsules: tuple[Capsule, ...]

    def distance_to(self, points: np.ndarray) -> np.ndarray:
        """Distance [m] from each of `points` ((M, 3) or (3,)) to the body's surface; 0 inside the body."""
        pts = np.atleast_2d(np.asarray(points, float))
        a = np.stack([c.a for c in self.capsules])
        b = np.stack([c.b for c in self.capsules])
        r = np.array([c.radius_m for c in self.capsules])
        return np.maximum(_segment_distance(pts, a, b) - r, 0.0).min(axis=1)

    def min_distance(self, points: np.ndarray) -> float:
        """The smallest distance from the body to any of `points`."""
        return float(self.distance_to(points).min())


def _segment_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, P) distances from M points to P segments."""
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
    ap = pts[:, None, :] - a[None, :, :]
    u = np.clip((ap * ab[None]).sum(axis=2) / denom, 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(pts[:, None, :] - closest, axis=2)


class Person:
    """A walker: a `Body` moving along a `Path`, with its gait driven by the distance walked."""

    def __init__(self, path: Path, *, body: Body | None = None, id: int = 0, stride_m: float | None = None,
                 phase_s: float = 0.0) -> None:
        self.path, self.body, self.id = path, body or Body(), id
        self.stride_m = stride_m or 1.4 * self.body.height_m / 1.75
        self.phase_s = phase_s                  # offsets breathing and heartbeat between people
        self._radius = np.array([self._part_radius(n) for n in PART_NAMES])

    def _part_radius(self, name: str) -> float:
        b = self.body
        return {"torso": b.torso_radius_m, "head": b.head_radius_m}.get(
            name, b.arm_radius_m if "arm" in name else b.thigh_radius_m if "thigh" in name else b.shank_radius_m)

    def skeleton(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, PathState]:
        """Part end points a, b (P, 3) and radii (P,) at scene time t, in `PART_NAMES` order, and the path state."""
        a, b, r, states = self.skeletons((t,))
        return a[0], b[0], r[0], states[0]

    def skeletons(self, times: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[PathState]]:
        """`skeleton` at several instants at once: a, b (T, P, 3), radii (T, P), path states.

        Joints are placed in the walker's own frame (forward, left, up) with plain floats, then all of them move
        into the world in one matrix product: the body is a few dozen numbers, so numpy only pays off at the end."""
        states = [self.path.at(t) for t in times]
        h, fwd_m = self.body.height_m, self.body.torso_forward_m
        local = np.empty((len(times), 2, len(PART_NAMES), 3))
        basis = np.zeros((len(times), 3, 3))
        for i, st in enumerate(states):
            walking = min(1.0, st.speed_mps / 1.2)
            phi = 2 * math.pi * st.walked_m / self.stride_m
            hip_u = 0.52 * h - 0.015 * walking * (1 - math.cos(2 * phi))
            neck_u = 0.80 * h - (0.52 * h - hip_u)
            lean = 0.04 * walking                     # a walker leans slightly into the walk
            a, b = local[i, 0], local[i, 1]
            a[0], b[0] = (fwd_m, 0.0, hip_u + 0.05 * h), (lean + fwd_m, 0.0, neck_u - 0.04 * h)
            a[1] = b[1] = (lean + 0.5 * fwd_m, 0.0, neck_u + 0.10 * h)
            for k, sign in ((0, 1.0), (1, -1.0)):
                leg_phase = phi + k * math.pi
                thigh = walking * 0.45 * math.sin(leg_phase)
                shank = thigh - walking * 0.9 * max(0.0, math.sin(leg_phase - 0.6))
                arm = -walking * 0.35 * math.sin(leg_phase)
                hip = (0.8 * fwd_m, sign * 0.09 * h / 1.75, hip_u)
                knee = (hip[0] + 0.245 * h * math.sin(thigh), hip[1], hip[2] - 0.245 * h * math.cos(thigh))
                ankle = (knee[0] + 0.25 * h * math.sin(shank), hip[1], knee[2] - 0.25 * h * math.cos(shank))
                shoulder = (lean + 0.5 * fwd_m, sign * 0.19 * h / 1.75, neck_u - 0.03 * h)
                hand = (shoulder[0] + 0.42 * h * math.sin(arm), shoulder[1], shoulder[2] - 0.42 * h * math.cos(arm))
                a[2 + k], b[2 + k] = shoulder, hand
                a[4 + k], b[4 + k] = hip, knee
                a[6 + k], b[6 + k] = knee, ankle
            fwd_sway, side_sway = self._sway(times[i])
            local[i, ..., 0] += fwd_sway * local[i, ..., 2] / h
            local[i, ..., 1] += side_sway * local[i, ..., 2] / h
            c, s_ = math.cos(st.heading_rad), math.sin(st.heading_rad)
            basis[i] = ((c, s_, 0.0), (-s_, c, 0.0), (0.0, 0.0, 1.0))   # rows: forward, left, up in the world
        world = local @ basis[:, None]                                  # (T, 2, P, 3)
        world[..., :2] += np.array([st.xy for st in states])[:, None, None, :]
        radius = np.tile(self._radius, (len(times), 1))
        radius[:, 0] += [self._chest(t) for t in times]
        return world[:, 0], world[:, 1], radius, states

    def _sway(self, t: float) -> tuple[float, float]:
        """Postural sway at the top of the head [m], forward and to the left: two slow components each way."""
        t, a = t + self.phase_s, self.body.sway_m
        w1, w2 = 2 * math.pi * 0.2, 2 * math.pi * 0.55
        return (a * (0.7 * math.sin(w1 * t) + 0.3 * math.sin(w2 * t + 1.0)),
                0.6 * a * (0.7 * math.sin(w1 * t + 2.0) + 0.3 * math.sin(w2 * t + 0.4)))

    def _chest(self, t: float) -> float:
        """Chest excursion [m]: slow breathing plus a short heartbeat pulse whose peak speed is `heartbeat_peak_mps`."""
        body, t = self.body, t + self.phase_s
        breath = body.breath_amplitude_m * 0.5 * (1 - math.cos(2 * math.pi * t / body.breath_period_s))
        # A Gaussian bump of width w has peak slope amp * exp(-1/2) / w; w = 15 ms gives a short spike.
        w = 0.015
        amp = body.heartbeat_peak_mps * w / math.exp(-0.5)
        tau = (t % body.heartbeat_period_s) - body.heartbeat_period_s / 2
        return breath + amp * math.exp(-0.5 * (tau / w) ** 2)

    def centre(self, t: float) -> np.ndarray:
        """The skeleton centre: on the spine (behind the torso's axis), halfway up the torso."""
        a, b, _, st = self.skeleton(t)
        fwd = np.array([math.cos(st.heading_rad), math.sin(st.heading_rad), 0.0])
        return 0.5 * (a[0] + b[0]) - self.body.torso_forward_m * fwd

    def truth(self, t: float) -> PersonTruth:
        a, b, r, st = self.skeleton(t)
        return PersonTruth(self.id, self.centre(t), st.velocity, st.heading_rad,
                           tuple(Capsule(n, a[i], b[i], float(r[i])) for i, n in enumerate(PART_NAMES)))

    def areas(self) -> np.ndarray:
        """Surface area [m²] of each part (at rest), which sets how many echoes each gives."""
        a, b, r, _ = self.skeleton(0.0)
        length = np.linalg.norm(b - a, axis=1)
        return 2 * math.pi * r * length + 4 * math.pi * r * r


@dataclass(frozen=True)
class Reflector:
    """A static reflector (furniture, a wall patch, a pillar): seen only while clutterRemoval is off."""

    position: tuple[float, float, float]
    rcs_m2: float = 1.0


class LinkGeometry(Protocol):
    """An arm's links as capsules at one instant, world frame: segment ends, radii, and how their surfaces move."""

    start: np.ndarray            # (M, 3)
    end: np.ndarray              # (M, 3)
    radius: np.ndarray           # (M,)

    def surface_velocities(self, points: np.ndarray, capsule: np.ndarray) -> np.ndarray:
        """(N, 3) velocities of `points` on the links of capsules `capsule`, each moving with its link."""
        ...


class ArmReflector:
    """The robot arm's own links seen by the ring that rides on it: capsules that move with the arm.

    `links(t)` gives the links at monotonic time t (None: unknown, nothing is sampled). Their surface is sampled as
    a body's is (area-weighted, the same cap and cylinder draws) and reflects like painted metal tubes, brighter than
    skin (`rcs_m2` for the whole arm). A surface point moves with its link as a rigid body. Links at rest relative
    to a module (a base turn carries the ring and the whole arm alike) give zero Doppler, so clutterRemoval hides
    them; joints moving between the ring and a link make it show."""

    def __init__(self, links: Callable[[float], LinkGeometry | None], *, rcs_m2: float = 3.0,
                 samples: int = 600) -> None:
        self.links = links
        self.rcs_m2 = rcs_m2
        self.samples = samples

    def surface(self, t: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Random points on the links' surfaces at monotonic time t: positions, velocities, normals, RCS shares."""
        g = self.links(t)
        if g is None or not len(g.radius):
            z = np.zeros((0, 3))
            return z, z, z, np.zeros(0)
        a, b, r = np.asarray(g.start, float), np.asarray(g.end, float), np.asarray(g.radius, float)
        length = np.linalg.norm(b - a, axis=1)
        area = 2 * math.pi * r * length + 4 * math.pi * r * r
        n = self.samples
        part = np.searchsorted(np.cumsum(area), rng.random(n) * area.sum()).clip(0, len(area) - 1)
        u = rng.random(n)
        d = rng.standard_normal((n, 3))
        d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        span = 2 * r[part] + length[part]
        on_cap = u * span < 2 * r[part]
        u = np.where(on_cap, u, (u * span - 2 * r[part]) / np.maximum(length[part], 1e-9))
        points, normals = _surface_points((a[None], b[None], r[None]), part, u, d, on_cap)
        velocity = g.surface_velocities(points[0], part)
        return points[0], velocity, normals[0], np.full(n, self.rcs_m2 / n)


# ---------------------------------------------------------------------------------------------------------- sensing
@dataclass(frozen=True)
class Sensing:
    """What one (sub)frame configuration lets a module see; built from the firmware's running configuration."""

    range_bin_m: float
    range_bins: int
    max_range_m: float
    doppler_bins: int
    max_velocity_mps: float
    threshold_db: float = 15.0                       # the stricter of the two cfarCfg thresholds
    range_window_m: tuple[float, float] = (0.0, math.inf)            # cfarFovCfg dir 0
    velocity_window_mps: tuple[float, float] = (-math.inf, math.inf)  # cfarFovCfg dir 1
    azimuth_window_deg: tuple[float, float] = (-90.0, 90.0)          # aoaFovCfg
    elevation_window_deg: tuple[float, float] = (-90.0, 90.0)
    clutter_removal: bool = False
    multi_object_threshold: float | None = 0.5       # multiObjBeamForming; None when off
    fov_azimuth_deg: float = 130.0                   # the module's own field of view (board file)
    fov_elevation_deg: float = 130.0
    angle_bins: int = 64                             # angle FFT size (azimuth and elevation)
    virtual_antennas: int = 12
    azimuth_antennas: int = 8
    max_points: int = MAX_POINTS

    @property
    def velocity_bin_mps(self) -> float:
        return 2.0 * self.max_velocity_mps / self.doppler_bins

    @classmethod
    def of(cls, config: Sensing | Subframe, *, fov_azimuth_deg: float = 130.0,
           fov_elevation_deg: float = 130.0) -> Sensing | None:
        """What a running (sub)frame configuration (`hil.radar.config.Subframe`) lets a module with that field of
        view see; a `Sensing` is returned as it is. None when the configuration cannot form a frame."""
        if isinstance(config, Sensing):
            return config
        d = config.derived
        needed = (d.range_bin_m, d.range_bins, d.max_range_m, d.doppler_bins, d.max_velocity_mps)
        if any(v is None for v in needed) or not d.range_bins or not d.doppler_bins:
            return None
        thresholds = [c.threshold_db for c in (config.cfar_range, config.cfar_doppler) if c is not None]
        multi = config.settings.multi_obj
        return cls(
            range_bin_m=d.range_bin_m, range_bins=d.range_bins, max_range_m=d.max_range_m,
            doppler_bins=d.doppler_bins, max_velocity_mps=d.max_velocity_mps,
            threshold_db=max(thresholds) if thresholds else 15.0,
            range_window_m=config.range_window_m or (0.0, math.inf),
            velocity_window_mps=config.doppler_window_mps or (-math.inf, math.inf),
            azimuth_window_deg=config.azimuth_window_deg or (-90.0, 90.0),
            elevation_window_deg=config.elevation_window_deg or (-90.0, 90.0),
            clutter_removal=config.clutter_removal,
            multi_object_threshold=multi.threshold if multi is not None and multi.enabled else None,
            fov_azimuth_deg=fov_azimuth_deg, fov_elevation_deg=fov_elevation_deg,
            virtual_antennas=d.virtual_antennas or 12, azimuth_antennas=d.azimuth_antennas or 8,
        )


@dataclass
class Echoes:
    """Every echo one module receives at one instant, in the module's frame: the input of the firmware's chain."""

    range_m: np.ndarray          # (N,)
    radial_mps: np.ndarray       # (N,) positive = receding
    sin_az: np.ndarray           # (N,) x / range: the azimuth phase term of a planar array
    sin_el: np.ndarray           # (N,) z / range
    power: np.ndarray            # (N,) linear, relative to the noise floor (1.0)

    @classmethod
    def empty(cls) -> Echoes:
        z = np.zeros(0)
        return cls(z, z, z, z, z)


# ---------------------------------------------------------------------------------------------------------- scene
class Scene:
    """People and static reflectors in the world frame, with ground truth; see the module docstring."""

    def __init__(self, people: Sequence[Person] = (), reflectors: Sequence[Reflector] = (), *, name: str = "custom",
                 t0: float | None = None, false_alarms_per_frame: float = 1.0,
                 samples_per_person: int = 700, arm: ArmReflector | None = None) -> None:
        self.name = name
        self.people = list(people)
        self.reflectors = list(reflectors)
        self.arm = arm                    # the robot's own links, when the ring rides on a moving arm
        self.t0 = time.monotonic() if t0 is None else t0
        self.false_alarms_per_frame = false_alarms_per_frame   # at a 15 dB CFAR threshold
        self.samples_per_person = samples_per_person
        self._reflector_xyz = np.array([r.position for r in self.reflectors], float).reshape(-1, 3)
        self._reflector_rcs = np.array([r.rcs_m2 for r in self.reflectors], float)
        self._share = [p.areas() / p.areas().sum() for p in self.people]

    def time(self, monotonic: float | None = None) -> float:
        """Scene time [s] at a monotonic timestamp (default: now)."""
        return (time.monotonic() if monotonic is None else monotonic) - self.t0

    def people_at(self, t: float) -> list[PersonTruth]:
        """Ground truth at scene time t."""
        return [p.truth(t) for p in self.people]

    # ------------------------------------------------------------------ echoes
    def surface(self, t: float, rng: np.random.Generator, *, only: Sequence[int] | None = None,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Random points on the bodies' surfaces at scene time t (every person's, or those indexed by `only`):
        positions, velocities, outward normals (N, 3) and each point's share of the radar cross-section (N,)."""
        pos, vel, nrm, rcs = [], [], [], []
        chosen = range(len(self.people)) if only is None else only
        for person, share in ((self.people[i], self._share[i]) for i in chosen):
            n = self.samples_per_person
            part = np.searchsorted(np.cumsum(share), rng.random(n) * share.sum()).clip(0, len(share) - 1)
            u = rng.random(n)
            d = rng.standard_normal((n, 3))
            d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
            a, b, r, _ = person.skeletons((t, t + _FD_STEP_S))
            # One draw of u picks cap or cylinder by area share, then the place along the axis; the choice is
            # kept for the second instant so a breathing chest cannot move a point from cap to cylinder.
            length = np.sqrt(np.einsum("ij,ij->i", b[0, part] - a[0, part], b[0, part] - a[0, part]))
            span = 2 * r[0, part] + length
            on_cap = u * span < 2 * r[0, part]
            u = np.where(on_cap, u, (u * span - 2 * r[0, part]) / np.maximum(length, 1e-9))
            points, normals = _surface_points((a, b, r), part, u, d, on_cap)
            pos.append(points[0])
            nrm.append(normals[0])
            vel.append((points[1] - points[0]) / _FD_STEP_S)
            rcs.append(np.full(n, person.body.rcs_m2 / n))
        if not pos:
            z = np.zeros((0, 3))
            return z, z, z, np.zeros(0)
        return np.concatenate(pos), np.concatenate(vel), np.concatenate(nrm), np.concatenate(rcs)

    def _in_view(self, origin: np.ndarray, boresight: np.ndarray, t: float, fov_deg: float) -> list[int]:
        """The people whose bounding sphere reaches into a field of view of `fov_deg` around `boresight` from
        `origin`: the others cannot give an echo, so their surfaces are never sampled."""
        out = []
        for i, person in enumerate(self.people):
            st = person.path.at(t)
            to = np.array([st.xy[0], st.xy[1], 0.5 * person.body.height_m]) - origin
            dist = float(np.sqrt(to @ to))
            reach = 0.6 * person.body.height_m                     # the sphere that holds the whole body
            if dist <= reach:
                out.append(i)
                continue
            off_axis = math.degrees(math.acos(max(-1.0, min(1.0, float(to @ boresight) / dist))))
            if off_axis <= fov_deg / 2 + math.degrees(math.asin(reach / dist)):
                out.append(i)
        return out

    def echoes(self, module_pose: np.ndarray, t: float, rng: np.random.Generator, *,
               module_velocity: np.ndarray | None = None, sensing: Sensing | None = None) -> Echoes:
        """What reaches a module at `module_pose` (4x4 module -> world) at scene time t: the bodies' surfaces (and
        the arm's links) that face it and the static reflectors, within its field of view, with radar-equation
        power."""
        pose = np.asarray(module_pose, float)
        origin, rot = pose[:3, 3], pose[:3, :3]
        vm = np.zeros(3) if module_velocity is None else np.asarray(module_velocity, float)
        fov_az = sensing.fov_azimuth_deg if sensing else 130.0
        fov_el = sensing.fov_elevation_deg if sensing else 130.0
        pos, vel, nrm, rcs = self.surface(t, rng, only=self._in_view(origin, rot[:, 1], t, max(fov_az, fov_el)))
        if self.arm is not None:
            arm = self.arm.surface(self.t0 + t, rng)
            pos, vel, nrm, rcs = (np.concatenate((mine, its)) for mine, its in zip((pos, vel, nrm, rcs), arm))
        rel = pos - origin
        dist = np.linalg.norm(rel, axis=1)
        facing = np.einsum("ij,ij->i", nrm, -rel) / np.maximum(dist, 1e-9)
        keep = facing > 0
        rel, dist, vel, facing, rcs = rel[keep], dist[keep], vel[keep], facing[keep], rcs[keep]
        # Reflectors face every module, do not move, and are as bright as their cross-section says.
        rrel = self._reflector_xyz - origin
        rel = np.concatenate([rel, rrel])
        dist = np.concatenate([dist, np.linalg.norm(rrel, axis=1)])
        vel = np.concatenate([vel, np.zeros_like(rrel)])
        # Skin and cloth reflect mostly back along the normal: power ∝ cos^k of the incidence angle, scaled so that
        # a whole body (half of it facing the radar, mean cos^k = 1/(k+1) there) returns its cross-section.
        gain = np.concatenate([rcs * facing**SPECULAR_EXPONENT * 2 * (SPECULAR_EXPONENT + 1), self._reflector_rcs])
        local = rel @ rot                           # world -> module frame: x right, y boresight, z up
        dist = np.maximum(dist, 1e-6)
        sin_az, sin_el = local[:, 0] / dist, local[:, 2] / dist
        az = np.degrees(np.arctan2(local[:, 0], local[:, 1]))
        el = np.degrees(np.arcsin(np.clip(sin_el, -1, 1)))
        seen = (local[:, 1] > 0) & (np.abs(az) <= fov_az / 2) & (np.abs(el) <= fov_el / 2)
        radial = np.einsum("ij,ij->i", vel - vm, rel) / dist
        # Antenna pattern: power falls off toward the edges of the field of view (about -3 dB at ±60°).
        pattern = np.cos(np.radians(az)) * np.cos(np.radians(el))
        snr_lin = 10 ** (REFERENCE_SNR_DB / 10) * gain * pattern / dist**4
        return Echoes(dist[seen], radial[seen], sin_az[seen], sin_el[seen], snr_lin[seen])

    def detections(self, module_pose: np.ndarray, config: Sensing | Subframe, t: float, rng: np.random.Generator,
                   *, module_velocity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The points a module at `module_pose` reports at scene time t under `config` (a `Sensing`, or a running
        `Subframe`): (N, 4) float32 x, y, z [m] and radial velocity [m/s] in the module's frame, and (N, 2) int16
        snr, noise [0.1 dB]. `module_velocity` is the module's own velocity in the world (a moving arm)."""
        sensing = Sensing.of(config)
        if sensing is None:
            return np.zeros((0, 4), np.float32), np.zeros((0, 2), np.int16)
        echoes = self.echoes(module_pose, t, rng, module_velocity=module_velocity, sensing=sensing)
        return detect(echoes, sensing, rng, false_alarms_per_frame=self.false_alarms_per_frame)


def _surface_points(skeletons: tuple[np.ndarray, np.ndarray, np.ndarray], part: np.ndarray, u: np.ndarray,
                    d: np.ndarray, on_cap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface points and outward normals (T, N, 3) of capsules at T instants for fixed random draws (`u` along the
    axis, direction `d`, `on_cap`), so that every instant gives the same material points. A cap draw keeps its
    direction `d` (in the outward hemisphere); a cylinder draw loses the component of `d` along the axis."""
    a, b, r = skeletons
    pa, pr = a[:, part], r[:, part]
    axis = b[:, part] - pa
    length = np.sqrt(np.einsum("tij,tij->ti", axis, axis))
    e = axis / np.maximum(length, 1e-9)[..., None]
    k = np.einsum("ij,tij->ti", d, e)
    side = d - k[..., None] * e
    side_norm = np.sqrt(np.einsum("tij,tij->ti", side, side))
    keep_d = on_cap | (side_norm < 1e-6)
    normal = np.where(keep_d[..., None], d, side / np.maximum(side_norm, 1e-9)[..., None])
    along = np.where(on_cap, (k > 0).astype(float), np.clip(u, 0.0, 1.0))
    return pa + along[..., None] * axis + pr[..., None] * normal, normal


def clutter_removed(echoes: Echoes, s: Sensing, d_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Echo power and Doppler bins after clutterRemoval, which subtracts each range bin's mean over the frame's
    chirps before the Doppler FFT. A reflector at rest vanishes; one moving δ = v / v_bin Doppler bins keeps the part
    of its echo that changes over the frame, 1 - sinc²(δ) of its power (-21 dB at δ = 0.05: a person standing
    still, swaying and breathing, stays visible up close), and what it keeps lies beside the zero bin, on the side
    of its motion."""
    delta = echoes.radial_mps / s.velocity_bin_mps
    power = echoes.power * (1.0 - np.sinc(delta) ** 2)
    return power, np.where(d_idx == 0, np.where(delta >= 0, 1, -1), d_idx)


def detect(echoes: Echoes, s: Sensing, rng: np.random.Generator, *,
           false_alarms_per_frame: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The firmware's detection chain on a set of echoes: range-Doppler cells, CFAR, angle peaks, windows.

    Returns (N, 4) float32 points x, y, z, v in the module frame and (N, 2) int16 side info (snr, noise in 0.1 dB)."""
    nd, na = s.doppler_bins, s.angle_bins
    vbin = s.velocity_bin_mps
    # Noise before each quantisation: the bin a weak echo lands in wanders from frame to frame.
    r_idx = np.rint(echoes.range_m / s.range_bin_m + rng.normal(0, 0.3, echoes.range_m.shape)).astype(np.int64)
    v_idx = np.rint(echoes.radial_mps / vbin + rng.normal(0, 0.15, echoes.radial_mps.shape)).astype(np.int64)
    d_idx = (v_idx + nd // 2) % nd - nd // 2                    # aliasing: wrap into [-Nd/2, Nd/2)
    angle_step = 2.0 / na
    ax_idx = np.clip(np.rint(echoes.sin_az / angle_step + rng.normal(0, 0.3, echoes.sin_az.shape)), -na // 2,
                     na // 2 - 1).astype(np.int64)
    el_idx = np.clip(np.rint(echoes.sin_el / angle_step + rng.normal(0, 0.3, echoes.sin_el.shape)), -na // 2,
                     na // 2 - 1).astype(np.int64)
    power = echoes.power
    if s.clutter_removal:
        power, d_idx = clutter_removed(echoes, s, d_idx)
    ok = (r_idx >= 1) & (r_idx < s.range_bins) & (r_idx * s.range_bin_m <= s.max_range_m) & (power > 0)
    r_idx, d_idx, ax_idx, el_idx, power = r_idx[ok], d_idx[ok], ax_idx[ok], el_idx[ok], power[ok]

    cell = r_idx * nd + (d_idx % nd)
    angle = (ax_idx + na // 2) * na + (el_idx + na // 2)
    key = cell * (na * na) + angle
    keys, inverse = np.unique(key, return_inverse=True)
    key_power = np.bincount(inverse, weights=power, minlength=len(keys))
    key_cell = keys // (na * na)
    cells, cell_inv = np.unique(key_cell, return_inverse=True)
    cell_power = np.bincount(cell_inv, weights=key_power, minlength=len(cells))
    # Swerling-1 fluctuation: the cell's echo power is exponentially distributed about its mean, frame by frame.
    measured = cell_power * rng.exponential(1.0, len(cells))
    snr_db = 10 * np.log10(np.maximum(measured, 1e-12))
    detected = snr_db >= s.threshold_db

    # The strongest angle of each detected cell gives a point; with multiObjBeamForming, also the second strongest
    # when it reaches the threshold fraction of the first.
    order = np.lexsort((-key_power, cell_inv))
    first = np.ones(len(order), bool)
    first[1:] = cell_inv[order][1:] != cell_inv[order][:-1]
    rank = np.arange(len(order)) - np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))
    peak_power = np.zeros(len(cells))
    peak_power[cell_inv[order][first]] = key_power[order][first]
    chosen = rank == 0
    if s.multi_object_threshold is not None:
        chosen |= (rank == 1) & (key_power[order] >= s.multi_object_threshold * peak_power[cell_inv[order]])
    pick = order[chosen & detected[cell_inv[order]]]

    pk = keys[pick]
    p_cell = pk // (na * na)
    p_r = p_cell // nd
    p_d = p_cell % nd
    p_d = np.where(p_d >= nd // 2, p_d - nd, p_d)
    p_angle = pk % (na * na)
    wx = (p_angle // na - na // 2) * angle_step
    wz = (p_angle % na - na // 2) * angle_step
    p_snr = snr_db[cell_inv[pick]]
    rng_m = p_r * s.range_bin_m
    vel = p_d * vbin

    # False detections: noise cells that cross the threshold, fewer the higher it is set.
    n_false = rng.poisson(false_alarms_per_frame * math.exp(-(s.threshold_db - 15.0) / 5.0))
    if n_false:
        lo = max(1.0, s.range_window_m[0] / s.range_bin_m)
        hi = min(s.range_bins - 1, s.max_range_m / s.range_bin_m, s.range_window_m[1] / s.range_bin_m)
        if hi > lo:
            rng_m = np.concatenate([rng_m, np.rint(rng.uniform(lo, hi, n_false)) * s.range_bin_m])
            vel = np.concatenate([vel, rng.integers(-nd // 2, nd // 2, n_false) * vbin])
            wx = np.concatenate([wx, rng.integers(-na // 4, na // 4, n_false) * angle_step])
            wz = np.concatenate([wz, rng.integers(-na // 8, na // 8, n_false) * angle_step])
            p_snr = np.concatenate([p_snr, s.threshold_db + rng.exponential(1.5, n_false)])

    wy = np.sqrt(np.maximum(1.0 - wx**2 - wz**2, 0.0))
    az = np.degrees(np.arctan2(wx, wy))
    el = np.degrees(np.arcsin(np.clip(wz, -1, 1)))
    keep = ((wx**2 + wz**2 < 1.0)
            & (rng_m >= s.range_window_m[0]) & (rng_m <= s.range_window_m[1])
            & (vel >= s.velocity_window_mps[0]) & (vel <= s.velocity_window_mps[1])
            & (az >= s.azimuth_window_deg[0]) & (az <= s.azimuth_window_deg[1])
            & (el >= s.elevation_window_deg[0]) & (el <= s.elevation_window_deg[1]))
    idx = np.flatnonzero(keep)
    if len(idx) > s.max_points:
        idx = idx[np.argsort(-p_snr[idx], kind="stable")[: s.max_points]]
        idx.sort()
    r_k = rng_m[idx]
    points = np.stack([r_k * wx[idx], r_k * wy[idx], r_k * wz[idx], vel[idx]], axis=1).astype(np.float32)
    noise = NOISE_FLOOR_DB + rng.normal(0, 1.0, len(idx)) + 3.0 * np.exp(-r_k / 0.5)
    side = np.stack([np.clip(np.rint(p_snr[idx] * 10), 0, 32767), np.rint(noise * 10)], axis=1).astype(np.int16)
    return points.reshape(-1, 4), side.reshape(-1, 2)


# ---------------------------------------------------------------------------------------------------------- profiles
def _to_q9(db: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(db / _DB_PER_Q9), 0, 65535).astype(np.uint16)


def range_profile(echoes: Echoes, s: Sensing, rng: np.random.Generator, *, doppler_bin: int = 0) -> np.ndarray:
    """TLV 2 (`doppler_bin` 0) or TLV 3 (Nd/2 - 1): log2 magnitude in Q9 per range bin at one Doppler bin."""
    r_idx = np.rint(echoes.range_m / s.range_bin_m).astype(np.int64)
    d_idx = np.rint(echoes.radial_mps / s.velocity_bin_mps).astype(np.int64) % s.doppler_bins
    sel = (r_idx < s.range_bins) & (d_idx == doppler_bin % s.doppler_bins)
    if s.clutter_removal and doppler_bin % s.doppler_bins == 0:
        sel[:] = False                              # the zero-Doppler bin is what clutter removal takes away
    power = np.bincount(r_idx[sel], weights=echoes.power[sel], minlength=s.range_bins)[: s.range_bins]
    db = NOISE_FLOOR_DB + 10 * np.log10(1.0 + power) + rng.normal(0, 0.8, s.range_bins)
    return _to_q9(db)


def range_doppler_heatmap(echoes: Echoes, s: Sensing, rng: np.random.Generator) -> np.ndarray:
    """TLV 5: the detection matrix, (Nr, Nd) log2 magnitude in Q9, Doppler bins in FFT order."""
    nr, nd = s.range_bins, s.doppler_bins
    r_idx = np.rint(echoes.range_m / s.range_bin_m).astype(np.int64)
    d_idx = np.rint(echoes.radial_mps / s.velocity_bin_mps).astype(np.int64) % nd
    power = echoes.power
    if s.clutter_removal:
        power, d_idx = clutter_removed(echoes, s, d_idx)
        d_idx %= nd
    sel = r_idx < nr
    power = np.bincount(r_idx[sel] * nd + d_idx[sel], weights=power[sel], minlength=nr * nd)[: nr * nd]
    db = NOISE_FLOOR_DB + 10 * np.log10(1.0 + power) + rng.normal(0, 0.8, nr * nd)
    return _to_q9(db).reshape(nr, nd)


def azimuth_heatmap(echoes: Echoes, s: Sensing, rng: np.random.Generator, antennas: int, *,
                    azimuth_only: bool = False) -> np.ndarray:
    """TLV 8 (all `antennas` virtual antennas) or TLV 4 (`azimuth_only`: a row of azimuth antennas): (Nr, antennas,
    2) int16 {imag, real} of the zero-Doppler echoes per range bin, as an array of half-wavelength spacing sees them.
    All antennas form four columns across and rows upward, a simplification of the AOP's antenna layout."""
    nr = s.range_bins
    r_idx = np.rint(echoes.range_m / s.range_bin_m).astype(np.int64)
    d_idx = np.rint(echoes.radial_mps / s.velocity_bin_mps).astype(np.int64) % s.doppler_bins
    sel = (r_idx < nr) & (d_idx == 0)
    index = np.arange(antennas)
    col, row = (index, np.zeros(antennas)) if azimuth_only else (index % 4, index // 4)
    phase = math.pi * (echoes.sin_az[sel, None] * col[None] + echoes.sin_el[sel, None] * row[None])
    amp = np.sqrt(echoes.power[sel]) * 32.0
    scatter = amp[:, None] * np.exp(1j * (phase + rng.uniform(0, 2 * math.pi, (int(sel.sum()), 1))))
    out = np.zeros((nr, antennas), complex)
    np.add.at(out, r_idx[sel], scatter)
    out += rng.normal(0, 20, out.shape) + 1j * rng.normal(0, 20, out.shape)
    pairs = np.stack([out.imag, out.real], axis=-1)
    return np.clip(np.rint(pairs), -32768, 32767).astype(np.int16)


# ---------------------------------------------------------------------------------------------------------- scenes
def room() -> list[Reflector]:
    """The static clutter of the reference cell: a wall 6 m ahead, a cabinet, a pillar, the robot's pedestal."""
    wall = [Reflector((6.5, y, z), 2.0) for y in (-2.0, -1.0, 0.0, 1.0, 2.0) for z in (0.5, 1.5)]
    return wall + [
        Reflector((1.8, -2.2, 0.9), 3.0),     # a cabinet
        Reflector((-2.5, 1.2, 1.2), 1.5),     # a pillar behind the robot
        Reflector((0.3, 0.0, 0.4), 0.5),      # the pedestal, below the ring
    ]


def _ahead(slot_azimuth_deg: float, range_m: float, across_m: float = 0.0) -> tuple[float, float]:
    """Floor point `range_m` along the boresight of the slot looking at `slot_azimuth_deg` (world azimuth, from +x,
    counter-clockwise), `across_m` to its left, measured from the ring (at x = 0.5) in the default pose."""
    a = math.radians(slot_azimuth_deg)
    return (0.5 + range_m * math.cos(a) - across_m * math.sin(a), range_m * math.sin(a) + across_m * math.cos(a))


def _default(t0: float | None) -> Scene:
    """A person walking back and forth 1.6-3.8 m in front of slot 0 (the whole walk within its view)."""
    walker = Person(BackAndForth(_ahead(0, 1.65, -0.35), _ahead(0, 3.8, 0.5), speed_mps=1.2), id=0)
    return Scene([walker], room(), name="default", t0=t0)


def _pass_by_1m(t0: float | None) -> Scene:
    """A person walking past slot 0 at 1 m, 3 m either side of its boresight, and back."""
    walker = Person(BackAndForth(_ahead(0, 1.0, -3.0), _ahead(0, 1.0, 3.0), speed_mps=1.3), id=0)
    return Scene([walker], room(), name="pass_by_1m", t0=t0)


def _figure_eight(t0: float | None) -> Scene:
    """The reference's double figure-eight in front of slot 0, 1.4-3.8 m away, one lap every 10 s."""
    walker = Person(FigureEight(_ahead(0, 2.6), length_m=2.4, width_m=1.6, axis_rad=0.0, lap_s=10.0), id=0)
    return Scene([walker], room(), name="figure_eight", t0=t0)


def _approach_leave(t0: float | None) -> Scene:
    """A person walking straight at slot 0 from 4.5 m to 0.8 m, pausing 1 s, and walking away again."""
    walker = Person(BackAndForth(_ahead(0, 4.5), _ahead(0, 0.8), speed_mps=1.0, dwell_s=1.0), id=0)
    return Scene([walker], room(), name="approach_leave", t0=t0)


def _standing(t0: float | None) -> Scene:
    """A person standing still 2 m in front of slot 0, facing the robot (breathing, heartbeat)."""
    return Scene([Person(Standing(_ahead(0, 2.0), facing_rad=math.pi), id=0)], room(), name="standing", t0=t0)


def _two_people(t0: float | None) -> Scene:
    """The default walker in front of slot 0 and a second person walking 2-3.5 m in front of slot 3."""
    first = Person(BackAndForth(_ahead(0, 1.65, -0.35), _ahead(0, 3.8, 0.5), speed_mps=1.2), id=0)
    second = Person(BackAndForth(_ahead(180, 2.0, 0.6), _ahead(180, 3.5, -0.6), speed_mps=1.0),
                    body=Body(height_m=1.65), id=1, phase_s=1.3)
    return Scene([first, second], room(), name="two_people", t0=t0)


def _fast_approach(t0: float | None) -> Scene:
    """A person running at slot 0 at 2.5 m/s from 5 m to 0.6 m, then walking back at 1 m/s."""
    runner = Person(BackAndForth(_ahead(0, 5.0), _ahead(0, 0.6), speed_mps=2.5, return_speed_mps=1.0,
                                 dwell_s=0.5), id=0)
    return Scene([runner], room(), name="fast_approach", t0=t0)


def _empty(t0: float | None) -> Scene:
    """Nobody: only the room's static clutter."""
    return Scene([], room(), name="empty", t0=t0)


def cell() -> list[Reflector]:
    """The scenario cell's static clutter: the wall 6 m ahead and nothing else within reach of the ring. A ring on a
    moving arm sees static objects move (clutterRemoval only removes what is still relative to the module), so a
    cabinet within the guarded zone would be a person to the safety path, which has no map of the cell."""
    return [r for r in room() if r.position[0] > 6.0]


#: Where the scenario cell's people come from: this far ahead of slot 0, outside every S_p at full speed.
CELL_ENTRY_M = 5.5


def _cell_approach_leave(t0: float | None) -> Scene:
    """A person walking from 5.5 m straight at slot 0 to 1.2 m at 1.3 m/s, standing 0.5 s, walking back out."""
    far, near = _ahead(0, CELL_ENTRY_M), _ahead(0, 1.2)
    walker = Person(Route(far, [(near, 1.3, 0.5), (far, 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_approach_leave", t0=t0)


def _cell_pass_by_1m(t0: float | None) -> Scene:
    """A person walking past slot 0 at 1 m, from 4.5 m on one side of its boresight to 4.5 m on the other, at
    1.3 m/s (the reference rig's straight walk parallel to the robot)."""
    walker = Person(Route(_ahead(0, 1.0, -4.5), [(_ahead(0, 1.0, 4.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_pass_by_1m", t0=t0)


def _cell_figure_eight(t0: float | None) -> Scene:
    """A person walking in from 5 m at 1.3 m/s to the centre of the reference's double figure-eight in front of
    slot 0 (1.4-3.8 m away, 10 s laps), then walking laps of it."""
    centre = _ahead(0, 2.6)
    loops = FigureEight(centre, length_m=2.4, width_m=1.6, axis_rad=0.0, lap_s=10.0)
    walker = Person(Route(_ahead(0, 5.0), [(centre, 1.3, 0.0)], then=loops), id=0)
    return Scene([walker], cell(), name="cell_figure_eight", t0=t0)


def _cell_standing(t0: float | None) -> Scene:
    """A person walking in from 5.5 m at 1.2 m/s and standing still 1.5 m in front of slot 0, facing the robot."""
    walker = Person(Route(_ahead(0, CELL_ENTRY_M), [(_ahead(0, 1.5), 1.2, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_standing", t0=t0)


def _cell_two_people(t0: float | None) -> Scene:
    """Two people: one walks at slot 0 to 2 m, stands 0.5 s and walks back out; the other, from the far side of the
    robot, walks at slot 3 to 2.5 m a second later, stands 2.5 s and leaves after the first has gone."""
    first = Person(Route(_ahead(0, CELL_ENTRY_M), [(_ahead(0, 2.0), 1.2, 0.5), (_ahead(0, CELL_ENTRY_M), 1.2, 0.0)]),
                   id=0)
    far, near = _ahead(180, CELL_ENTRY_M, 0.5), _ahead(180, 2.5, 0.3)
    second = Person(Route(far, [(far, 0.0, 1.0), (near, 1.1, 2.5), (far, 1.1, 0.0)]), body=Body(height_m=1.65),
                    id=1, phase_s=1.3)
    return Scene([first, second], cell(), name="cell_two_people", t0=t0)


def _cell_fast_approach(t0: float | None) -> Scene:
    """A person running at slot 0 at 2.5 m/s from 6 m to 0.6 m, standing 0.5 s, walking back out at 1.5 m/s."""
    far, near = _ahead(0, 6.0), _ahead(0, 0.6)
    runner = Person(Route(far, [(near, 2.5, 0.5), (far, 1.5, 0.0)]), id=0)
    return Scene([runner], cell(), name="cell_fast_approach", t0=t0)


def _cell_sector_walk(t0: float | None) -> Scene:
    """A person walking at slot 1 (60 degrees clockwise of slot 0) from 7.5 m, out of the safety path's 6 m range
    gate for the first second, to 1.5 m at 1.3 m/s, and standing there."""
    walker = Person(Route(_ahead(-60, 7.5), [(_ahead(-60, 1.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_sector_walk", t0=t0)


def _cell_far_walker(t0: float | None) -> Scene:
    """A person walking back and forth across slot 3's view 7 m away, behind the robot: beyond the safety path's
    6 m range gate and every S_p, so nothing the path does is for them."""
    walker = Person(BackAndForth(_ahead(180, 7.0, -1.5), _ahead(180, 7.0, 1.5), speed_mps=1.2), id=0)
    return Scene([walker], cell(), name="cell_far_walker", t0=t0)


def _cell_intrusions(t0: float | None) -> Scene:
    """A person stepping into slot 0's view 4.2 m out, walking to and fro toward 3.6 m for 0.8 s, and out of reach
    again (9 m away) for 1.2 s, every 2 s: the stop-latency benchmark's repeated intrusions. The person appears
    between two frames, so they must appear outside the S_p owed at that instant even with the arm at full speed
    (about 3.5 m from the tool with the reaction already under way): one stepping in at 3.6 m appeared inside it."""
    person = Person(Intrusions(_ahead(0, 9.0), _ahead(0, 4.2), _ahead(0, 3.6)), id=0)
    return Scene([person], cell(), name="cell_intrusions", t0=t0)


#: The working cell: a bench 1.9 m ahead of slot 0 (its worker stands about 1.7 m from the arm's path) and a door
#: 4 m to the arm's right (slot 1.5's side, -y).
BENCH_M = 1.9
DOOR_XY = (0.5, -4.0)


def _cell_bench_worker(t0: float | None) -> Scene:
    """A worker walking in from 5.5 m at 1.3 m/s to the bench 1.9 m ahead of slot 0, working there 2 s (standing,
    swaying), and walking back out."""
    far, bench = _ahead(0, CELL_ENTRY_M), _ahead(0, BENCH_M)
    worker = Person(Route(far, [(bench, 1.3, 2.0), (far, 1.3, 0.0)]), id=0)
    return Scene([worker], cell(), name="cell_bench_worker", t0=t0)


def _cell_pass_by_2m(t0: float | None) -> Scene:
    """A person walking past slot 0 at 2 m, from 3.5 m on one side of its boresight to 3.5 m on the other, at
    1.3 m/s: never closer to the arm than about 1.75 m."""
    walker = Person(Route(_ahead(0, 2.0, -3.5), [(_ahead(0, 2.0, 3.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_pass_by_2m", t0=t0)


def _cell_door_to_bench(t0: float | None) -> Scene:
    """A worker coming in through the door 4 m to the arm's right (appearing there at time 0: the idle scene has
    nobody in the cell) and walking at 1.3 m/s to the bench, then working there."""
    worker = Person(Route(DOOR_XY, [(_ahead(0, BENCH_M), 1.3, 5.0)]), id=0)
    return Scene([worker], cell(), name="cell_door_to_bench", t0=t0)


def _cell_walk_away(t0: float | None) -> Scene:
    """A person walking at 1.3 m/s from 4.6 m toward slot 0 to 3.4 m, turning there (0.3 s) and walking straight
    away to 6.5 m: near enough to slow the arm, never so near that its slider's ramp could not keep S_p."""
    walker = Person(Route(_ahead(0, 4.6), [(_ahead(0, 3.4), 1.3, 0.3), (_ahead(0, 6.5), 1.3, 0.0)]), id=0)
    return Scene([walker], cell(), name="cell_walk_away", t0=t0)


#: Named scenes: name -> builder(t0). Each builder's docstring says what the scene holds.
SCENES: dict[str, Callable[[float | None], Scene]] = {
    "default": _default,
    "pass_by_1m": _pass_by_1m,
    "figure_eight": _figure_eight,
    "approach_leave": _approach_leave,
    "standing": _standing,
    "two_people": _two_people,
    "fast_approach": _fast_approach,
    "empty": _empty,
    "cell_approach_leave": _cell_approach_leave,
    "cell_pass_by_1m": _cell_pass_by_1m,
    "cell_figure_eight": _cell_figure_eight,
    "cell_standing": _cell_standing,
    "cell_two_people": _cell_two_people,
    "cell_fast_approach": _cell_fast_approach,
    "cell_far_walker": _cell_far_walker,
    "cell_sector_walk": _cell_sector_walk,
    "cell_intrusions": _cell_intrusions,
    "cell_bench_worker": _cell_bench_worker,
    "cell_pass_by_2m": _cell_pass_by_2m,
    "cell_door_to_bench": _cell_door_to_bench,
    "cell_walk_away": _cell_walk_away,
}


def make_scene(name: str = "default", *, t0: float | None = None) -> Scene:
    """The named scene with its clock started at `t0` (monotonic; default now). Unknown names raise `InputError`."""
    try:
        builder = SCENES[name]
    except KeyError:
        raise InputError(f"unknown scene {name!r}; known: {', '.join(SCENES)}") from None
    return builder(t0)
