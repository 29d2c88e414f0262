"""UR10 (CB3) and UR10e forward kinematics in UR's own Denavit-Hartenberg convention.

Standard DH, one transform per joint: Rz(q_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i), angles in radians, lengths in
metres, base frame as the controller reports it (z up, `actual_TCP_pose` with no TCP offset configured = the tool
flange). Poses are UR's six-vectors [x, y, z, rx, ry, rz] with a rotation vector (axis times angle, angle in [0, π]).
This module is pure geometry: it knows nothing of RTDE, the emulator or the safety path.

Sources: DH values from Universal Robots' "Parameters for calculations of kinematics and dynamics" (support article
45257, valid for CB3 3.7 and e-Series 5.1). Joint ranges (±360° on every joint) and joint speeds (base and shoulder
120°/s, the others 180°/s) and the typical TCP speed (1 m/s) from the UR10 and UR10e technical specifications.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

JOINTS = 6
_DEG = math.pi / 180.0

#: A vector of floats as callers hold one: a list or tuple, or a 1-D float array.
Vector = Sequence[float] | npt.NDArray[np.float64]


@dataclass(frozen=True)
class ArmModel:
    """One arm type: its DH table and the limits the controller enforces."""

    name: str                                   # "UR10" (CB3) / "UR10e"
    d: tuple[float, ...]                        # DH link offsets (m)
    a: tuple[float, ...]                        # DH link lengths (m)
    alpha: tuple[float, ...]                    # DH link twists (rad)
    joint_min_rad: tuple[float, ...]
    joint_max_rad: tuple[float, ...]
    joint_max_speed_rad_s: tuple[float, ...]
    max_tcp_speed_mps: float                    # the tool speed the controller's trajectory limiter holds


_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
_RANGE = (tuple([-2 * math.pi] * JOINTS), tuple([2 * math.pi] * JOINTS))
_SPEED = (120 * _DEG, 120 * _DEG, 180 * _DEG, 180 * _DEG, 180 * _DEG, 180 * _DEG)

UR10 = ArmModel(
    name="UR10",
    d=(0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922),
    a=(0.0, -0.612, -0.5723, 0.0, 0.0, 0.0),
    alpha=_ALPHA,
    joint_min_rad=_RANGE[0],
    joint_max_rad=_RANGE[1],
    joint_max_speed_rad_s=_SPEED,
    max_tcp_speed_mps=1.0,
)

UR10E = ArmModel(
    name="UR10e",
    d=(0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655),
    a=(0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0),
    alpha=_ALPHA,
    joint_min_rad=_RANGE[0],
    joint_max_rad=_RANGE[1],
    joint_max_speed_rad_s=_SPEED,
    max_tcp_speed_mps=1.0,
)

SERIES = {"cb3": UR10, "e": UR10E}


def arm_for_series(series: str) -> ArmModel:
    """The arm of a controller series: "cb3" -> UR10, "e" -> UR10e."""
    try:
        return SERIES[series]
    except KeyError:
        raise ValueError(f"unknown controller series {series!r}: expected one of {sorted(SERIES)}") from None


def _joints(q: Vector) -> np.ndarray:
    joints = np.asarray(q, dtype=float)
    if joints.shape != (JOINTS,):
        raise ValueError(f"expected {JOINTS} joint values, got shape {joints.shape}")
    return joints


def joint_frames(arm: ArmModel, q: Vector) -> np.ndarray:
    """(7, 4, 4): the base frame, then the frame after each joint; [-1] is the tool flange."""
    joints = _joints(q)
    frames = np.empty((JOINTS + 1, 4, 4))
    frames[0] = np.eye(4)
    for i in range(JOINTS):
        ct, st = math.cos(joints[i]), math.sin(joints[i])
        ca, sa = math.cos(arm.alpha[i]), math.sin(arm.alpha[i])
        link = np.array((
            (ct, -st * ca, st * sa, arm.a[i] * ct),
            (st, ct * ca, -ct * sa, arm.a[i] * st),
            (0.0, sa, ca, arm.d[i]),
            (0.0, 0.0, 0.0, 1.0),
        ))
        frames[i + 1] = frames[i] @ link
    return frames



def joint_frames_along(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    """(N, 7, 4, 4): `joint_frames` at each row of the joint trajectory `q` (N, 6), all rows at once."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != JOINTS:
        raise ValueError(f"expected (N, {JOINTS}) joint values, got shape {q.shape}")
    n = len(q)
    frames = np.empty((n, JOINTS + 1, 4, 4))
    frames[:, 0] = np.eye(4)
    link = np.zeros((n, 4, 4))
    link[:, 3, 3] = 1.0
    for i in range(JOINTS):
        ct, st = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = math.cos(arm.alpha[i]), math.sin(arm.alpha[i])
        link[:, 0, 0], link[:, 0, 1], link[:, 0, 2], link[:, 0, 3] = ct, -st * ca, st * sa, arm.a[i] * ct
        link[:, 1, 0], link[:, 1, 1], link[:, 1, 2], link[:, 1, 3] = st, ct * ca, -ct * sa, arm.a[i] * st
        link[:, 2, 1], link[:, 2, 2], link[:, 2, 3] = sa, ca, arm.d[i]
        frames[:, i + 1] = frames[:, i] @ link
    return frames

