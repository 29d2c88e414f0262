"""Capsules around the arm's links from forward kinematics, and the distance from points to them.

The capsules follow UR's standard DH frames (`hil.robot.kinematics.joint_frames`): the base column, the shoulder
housing and the upper arm (offset along the shoulder axis from the DH plane, as the real arm is), the elbow step, the
forearm, the three wrist links and the tool beyond the flange along the flange's z axis. An endpoint is a frame's
origin plus a multiple of that frame's z axis (a joint axis), so the capsules move exactly as the DH chain does.

Velocities come from the same chain: the frames' time derivatives at the joint velocity (`frame_rates`), so any
point fixed to a link, a capsule endpoint or a radar module, gets its velocity without a second kinematic model. This module knows geometry only: no radar, no modes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.robot.kinematics import ArmModel, Vector, joint_frames, joint_frames_along
from hil.safety.config import ArmConfig, ToolConfig

#: Lateral offsets (m) of the upper arm and the forearm from the DH plane, along the shoulder/elbow axes, from
#: Universal Robots' ROS description (ur_description): UR10 shoulder offset 0.220941, elbow offset 0.1719 (forearm at
#: 0.220941 - 0.1719); UR10e upper arm at 0.1762, forearm at 0.0393. The wrist then reaches the DH offset d4.
LINK_OFFSETS_M: dict[str, tuple[float, float]] = {
    "UR10": (0.220941, 0.049041),
    "UR10e": (0.1762, 0.0393),
}


@dataclass(frozen=True)
class ArmPose:
    """The arm at one robot state: its frames, their time derivatives and its capsules in the base frame."""

    frames: np.ndarray          # (7, 4, 4) base, after each joint; [-1] the flange
    frame_rates: np.ndarray     # (7, 4, 4) d/dt of `frames` at the state's joint velocity
    start: np.ndarray           # (M, 3) capsule segment starts
    end: np.ndarray             # (M, 3) capsule segment ends
    radius: np.ndarray          # (M,)
    start_velocity: np.ndarray  # (M, 3)
    end_velocity: np.ndarray    # (M, 3)
    names: tuple[str, ...]
    link_frames: np.ndarray     # (M,) the frame each capsule's link is rigid in

    @property
    def flange(self) -> np.ndarray:
        return self.frames[-1]

    @property
    def max_speed_mps(self) -> float:
        """The fastest point of any link's segment (a rigid segment's speed peaks at an endpoint)."""
        v = np.concatenate((self.start_velocity, self.end_velocity))
        return float(np.sqrt((v * v).sum(axis=1)).max())

    def velocity_of(self, frame_index: int, local_points: np.ndarray) -> np.ndarray:
        """(N, 3) base-frame velocities of points fixed in frame `frame_index` (given in that frame)."""
        pts = np.atleast_2d(local_points)
        rate = self.frame_rates[frame_index]
        return pts @ rate[:3, :3].T + rate[:3, 3]

    def surface_velocities(self, points: np.ndarray, capsule: np.ndarray) -> np.ndarray:
        """(N, 3) base-frame velocities of base-frame `points` on the links of capsules `capsule` ((N,) indices):
        each moves with its link as a rigid body, the link's spin about its axis included."""
        f = self.link_frames[np.asarray(capsule)]
        frames, rates = self.frames[f], self.frame_rates[f]
        local = np.einsum("nji,nj->ni", frames[:, :3, :3], np.atleast_2d(points) - frames[:, :3, 3])
        return np.einsum("nij,nj->ni", rates[:, :3, :3], local) + rates[:, :3, 3]

    def distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For (N, 3) base-frame points: the distance to the nearest capsule surface (negative inside) and the index
        of that capsule."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if not len(pts):
            return np.empty(0), np.empty(0, dtype=int)
        dist = segment_distances(pts, self.start, self.end) - self.radius
        nearest = dist.argmin(axis=1)
        return dist[np.arange(len(pts)), nearest], nearest


