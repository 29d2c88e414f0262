"""The arm's work: its home is where the radar scenes put the flange, its path keeps the tool vertical, and the
speedJ it streams heads along the path and turns at its ends."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.robot.kinematics import UR10, UR10E, forward
from hil.scenarios.motion import (
    ARRIVED_RAD,
    BASE_SWING_RAD,
    JOINT_SPEED_RAD_S,
    LIFT_M,
    ArmMotion,
    flange_at,
    home,
    solve_flange,
    waypoints,
)
from hil.scenes.poses import DEFAULT_FLANGE_POSE


@pytest.mark.parametrize("arm", [UR10E, UR10], ids=lambda a: a.name)
def test_home_puts_the_flange_where_the_scenes_expect_it(arm):
    assert np.allclose(forward(arm, home(arm)), DEFAULT_FLANGE_POSE, atol=1e-9)


@pytest.mark.parametrize("arm", [UR10E, UR10], ids=lambda a: a.name)
def test_the_path_swings_the_base_and_lifts_the_flange_with_the_tool_vertical(arm):
    low, high = waypoints(arm)
    assert high[0] - low[0] == pytest.approx(2 * BASE_SWING_RAD)
    for s in np.linspace(0.0, 1.0, 21):
        m = forward(arm, low + (high - low) * s)
        assert np.allclose(m[:3, 2], [0.0, 0.0, -1.0], atol=1e-6)            # tool straight down
        assert abs(m[2, 3] - 1.0) <= LIFT_M + 1e-9
        assert math.hypot(m[0, 3], m[1, 3]) == pytest.approx(0.5, abs=0.01)   # an arc around the base


def test_an_unreachable_flange_pose_is_refused():
    with pytest.raises(ValueError, match="no joint angles reach"):
        solve_flange(UR10E, flange_at(3.0))


def test_the_motion_heads_for_its_target_and_turns_there():
    low, high = waypoints(UR10E)
    motion = ArmMotion(None, (low, high))
    qd = motion.command(low)
    assert np.abs(qd).max() == pytest.approx(JOINT_SPEED_RAD_S)
    assert np.allclose(qd / np.abs(qd).max(), (high - low) / np.abs(high - low).max())
    near = high - (high - low) / np.abs(high - low).max() * 0.01
    assert np.abs(motion.command(near)).max() < JOINT_SPEED_RAD_S                # slowing to arrive
    back = motion.command(high - (high - low) * ARRIVED_RAD / 10)
    assert motion.target == 0 and motion.legs == 1 and np.dot(back, high - low) < 0
