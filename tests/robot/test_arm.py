import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.robot.emulator.arm import HOME_Q, Arm, MotionError
from hil.robot.kinematics import UR10, UR10E, forward, matrix_to_pose
from hil.robot.modes import RobotMode, SafetyMode
from hil.robot.stopping import (
    BRAKING_DELAY_S,
    monitored_fraction,
    stopping_distance_m,
    stopping_time_s,
)

PERIOD = 0.002


def run(arm: Arm, seconds: float) -> None:
    for _ in range(round(seconds / arm.period_s)):
        arm.step()


def tcp_speed(arm: Arm) -> float:
    return float(np.linalg.norm(arm.tcp_speed[:3]))


def test_speedj_reaches_the_commanded_speed_scaled_by_the_slider():
    arm = Arm(UR10E, PERIOD)
    arm.speed_fraction = 0.5
    arm.speed_j([0.4, 0, 0, 0, 0, 0], acceleration=2.0)
    run(arm, 1.0)
    assert arm.qd[0] == pytest.approx(0.2)
    assert arm.speed_scaling == 1.0


def test_speedj_accelerates_at_the_commanded_rate():
    arm = Arm(UR10E, PERIOD)
    arm.speed_j([1.0, 0, 0, 0, 0, 0], acceleration=0.5)
    run(arm, 0.5)
    assert arm.qd[0] == pytest.approx(0.25, abs=0.005)


def test_the_limiter_holds_joint_speeds_and_reports_its_scaling():
    arm = Arm(UR10E, PERIOD)
    arm.speed_j([0, 0, 0, 0, 0, 10.0], acceleration=100.0)
    run(arm, 0.5)
    assert arm.qd[5] == pytest.approx(UR10E.joint_max_speed_rad_s[5])
    assert arm.speed_scaling == pytest.approx(UR10E.joint_max_speed_rad_s[5] / 10.0)


def test_the_limiter_holds_the_tcp_speed_limit():
    arm = Arm(UR10E, PERIOD)
    arm.speed_l([2.0, 0, 0, 0, 0, 0], acceleration=20.0)
    run(arm, 0.5)
    assert tcp_speed(arm) == pytest.approx(UR10E.max_tcp_speed_mps, rel=1e-3)
    assert arm.speed_scaling < 0.6


def test_movej_arrives_at_its_target_and_stops():
    arm = Arm(UR10, 0.008)
    target = [0.5, -1.2, 1.3, -1.6, -1.5, 0.2]
    arm.move_j(target, speed=1.0, acceleration=2.0)
    run(arm, 3.0)
    assert arm.motion_done
    assert arm.q == pytest.approx(target, abs=1e-6)
    assert np.all(arm.qd == 0)


def test_movel_follows_a_straight_line_to_the_pose():
    arm = Arm(UR10E, PERIOD)
    start = arm.tcp_pose.copy()
    goal = start.copy()
    goal[:3] += (0.1, 0.05, -0.1)
    arm.move_l(goal, speed=0.25, acceleration=1.2)
    off_line = 0.0
    direction = (goal[:3] - start[:3]) / np.linalg.norm(goal[:3] - start[:3])
    for _ in range(1500):
        arm.step()
        rel = arm.tcp_pose[:3] - start[:3]
        off_line = max(off_line, float(np.linalg.norm(rel - rel @ direction * direction)))
    assert arm.motion_done
    assert arm.tcp_pose[:3] == pytest.approx(goal[:3], abs=1e-5)
    assert off_line < 2e-3


@settings(max_examples=25)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.sampled_from([UR10, UR10E]))
def test_protective_stop_stays_inside_the_stopping_data(direction, model):
    arm = Arm(model, PERIOD)
    qd = np.asarray(direction) * np.array(model.joint_max_speed_rad_s) * 0.9
    arm.speed_j(qd, acceleration=40.0)
    run(arm, 0.3)
    v0 = tcp_speed(arm)
    start = arm.tcp_pose[:3].copy()
    arm.protective_stop()
    t, travelled, last = 0.0, 0.0, arm.tcp_pose[:3].copy()
    while not arm.at_standstill:
        arm.step()
        t += PERIOD
        allowed = monitored_fraction(t)
        assert np.all(np.abs(arm.qd) <= allowed * np.array(model.joint_max_speed_rad_s) + 1e-9)
        assert tcp_speed(arm) <= allowed * model.max_tcp_speed_mps + 1e-9
        travelled += float(np.linalg.norm(arm.tcp_pose[:3] - last))
        last = arm.tcp_pose[:3].copy()
        assert t < 1.0
    assert t <= stopping_time_s(v0) + PERIOD
    assert travelled <= stopping_distance_m(v0) + 1e-9
    assert np.linalg.norm(arm.tcp_pose[:3] - start) <= stopping_distance_m(v0) + 1e-9
    assert arm.safety_mode == SafetyMode.PROTECTIVE_STOP