def forward(arm: ArmModel, q: Vector) -> np.ndarray:
    """4x4 pose of the tool flange in the base frame."""
    return joint_frames(arm, q)[-1]


def jacobian(arm: ArmModel, q: Vector) -> np.ndarray:
    """6x6 geometric Jacobian of the flange: rows vx, vy, vz, wx, wy, wz (base frame) per unit joint speed."""
    return jacobian_from_frames(joint_frames(arm, q))


def jacobian_from_frames(frames: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
    """The geometric Jacobian of `point` (default: the last frame's origin) from `joint_frames`' output; pass the
    first k+1 frames for a point moved by the first k joints only."""
    n = len(frames) - 1                   # joints before the point (6 for the whole arm)
    axes = frames[:n, :3, 2]
    lever = (frames[-1][:3, 3] if point is None else point) - frames[:n, :3, 3]
    jac = np.empty((6, n))
    jac[0] = axes[:, 1] * lever[:, 2] - axes[:, 2] * lever[:, 1]
    jac[1] = axes[:, 2] * lever[:, 0] - axes[:, 0] * lever[:, 2]
    jac[2] = axes[:, 0] * lever[:, 1] - axes[:, 1] * lever[:, 0]
    jac[3:] = axes.T
    return jac


def tcp_speed(arm: ArmModel, q: Vector, qd: Vector) -> np.ndarray:
    """UR's `actual_TCP_speed` six-vector (linear m/s, angular rad/s, base frame) for joint speeds `qd`."""
    return jacobian(arm, q) @ _joints(qd)


def pose_to_matrix(pose: Vector) -> np.ndarray:
    """UR pose [x, y, z, rx, ry, rz] (rotation vector) -> 4x4 homogeneous transform."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (6,):
        raise ValueError(f"expected a 6-vector pose, got shape {p.shape}")
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(p[3:])
    m[:3, 3] = p[:3]
    return m


def rotation_matrix(rotvec: Vector) -> np.ndarray:
    """3x3 rotation of a rotation vector (Rodrigues' formula)."""
    x, y, z = (float(v) for v in rotvec)
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = x / angle, y / angle, z / angle
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return np.array(((t * x * x + c, t * x * y - s * z, t * x * z + s * y),
                     (t * x * y + s * z, t * y * y + c, t * y * z - s * x),
                     (t * x * z - s * y, t * y * z + s * x, t * z * z + c)))


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """The rotation vector (angle in [0, π]) of a 3x3 rotation matrix."""
    vee = np.array((r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]))
    cos = max(-1.0, min(1.0, (r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0))
    angle = math.atan2(float(np.linalg.norm(vee)) / 2.0, cos)          # well-conditioned at 0 and at π
    if angle < 1e-7:
        return vee / 2.0
    if angle < math.pi - 1e-2:
        return vee * (angle / (2.0 * math.sin(angle)))
    # near π the antisymmetric part vanishes: the axis comes from the symmetric part, its sign from what is left
    outer = ((r + r.T) / 2.0 - cos * np.eye(3)) / (1.0 - cos)          # = axis axisᵀ
    k = int(np.argmax(np.diag(outer)))
    axis = outer[k] / math.sqrt(max(outer[k, k], 1e-300))
    axis /= np.linalg.norm(axis)
    if axis @ vee < 0.0:
        axis = -axis
    return axis * angle


def matrix_to_pose(m: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform -> UR pose [x, y, z, rx, ry, rz], rotation angle in [0, π]."""
    m = np.asarray(m, dtype=float)
    if m.shape != (4, 4):
        raise ValueError(f"expected a 4x4 matrix, got shape {m.shape}")
    return np.concatenate((m[:3, 3], rotation_vector(m[:3, :3])))
