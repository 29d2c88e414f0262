"""Stitching: module frame -> ring -> flange -> base against hand-computed transforms; ego-motion removed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.board import load_board
from hil.radar.frames import Frame
from hil.robot.kinematics import UR10E
from hil.safety.config import load_safety_config
from hil.safety.separation import ArmCapsules
from hil.safety.stitch import PointCloud, Stitcher

BOARD = load_board()
CONFIG = load_safety_config()
CAPSULES = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool)


def test_module_to_flange_for_slot_0_and_slot_1_by_hand():
    # Module -> ring: Rx(90) then the slot angle about the ring's y axis; the module sits 50 mm out along its
    # boresight. Ring -> flange: Rx(90), then the ring's centre at z = -45 mm in the flange frame.
    stitcher = Stitcher(BOARD)
    rotate = lambda p: np.array([p[0], -p[2], p[1]])                   # Rx(90): (x, y, z) -> (x, -z, y)
    ring_to_flange = lambda p: rotate(p) + [0.0, 0.0, -0.045]
    for slot, angle in ((0, 0.0), (1, 60.0)):
        a = math.radians(angle)
        boresight_ring = np.array([math.sin(a), 0.0, math.cos(a)])
        m = stitcher.module_to_flange[slot]
        np.testing.assert_allclose(m[:3, 3], ring_to_flange(0.05 * boresight_ring), atol=1e-12)
        point_module = np.array([0.0, 1.0, 0.0, 1.0])                      # 1 m along the boresight
        np.testing.assert_allclose((m @ point_module)[:3], ring_to_flange(1.05 * boresight_ring), atol=1e-12)
        up_module = np.array([0.0, 0.0, 1.0, 0.0])                         # the module's z is the ring's -y
        np.testing.assert_allclose((m @ up_module)[:3], rotate(np.array([0.0, -1.0, 0.0])), atol=1e-12)


def frame_of(points, side=None):
    pts = np.asarray(points, np.float32)
    return Frame(1, points=pts, side_info=None if side is None else np.asarray(side, np.int16))


def test_place_composes_with_the_flange_pose():
    stitcher = Stitcher(BOARD)
    pose = CAPSULES.pose((0.3, -1.2, 1.1, -0.4, 0.9, 0.2))
    pts = [[0.1, 1.2, -0.2, 0.0], [-0.5, 2.0, 0.4, 0.3]]
    cloud = stitcher.place(2, frame_of(pts, [[150, 10], [95, 10]]), pose)
    m = pose.flange @ stitcher.module_to_flange[2]
    expected = (np.c_[np.asarray(pts)[:, :3], np.ones(2)] @ m.T)[:, :3]
    np.testing.assert_allclose(cloud.xyz, expected, atol=1e-6)
    np.testing.assert_allclose(cloud.range_m, np.linalg.norm(np.asarray(pts, np.float32)[:, :3], axis=1))
    np.testing.assert_allclose(cloud.snr_db, [15.0, 9.5])
    assert cloud.slot.tolist() == [2, 2]
    np.testing.assert_allclose(stitcher.module_origin(2, pose), m[:3, 3])


def test_radial_velocity_at_rest_is_what_the_radar_reported():
    cloud = Stitcher(BOARD).place(0, frame_of([[0, 1, 0, -1.25]]), CAPSULES.pose(np.zeros(6)))
    assert cloud.radial_mps[0] == pytest.approx(-1.25)


def test_a_static_reflector_seen_from_the_moving_ring_has_no_speed_of_its_own():
    stitcher = Stitcher(BOARD)
    q, qd = np.array([0.2, -1.4, 1.3, -1.0, -1.5, 0.1]), np.array([0.6, -0.3, 0.4, 0.5, -0.7, 0.9])
    pose = CAPSULES.pose(q, qd)
    m = pose.flange @ stitcher.module_to_flange[3]
    local = np.array([[0.3, 1.5, -0.2], [-0.6, 0.8, 0.5]])
    world = local @ m[:3, :3].T + m[:3, 3]
    # what the moving module measures: (0 - v_module) . line of sight, v_module from a finite difference
    dt = 1e-6
    later = CAPSULES.pose(q + qd * dt)
    v_module = ((later.flange @ stitcher.module_to_flange[3])[:3, 3] - m[:3, 3]) / dt
    los = (world - m[:3, 3]) / np.linalg.norm(world - m[:3, 3], axis=1)[:, None]
    measured = -(los @ v_module)
    assert np.abs(measured).max() > 0.1                       # the ring's motion shows in the raw Doppler
    cloud = stitcher.place(3, frame_of(np.c_[local, measured]), pose)
    np.testing.assert_allclose(cloud.radial_mps, 0.0, atol=1e-5)


def test_frames_without_side_info_or_points():
    stitcher = Stitcher(BOARD)
    pose = CAPSULES.pose(np.zeros(6))
    cloud = stitcher.place(0, frame_of([[0, 1, 0, 0]]), pose)
    assert np.isnan(cloud.snr_db).all()
    assert len(stitcher.place(0, Frame(1), pose)) == 0
    assert len(stitcher.place(0, frame_of(np.zeros((0, 4))), pose)) == 0


def test_concat_keeps_rows_together():
    stitcher = Stitcher(BOARD)
    pose = CAPSULES.pose(np.zeros(6))
    a = stitcher.place(0, frame_of([[0, 1, 0, 0]]), pose)
    b = stitcher.place(4, frame_of([[0, 2, 0, 0], [0, 3, 0, 0]]), pose)
    both = PointCloud.concat([a, b])
    assert len(both) == 3 and both.slot.tolist() == [0, 4, 4]
    assert len(PointCloud.concat([])) == 0
