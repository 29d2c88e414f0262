"""What reflects: a person's body of capsules with its gait, static reflectors, the arm the ring rides on."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from hil.scenes.paths import Path, PathState

if TYPE_CHECKING:
    pass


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

    def skeletons(self, times: Sequence[float] | np.ndarray,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[PathState]]:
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
        return self._centre(a, b, st)

    def _centre(self, a: np.ndarray, b: np.ndarray, st: PathState) -> np.ndarray:
        fwd = np.array([math.cos(st.heading_rad), math.sin(st.heading_rad), 0.0])
        return 0.5 * (a[0] + b[0]) - self.body.torso_forward_m * fwd

    def truth(self, t: float) -> PersonTruth:
        a, b, r, st = self.skeleton(t)
        return PersonTruth(self.id, self._centre(a, b, st), st.velocity, st.heading_rad,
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

    @property
    def start(self) -> np.ndarray: ...          # (M, 3)

    @property
    def end(self) -> np.ndarray: ...            # (M, 3)

    @property
    def radius(self) -> np.ndarray: ...         # (M,)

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
        points, normals = surface_points((a[None], b[None], r[None]), part, u, d, on_cap)
        velocity = g.surface_velocities(points[0], part)
        return points[0], velocity, normals[0], np.full(n, self.rcs_m2 / n)


def surface_points(skeletons: tuple[np.ndarray, np.ndarray, np.ndarray], part: np.ndarray, u: np.ndarray,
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