def frame_rates(frames: np.ndarray, qd: Vector) -> np.ndarray:
    """(7, 4, 4) time derivatives of `joint_frames` at joint speeds `qd`. Joint j+1 turns about frame j's z axis
    through its origin (standard DH, as `hil.robot.kinematics.jacobian` has it), so frame i turns at
    w_i = sum_{j<i} qd_j z_j and its origin moves at sum_{j<i} qd_j z_j x (o_i - o_j)."""
    z, o = frames[:-1, :3, 2], frames[:, :3, 3]
    w_joint = np.asarray(qd, dtype=float)[:, None] * z                       # (6, 3)
    omega = np.zeros((len(frames), 3))
    np.cumsum(w_joint, axis=0, out=omega[1:])
    moment = np.zeros((len(frames), 3))
    np.cumsum(_cross(w_joint, o[:-1]), axis=0, out=moment[1:])
    skew = np.zeros((len(frames), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -omega[:, 2], omega[:, 1], -omega[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = omega[:, 2], -omega[:, 1], omega[:, 0]
    rates = np.zeros_like(frames)
    rates[:, :3, :3] = skew @ frames[:, :3, :3]
    rates[:, :3, 3] = _cross(omega, o) - moment
    return rates


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross's axis handling costs more than the arithmetic here)."""
    return np.stack((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), axis=1)


def segment_distances(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(N, M) Euclidean distance from each of N points to each of M segments start→end (a zero-length segment is
    its point)."""
    seg = end - start                                           # (M, 3)
    length2 = (seg * seg).sum(axis=1)
    rel = points[:, None, :] - start[None, :, :]                # (N, M, 3)
    t = (rel * seg).sum(axis=2) / np.where(length2 > 0, length2, 1.0)
    np.clip(t, 0.0, 1.0, out=t)
    gap = rel - t[:, :, None] * seg[None, :, :]
    return np.sqrt((gap * gap).sum(axis=2))


class ArmCapsules:
    """The capsule model of one arm type with the radii of the safety config; `pose(q, qd)` places it."""

    def __init__(self, arm: ArmModel, arm_config: ArmConfig, tool: ToolConfig) -> None:
        if arm.name not in LINK_OFFSETS_M:
            raise ValueError(f"no link offsets for arm {arm.name!r}: known are {sorted(LINK_OFFSETS_M)}")
        self.arm = arm
        upper, fore = LINK_OFFSETS_M[arm.name]
        r = arm_config
        # (name, (frame, multiple of its z axis), (frame, multiple), radius). DH: frame i's z is joint i+1's axis,
        # frames 1..3 share the direction of the shoulder, elbow and wrist-1 axes; o4 = o3 + d4 z3. A start on the
        # previous frame's z axis lies on the joint's axis, so each capsule is rigid in its end's frame.
        spec = (
            ("base", (0, 0.0), (1, 0.0), r.base_radius_m),
            ("shoulder", (1, 0.0), (1, upper), r.base_radius_m),
            ("upper_arm", (1, upper), (2, upper), r.upper_arm_radius_m),
            ("elbow", (2, upper), (2, fore), r.upper_arm_radius_m),
            ("forearm", (2, fore), (3, fore), r.forearm_radius_m),
            ("wrist_1", (3, fore), (4, 0.0), r.wrist_radius_m),
            ("wrist_2", (4, 0.0), (5, 0.0), r.wrist_radius_m),
            ("wrist_3", (5, 0.0), (6, 0.0), r.wrist_radius_m),
            ("tool", (6, 0.0), (6, tool.length_m), tool.radius_m),
        )
        self.names = tuple(s[0] for s in spec)
        self._start_frame = np.array([s[1][0] for s in spec])
        self._start_z = np.array([s[1][1] for s in spec])
        self._end_frame = np.array([s[2][0] for s in spec])
        self._end_z = np.array([s[2][1] for s in spec])
        self.radius = np.array([s[3] for s in spec], dtype=float)

    def pose(self, q: Vector, qd: Vector | None = None) -> ArmPose:
        """The capsules at joint angles `q` moving at joint speeds `qd` (rad, rad/s; None: at rest)."""
        frames = joint_frames(self.arm, q)
        rates = np.zeros_like(frames) if qd is None or not np.any(qd) else frame_rates(frames, qd)
        start, end = self._points(frames)
        start_v, end_v = self._points(rates)
        return ArmPose(frames, rates, start, end, self.radius, start_v, end_v, self.names, self._end_frame)

    def along(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The capsule segments along a joint trajectory `q` (N, 6), all states at once: start (N, M, 3),
        end (N, M, 3) and the frames (N, 7, 4, 4), as `pose` gives them one state at a time."""
        frames = joint_frames_along(self.arm, q)
        start, end = self._points(frames)
        return start, end, frames

    def _points(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Endpoints o_i + c z_i (over any leading axes of `frames`); linear in the frame, so it maps frame rates
        to endpoint velocities too."""
        a, b = frames[..., self._start_frame, :, :], frames[..., self._end_frame, :, :]      # (..., M, 4, 4)
        return (a[..., :3, 3] + self._start_z[:, None] * a[..., :3, 2],
                b[..., :3, 3] + self._end_z[:, None] * b[..., :3, 2])
