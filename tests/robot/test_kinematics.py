import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.robot.kinematics import (
    UR10,
    UR10E,
    arm_for_series,
    forward,
    jacobian,
    joint_frames,
    matrix_to_pose,
    pose_to_matrix,
    tcp_speed,
)

angles = st.lists(st.floats(-2 * math.pi, 2 * math.pi), min_size=6, max_size=6)


@pytest.mark.parametrize("arm", [UR10, UR10E])
def test_zero_pose_puts_the_flange_where_the_dh_table_says(arm):
    # At q = 0 a UR arm lies stretched along -x: x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    expected = (arm.a[1] + arm.a[2], -(arm.d[3] + arm.d[5]), arm.d[0] - arm.d[4])
    assert forward(arm, [0.0] * 6)[:3, 3] == pytest.approx(expected, abs=1e-12)


def test_ur10e_zero_pose_matches_the_published_figure():
    assert forward(UR10E, [0.0] * 6)[:3, 3] == pytest.approx((-1.18425, -0.2907, 0.06085), abs=1e-9)


def test_joint_frames_start_at_the_base_and_end_at_the_flange():
    q = [0.1, -1.2, 1.4, -0.3, 0.7, 2.0]
    frames = joint_frames(UR10E, q)
    assert frames.shape == (7, 4, 4)
    assert np.array_equal(frames[0], np.eye(4))
    assert np.allclose(frames[-1], forward(UR10E, q))
    # the shoulder frame sits d1 above the base whatever the base angle
    assert frames[1][:3, 3] == pytest.approx((0, 0, UR10E.d[0]))


def test_series_names_select_the_arm():
    assert arm_for_series("cb3") is UR10 and arm_for_series("e") is UR10E
    with pytest.raises(ValueError, match="series"):
        arm_for_series("cb2")


def test_wrong_joint_count_is_refused():
    with pytest.raises(ValueError, match="6 joint values"):
        forward(UR10, [0.0] * 5)


@settings(max_examples=60)
@given(angles)
def test_rotations_stay_orthonormal(q):
    r = forward(UR10E, q)[:3, :3]
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)


@settings(max_examples=60)
@given(angles, st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_jacobian_matches_the_finite_difference_of_forward(q, direction):
    qd = np.asarray(direction)
    h = 1e-6
    t0 = forward(UR10, q)
    t1 = forward(UR10, np.asarray(q) + h * qd)
    linear = (t1[:3, 3] - t0[:3, 3]) / h
    skew = (t1[:3, :3] - t0[:3, :3]) / h @ t0[:3, :3].T
    angular = np.array((skew[2, 1], skew[0, 2], skew[1, 0]))
    speed = tcp_speed(UR10, q, qd)
    assert np.allclose(speed[:3], linear, atol=1e-4)
    assert np.allclose(speed[3:], angular, atol=1e-4)
    assert np.allclose(jacobian(UR10, q) @ qd, speed)


@settings(max_examples=100)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.floats(0, math.pi - 1e-6))
def test_pose_round_trips_through_the_matrix(position, axis, angle):
    axis = np.asarray(axis)
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array((0.0, 0.0, 1.0))
    rotvec = axis / np.linalg.norm(axis) * angle
    pose = np.concatenate((position, rotvec))
    back = matrix_to_pose(pose_to_matrix(pose))
    assert np.allclose(back[:3], position)
    assert np.allclose(pose_to_matrix(back), pose_to_matrix(pose), atol=1e-9)
    assert np.linalg.norm(back[3:]) <= math.pi + 1e-9
