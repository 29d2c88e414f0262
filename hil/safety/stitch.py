"""Each radar frame's points into the robot's base frame, with what the person detector needs about each point.

A module reports x, y, z in its own frame (TI: x right, y boresight, z up) and v, the radial velocity along the line
of sight from the module (negative = approaching the module). The board's extrinsic takes module → ring,
`ring_to_flange` ring → tool flange, and the flange pose of the latest robot state (forward kinematics of its
actual_q, the same chain the capsules use, so stitching and separation cannot disagree) flange → base.

The ring rides on the arm, so v mixes the person's motion with the module's own: v = (v_point - v_module) · u, with
u the unit line of sight. The module's velocity comes from the arm's frame rates; adding it back (v + v_module · u)
leaves the reflector's own radial speed, which is what a person's approach speed is judged by. This module knows
frames and transforms; it does not judge points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.board import Board
from hil.radar.frames import Frame
from hil.safety.separation import ArmPose


@dataclass(frozen=True)
class PointCloud:
    """Radar points in the base frame; every array has one row per point."""

    xyz: np.ndarray            # (N, 3) base frame [m]
    radial_mps: np.ndarray     # (N,) the reflector's own speed along the line of sight, + away from the module
    snr_db: np.ndarray         # (N,) side info SNR [dB]; NaN when the frame carried no side info
    range_m: np.ndarray        # (N,) distance from the module that saw it
    slot: np.ndarray           # (N,) int: the slot that saw it
    los: np.ndarray            # (N, 3) unit line of sight from that module to the point (base frame)

    def __len__(self) -> int:
        return len(self.xyz)

    @staticmethod
    def empty() -> PointCloud:
        return PointCloud(np.empty((0, 3)), np.empty(0), np.empty(0), np.empty(0), np.empty(0, dtype=np.int16),
                          np.empty((0, 3)))

    @staticmethod
    def concat(clouds: list[PointCloud]) -> PointCloud:
        if not clouds:
            return PointCloud.empty()
        if len(clouds) == 1:
            return clouds[0]
        return PointCloud(*(np.concatenate([getattr(c, name) for c in clouds]) for name in
                            ("xyz", "radial_mps", "snr_db", "range_m", "slot", "los")))


class Stitcher:
    """Places frames of the board's slots in the base frame; the per-slot transforms are computed once."""

    def __init__(self, board: Board) -> None:
        to_flange = board.ring.ring_to_flange()
        self.module_to_flange = {s.index: to_flange @ s.extrinsic() for s in board.slots}

    def module_origin(self, slot: int, pose: ArmPose) -> np.ndarray:
        """Base-frame position of slot `slot`'s module at `pose`."""
        return (pose.flange @ self.module_to_flange[slot])[:3, 3]

    def place(self, slot: int, frame: Frame, pose: ArmPose) -> PointCloud:
        """The frame's points in the base frame at `pose` (the arm when the frame arrived)."""
        pts = frame.points
        if pts is None or not len(pts):
            return PointCloud.empty()
        local = np.asarray(pts[:, :3], dtype=float)
        m = pose.flange @ self.module_to_flange[slot]
        xyz = local @ m[:3, :3].T + m[:3, 3]
        range_m = np.sqrt((local * local).sum(axis=1))
        line_of_sight = (xyz - m[:3, 3]) / np.where(range_m > 0, range_m, 1.0)[:, None]
        module_velocity = pose.velocity_of(-1, self.module_to_flange[slot][:3, 3])[0]
        radial = np.asarray(pts[:, 3], dtype=float) + line_of_sight @ module_velocity
        side = frame.side_info
        if side is not None and len(side) == len(pts):
            snr = np.asarray(side[:, 0], dtype=float) * 0.1
        else:
            snr = np.full(len(pts), np.nan)
        return PointCloud(xyz, radial, snr, range_m, np.full(len(pts), slot, dtype=np.int16), line_of_sight)
