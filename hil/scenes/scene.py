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
from hil.scenes.sensing import (
    REFERENCE_SNR_DB,
    SPECULAR_EXPONENT,
    Echoes,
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
            points, normals = surface_points((a, b, r), part, u, d, on_cap)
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