def test_braking_begins_in_the_next_controller_period():
    arm = Arm(UR10E, PERIOD)
    arm.speed_j([1.0, 0, 0, 0, 0, 0], acceleration=10.0)
    run(arm, 0.3)
    before = arm.qd[0]
    arm.protective_stop()
    arm.step()
    assert arm.qd[0] < before
    assert PERIOD < BRAKING_DELAY_S


def test_protective_stop_cannot_be_unlocked_within_5_s():
    arm = Arm(UR10E, PERIOD)
    arm.protective_stop()
    run(arm, 4.9)
    assert not arm.unlock_protective_stop()
    assert arm.safety_mode == SafetyMode.PROTECTIVE_STOP
    run(arm, 0.11)
    assert arm.unlock_protective_stop()
    assert arm.safety_mode == SafetyMode.NORMAL


def test_motion_is_refused_during_a_protective_stop():
    arm = Arm(UR10E, PERIOD)
    arm.protective_stop()
    with pytest.raises(MotionError, match="PROTECTIVE_STOP"):
        arm.speed_j([0.1] * 6, 1.0)


def test_a_slow_stopj_is_held_to_the_stopping_envelope():
    arm = Arm(UR10E, PERIOD)
    arm.speed_j([2.0, 0, 0, 0, 0, 0], acceleration=40.0)
    run(arm, 0.3)
    arm.stop(0.1)                   # would take 20 s as commanded
    run(arm, 0.5 + PERIOD)
    assert arm.at_standstill and arm.motion_done


def test_stopj_decelerates_as_commanded_when_that_is_fast_enough():
    arm = Arm(UR10E, PERIOD)
    arm.speed_j([0.5, 0, 0, 0, 0, 0], acceleration=40.0)
    run(arm, 0.2)
    arm.stop(4.0)
    run(arm, 0.1)
    assert arm.qd[0] == pytest.approx(0.1, abs=0.01)


def test_emergency_stop_powers_the_arm_off_at_standstill():
    arm = Arm(UR10E, PERIOD)
    arm.speed_j([0.5, 0, 0, 0, 0, 0], acceleration=40.0)
    run(arm, 0.2)
    arm.emergency_stop(system=True)
    run(arm, 0.6)
    assert arm.safety_mode == SafetyMode.SYSTEM_EMERGENCY_STOP
    assert arm.robot_mode == RobotMode.POWER_OFF
    assert arm.release_emergency_stop()
    arm.power_on()
    assert arm.robot_mode == RobotMode.IDLE
    arm.brake_release()
    assert arm.robot_mode == RobotMode.RUNNING and arm.can_move


def test_joints_stop_at_their_range():
    arm = Arm(UR10E, PERIOD, q=(2 * math.pi - 0.01, *HOME_Q[1:]))
    arm.speed_j([1.0, 0, 0, 0, 0, 0], acceleration=40.0)
    run(arm, 0.2)
    assert arm.q[0] == pytest.approx(2 * math.pi)
    assert arm.qd[0] == 0.0


def test_the_reported_pose_is_the_forward_kinematics_with_the_tcp_offset():
    arm = Arm(UR10E, PERIOD)
    arm.tcp_offset = np.array([0, 0, 0.1, 0, 0, 0])
    arm.set_q([0.3, -1.0, 1.2, -1.4, -1.5, 0.4])
    flange = forward(UR10E, arm.q)
    assert arm.flange_pose == pytest.approx(matrix_to_pose(flange))
    assert arm.tcp_pose[:3] == pytest.approx(flange[:3, 3] + flange[:3, 2] * 0.1)


@pytest.mark.parametrize("bad", [[math.nan] * 6, [0.1] * 5])
def test_non_finite_or_short_targets_are_a_motion_error(bad):
    with pytest.raises(MotionError, match="6 finite"):
        Arm(UR10E, PERIOD).speed_j(bad, 1.0)
