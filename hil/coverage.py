"""Which modules see a point: the ring's field-of-view geometry, shared by the board checks and the safety path.

A module sees a point when the point lies within half its azimuth and elevation fields of view of its boresight,
measured from the module's own position on the ring (so parallax near the ring counts). Works in the ring frame.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from hil.board import Board, rotation


def seen_by(board: Board, points_ring: np.ndarray, slots: Iterable[int] | None = None) -> np.ndarray:
    """Boolean (N, S) matrix: does slot s (of `slots`, default all) see point n (ring-frame (N, 3) array)?"""
    pts = np.atleast_2d(np.asarray(points_ring, dtype=float))
    chosen = list(range(len(board.slots))) if slots is None else list(slots)
    half_az = np.radians(board.radar.fov_azimuth_deg / 2)
    half_el = np.radians(board.radar.fov_elevation_deg / 2)
    out = np.zeros((len(pts), len(chosen)), dtype=bool)
    for j, s in enumerate(chosen):
        m = np.linalg.inv(board.slot(s).extrinsic())          # ring -> module frame (x right, y boresight, z up)
        local = pts @ m[:3, :3].T + m[:3, 3]
        x, y, z = local[:, 0], local[:, 1], local[:, 2]
        az = np.arctan2(x, y)
        el = np.arctan2(z, np.hypot(x, y))
        out[:, j] = (y > 0) & (np.abs(az) <= half_az) & (np.abs(el) <= half_el)
    return out


def ring_plane_points(board: Board, range_m: float, step_deg: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Points at `range_m` from the ring's centre in its plane, one per azimuth step; returns (azimuths_deg, points)."""
    az = np.arange(0.0, 360.0, step_deg)
    # Azimuth is measured like the slot angles: about the ring axis, from slot 0's boresight.
    base = board.slot(0).boresight()
    pts = np.array([rotation(board.ring.axis, a) @ base * range_m for a in az])
    return az, pts


def azimuth_coverage(board: Board, range_m: float, slots: Iterable[int] | None = None,
                     step_deg: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(azimuths_deg, count of modules among `slots` that see each azimuth at `range_m` in the ring plane)."""
    az, pts = ring_plane_points(board, range_m, step_deg)
    return az, seen_by(board, pts, slots).sum(axis=1)

