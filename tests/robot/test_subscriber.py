import pytest

from hil.errors import DeviceDisconnected, ProtocolError
from hil.robot.emulator.process import free_loopback_host
from hil.robot.kinematics import arm_for_series, forward
from hil.robot.subscriber import RobotPose, RtdeSubscriber


def test_it_follows_the_controller_state(ur_emulator, ur_series):
    with RtdeSubscriber(ur_emulator.host, fields=("actual_q", "actual_TCP_pose", "safety_mode")) as sub:
        first = sub.wait_for_sample(5.0)
        assert first.q == pytest.approx(ur_emulator.state()["q"])
        assert sub.version[0] == (5 if ur_series == "e" else 3)
        later = sub.wait_for_sample(5.0)
        assert later.timestamp > first.timestamp
        arm = arm_for_series(ur_series)
        assert RobotPose(sub, arm).flange_pose() == pytest.approx(forward(arm, later.q))


def test_the_controller_losing_the_connection_shows(ur_emulator):
    with RtdeSubscriber(ur_emulator.host) as sub:
        sub.wait_for_sample(5.0)
        ur_emulator.inject("drop", servers=["rtde"])
        from fixtures.waits import wait_for
        wait_for(lambda: not sub.connected, 5.0, "the subscriber to see the drop")
        assert sub.latest() is not None


def test_unknown_fields_are_a_protocol_error_naming_them(ur_emulator):
    with pytest.raises(ProtocolError, match="no_such_field"):
        RtdeSubscriber(ur_emulator.host, fields=("actual_q", "no_such_field")).start()


def test_no_controller_is_a_clear_error():
    with pytest.raises(DeviceDisconnected, match="cannot connect"):
        RtdeSubscriber(free_loopback_host(), timeout_s=1.0).start()
