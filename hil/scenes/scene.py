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

Realism (`hil.scenes.realism`, on by default; `realism="ideal"` leaves it out): the body's return weighted to the
trunk and fading with aspect and gait, each part's own fluctuation, images and single bounces off the `Room`'s
surfaces, the AOP's coarse elevation, and the residue no echo gives (near-field leakage, a wall's band, scattered
clutter) calibrated against real recordings.

This module knows geometry and radar physics; it knows nothing of ports, frames on the wire or the CLI.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from hil.scenes.bodies import (
    ArmReflector,
    Person,
    PersonTruth,
    Reflector,
    surface_points,
)
from hil.scenes.realism import Realism, Room, Surface, body_fade
from hil.scenes.sensing import (
    REFERENCE_SNR_DB,
    SPECULAR_EXPONENT,
    Echoes,
    Residue,
    Sensing,
    detect,
)

if TYPE_CHECKING:
    from hil.radar.config import Subframe


_FD_STEP_S = 1e-3          # finite-difference step for surface velocities


class Scene:
    """People and static reflectors in the world frame, with ground truth; see the module docstring."""

    def __init__(self, people: Sequence[Person] = (), reflectors: Sequence[Reflector] = (), *, name: str = "custom",
                 t0: float | None = None, false_alarms_per_frame: float = 1.0,
                 samples_per_person: int = 700, arm: ArmReflector | None = None,
                 realism: Realism | str | None = "real", room: Room | None = None, seed: int = 0) -> None:
        self.name = name
        self.room = room or Room()
        self.seed = seed                          # the body fades' pattern (the detections draw from the caller's rng)
        self.people = list(people)
        self.reflectors = list(reflectors)
        self.arm = arm                    # the robot's own links, when the ring rides on a moving arm
        self.t0 = time.monotonic() if t0 is None else t0
        self.false_alarms_per_frame = false_alarms_per_frame   # at a 15 dB CFAR threshold
        self.samples_per_person = samples_per_person
        self._reflector_xyz = np.array([r.position for r in self.reflectors], float).reshape(-1, 3)
        self._reflector_rcs = np.array([r.rcs_m2 for r in self.reflectors], float)
        self._share = [p.areas() / p.areas().sum() for p in self.people]
        self.realism = Realism.resolve(realism)

    @property
    def realism(self) -> Realism | None:
        """How messy the sensor is (`hil.scenes.realism`); None: the clean world."""
        return self._realism

    @realism.setter
    def realism(self, value: Realism | str | None) -> None:
        self._realism = Realism.resolve(value)
        if self._realism is not None:
            weights = np.asarray(self._realism.part_weights, float)
            self._part_gain = [weights / weights.sum() / share for share in self._share]
        else:
            self._part_gain = [np.ones_like(share) for share in self._share]

    def time(self, monotonic: float | None = None) -> float:
        """Scene time [s] at a monotonic timestamp (default: now)."""
        return (time.monotonic() if monotonic is None else monotonic) - self.t0

    def people_at(self, t: float) -> list[PersonTruth]:
        """Ground truth at scene time t."""
        return [p.truth(t) for p in self.people]

    # ------------------------------------------------------------------ echoes
    def surface(self, t: float, rng: np.random.Generator, *, only: Sequence[int] | None = None,
                seen_from: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Random points on the bodies' surfaces at scene time t (every person's, or those indexed by `only`):
        positions, velocities, outward normals (N, 3) and each point's share of the radar cross-section (N,).

        With realism on, a part's share follows `Realism.part_weights`, and fluctuates: each part by a Swerling-1
        draw, the whole body by its aspect-dependent fade as seen from `seen_from` (a module's position)."""
        pos, vel, nrm, rcs = [], [], [], []
        chosen = range(len(self.people)) if only is None else only
        for i in chosen:
            person, share = self.people[i], self._share[i]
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
            points, normals = surface_points((a, b, r), part, u, d, on_cap)
            pos.append(points[0])
            nrm.append(normals[0])
            vel.append((points[1] - points[0]) / _FD_STEP_S)
            share_n = person.body.rcs_m2 / n * self._fluctuation(i, t, rng, seen_from)[part]
            if self.realism is not None:
                share_n = share_n * _trunk_profile(self.realism, part, u, on_cap)
            rcs.append(share_n)
        if not pos:
            z = np.zeros((0, 3))
            return z, z, z, np.zeros(0)
        return np.concatenate(pos), np.concatenate(vel), np.concatenate(nrm), np.concatenate(rcs)

    def _fluctuation(self, i: int, t: float, rng: np.random.Generator, seen_from: np.ndarray | None) -> np.ndarray:
        """(P,) each part's power factor for person `i` at scene time t: its weight over its area share, its
        Swerling-1 draw and the body's fade (all 1 in the ideal world)."""
        gain = self._part_gain[i]
        r = self.realism
        if r is None:
            return gain
        if r.part_swerling:
            gain = gain * rng.exponential(1.0, len(gain))
        if seen_from is not None:
            st = self.people[i].path.at(t)
            to = np.asarray(seen_from, float)[:2] - st.xy
            aspect = math.atan2(float(to[1]), float(to[0])) - st.heading_rad
            gain = gain * body_fade(r, self.seed, self.people[i].id, aspect, t)
        return gain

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
        pos, vel, nrm, rcs = self.surface(t, rng, only=self._in_view(origin, rot[:, 1], t, max(fov_az, fov_el)),
                                          seen_from=origin)
        if self.realism is not None and len(pos):
            reach = sensing.max_range_m if sensing is not None else math.inf
            pos, vel, nrm, rcs = _with_images(pos, vel, nrm, rcs, self.room, self.realism, origin, reach, rng)
        if self.arm is not None:
            arm = self.arm.surface(self.t0 + t, rng)
            pos, vel, nrm, rcs = (np.concatenate((mine, its)) for mine, its in zip((pos, vel, nrm, rcs), arm, strict=True))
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
        loss_db = self.realism.link_loss_db if self.realism is not None else 0.0
        snr_lin = 10 ** ((REFERENCE_SNR_DB - loss_db) / 10) * gain * pattern / dist**4
        return Echoes(dist[seen], radial[seen], sin_az[seen], sin_el[seen], snr_lin[seen])

    def residue(self, module_pose: np.ndarray, sensing: Sensing, rng: np.random.Generator) -> Residue:
        """What the room leaves in a module's detections beyond any echo (none in the ideal world): near-field
        leakage, the residue of static surfaces after clutter removal (a band at each facing wall's range) and
        scattered clutter; see `hil.scenes.realism`. Ranges and velocities on the cfg's bins."""
        r = self.realism
        if r is None:
            return Residue.empty()
        pose = np.asarray(module_pose, float)
        origin, rot = pose[:3, 3], pose[:3, :3]
        parts = [_scattered(rng.poisson(r.near_field_per_frame), (0.05, r.near_field_m), 40.0, sensing, rng),
                 _scattered(rng.poisson(r.clutter_per_frame), (0.5, sensing.max_range_m), 15.0, sensing, rng)]
        for surface in self.room.surfaces:
            if surface.band_per_frame > 0:
                parts.append(_band(surface, origin, rot, rng.poisson(surface.band_per_frame), sensing, rng))
        return Residue(*(np.concatenate([getattr(part, name) for part in parts])
                         for name in ("range_m", "velocity_mps", "wx", "wz", "snr_db")))

    def detections(self, module_pose: np.ndarray, config: Sensing | Subframe, t: float, rng: np.random.Generator,
                   *, module_velocity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The points a module at `module_pose` reports at scene time t under `config` (a `Sensing`, or a running
        `Subframe`): (N, 4) float32 x, y, z [m] and radial velocity [m/s] in the module's frame, and (N, 2) int16
        snr, noise [0.1 dB]. `module_velocity` is the module's own velocity in the world (a moving arm)."""
        sensing = Sensing.of(config)
        if sensing is None:
            return np.zeros((0, 4), np.float32), np.zeros((0, 2), np.int16)
        echoes = self.echoes(module_pose, t, rng, module_velocity=module_velocity, sensing=sensing)
        return self.detect(echoes, module_pose, sensing, rng)

    def detect(self, echoes: Echoes, module_pose: np.ndarray, sensing: Sensing, rng: np.random.Generator,
               ) -> tuple[np.ndarray, np.ndarray]:
        """The firmware's detections of `echoes` in a module at `module_pose`, with this scene's false alarms and,
        with realism on, the room's residue and the AOP's coarse elevation (`hil.scenes.sensing.detect`)."""
        return detect(echoes, sensing, rng, false_alarms_per_frame=self.false_alarms_per_frame,
                      residue=self.residue(module_pose, sensing, rng), elevation_centroid=self.realism is not None)


def _trunk_profile(realism: Realism, part: np.ndarray, u: np.ndarray, on_cap: np.ndarray) -> np.ndarray:
    """(N,) how bright each sample is along the trunk (part 0) relative to its mean: a Gaussian band about the chest
    (`Realism.chest_at`, `chest_width` as fractions of the trunk from the hips up), the caps (the shoulders' and
    the hips' rounded ends) dim; 1 on every other part."""
    band = np.exp(-0.5 * ((u - realism.chest_at) / realism.chest_width) ** 2)
    trunk = np.where(on_cap, 0.2, band)
    mean = float(np.mean(trunk[part == 0])) if np.any(part == 0) else 1.0
    return np.where(part == 0, trunk / max(mean, 1e-9), 1.0)


def _with_images(pos: np.ndarray, vel: np.ndarray, nrm: np.ndarray, rcs: np.ndarray, room: Room, realism: Realism,
                 origin: np.ndarray, reach_m: float, rng: np.random.Generator,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The body samples and their images in the room's surfaces (method of images, for a module at `origin`).

    Double bounce (module -> surface -> body -> surface -> module): the body mirrored through the surface, seen where
    the mirror puts it (below the floor, above the ceiling, behind a wall), its power times the reflection twice.
    Single bounce (out on the direct path, back via the surface, and the reverse): the module sees it in the
    mirror's direction at half the two paths' length, with half the two paths' Doppler, its power times one
    reflection. Each kind mirrors a random subset of the samples (their shares scaled up to keep the image's
    power). A surface whose image of the samples' centre lies beyond `reach_m` (the cfg's maximum range) is skipped.
    """
    out = [(pos, vel, nrm, rcs)]
    n = len(pos)
    centre = pos.mean(axis=0, keepdims=True)
    for surface in room.surfaces:
        if float(np.linalg.norm(surface.mirror(centre)[0] - origin)) > reach_m + 1.0:
            continue
        gain = 10 ** (surface.reflection_db / 10)
        k = min(n, realism.mirror_samples)
        if not k:
            continue
        pick = rng.choice(n, k, replace=False)
        out.append((surface.mirror(pos[pick]), surface.mirror_vectors(vel[pick]), surface.mirror_vectors(nrm[pick]),
                    rcs[pick] * gain * gain * n / k))
        k = min(n, realism.multipath_samples)
        if not k:
            continue
        pick = rng.choice(n, k, replace=False)
        p, v = pos[pick], vel[pick]
        image = surface.mirror(p)
        direct = np.linalg.norm(p - origin, axis=1)
        via = np.linalg.norm(image - origin, axis=1)
        along = (image - origin) / np.maximum(via, 1e-9)[:, None]
        # A point on the mirror's ray at the mean path length; its velocity gives the two paths' mean Doppler.
        apparent = origin + along * (0.5 * (direct + via))[:, None]
        doppler = 0.5 * (np.einsum("ij,ij->i", v, (p - origin) / np.maximum(direct, 1e-9)[:, None])
                         + np.einsum("ij,ij->i", surface.mirror_vectors(v), along))
        # The normal faces the module: a single bounce is seen whatever the body's surface faces (the wall takes
        # the echo the body throws toward it, and the module the one it throws toward the wall).
        single = gain * 10 ** (realism.single_bounce_db / 10)
        out.append((apparent, along * doppler[:, None], -along, rcs[pick] * single * n / k))
    return tuple(np.concatenate(column) for column in zip(*out, strict=True))  # type: ignore[return-value]


def _quantised(range_m: np.ndarray, velocity: np.ndarray, wx: np.ndarray, wz: np.ndarray, snr_db: np.ndarray,
               s: Sensing) -> Residue:
    """Residue points on the cfg's range and Doppler bins (clutter removal leaves a static residue one bin off
    zero, on either side); those beyond the range bins dropped."""
    vbin = s.velocity_bin_mps
    bins = np.maximum(np.rint(range_m / s.range_bin_m), 1)
    ok = (bins < s.range_bins) & (bins * s.range_bin_m <= s.max_range_m)      # what the range FFT holds
    return Residue(bins[ok] * s.range_bin_m, np.rint(velocity[ok] / vbin) * vbin, wx[ok], wz[ok], snr_db[ok])


def _scattered(n: int, range_m: tuple[float, float], elevation_deg: float, s: Sensing,
               rng: np.random.Generator) -> Residue:
    """`n` weak residue points at ranges in `range_m`, azimuths across ±60° and elevations within ±`elevation_deg`,
    at rest or one Doppler bin off it, just over the CFAR threshold; none when the range holds no such distance."""
    if not range_m[1] > range_m[0]:
        return Residue.empty()
    az = np.radians(rng.uniform(-60, 60, n))
    el = np.radians(rng.uniform(-elevation_deg, elevation_deg, n))
    velocity = rng.integers(-1, 2, n) * s.velocity_bin_mps if s.clutter_removal else np.zeros(n)
    return _quantised(rng.uniform(*range_m, n), velocity, np.cos(el) * np.sin(az), np.sin(el),
                      s.threshold_db + rng.exponential(2.0, n), s)


def _band(surface: Surface, origin: np.ndarray, rot: np.ndarray, n: int, s: Sensing,
          rng: np.random.Generator) -> Residue:
    """`n` residue points on the part of `surface` nearest a module at `origin` (rotation `rot`, module -> world):
    within 1.5 m of the foot of the perpendicular, where the wall's return is strongest; none if it faces away."""
    normal = np.asarray(surface.normal, float)
    height = float((origin - np.asarray(surface.point, float)) @ normal)
    if height <= 0 or n == 0:
        return Residue.empty()
    foot = origin - height * normal
    helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    spot = foot + rng.uniform(-1.5, 1.5, n)[:, None] * u + rng.uniform(-0.6, 0.6, n)[:, None] * w
    local = (spot - origin) @ rot
    dist = np.linalg.norm(local, axis=1)
    velocity = rng.integers(-1, 2, n) * s.velocity_bin_mps if s.clutter_removal else np.zeros(n)
    front = local[:, 1] > 0
    return _quantised(dist[front], velocity[front], local[front, 0] / dist[front], local[front, 2] / dist[front],
                      s.threshold_db + rng.exponential(2.5, int(front.sum())), s)


