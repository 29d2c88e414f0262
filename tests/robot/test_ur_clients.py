"""The real ur_rtde 1.6.5 receive, IO, control and dashboard clients against the UR emulator in its own process."""

import math
import threading
import time

import dashboard_client
import numpy as np
import pytest
import rtde_control
import rtde_io
import rtde_receive

from fixtures.plugin import call_failed
from fixtures.robot import emulator_events
from fixtures.waits import wait_for
from hil.robot.kinematics import arm_for_series
from hil.robot.modes import RobotMode, RuntimeState, SafetyMode, SafetyStatusBits
from hil.robot.stopping import monitored_fraction, stopping_distance_m

#: Each test waits on the UR emulator's real time (moves, a 5 s unlock, a stall): not in test-fast
pytestmark = pytest.mark.slow

BOTH = pytest.mark.parametrize("ur_series", ["e", "cb3"], indirect=True)
RATE = {"e": 500.0, "cb3": 125.0}


@pytest.fixture
def clients(robot_host, request):
    """Factory for ur_rtde clients on the robot under test; disconnects them after the test."""
    made = []

    def make(kind, *args, **kwargs):
        client = {"receive": rtde_receive.RTDEReceiveInterface, "io": rtde_io.RTDEIOInterface,
                  "control": rtde_control.RTDEControlInterface,
                  "dashboard": dashboard_client.DashboardClient}[kind](robot_host, *args, **kwargs)
        if kind == "dashboard":
            client.connect()
        made.append(client)
        return client

    yield make
    # ur_rtde's destructor disconnects, waiting half a second (without the GIL), and so does an explicit
    # disconnect() before it: only the destructor, side by side. A failed test's traceback keeps its clients alive
    # past this teardown, and a destructor run later, the emulator gone, reconnected inside the destructor and
    # aborted the worker: those are disconnected explicitly first (a disconnected client does not reconnect)
    explicit = call_failed(request.node)
    threads = [threading.Thread(target=_disconnect, args=([client], explicit)) for client in made]
    made.clear()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(10.0)


def _disconnect(holder, explicit):
    client = holder.pop()
    if explicit:
        client.disconnect()
    del client                            # the last reference (unless a traceback holds one): the destructor runs here


def states(emulator):
    return emulator_events(emulator, "state")


@BOTH
def test_receive_reads_the_emulated_state(ur_emulator, clients, ur_series):
    r = clients("receive")
    truth = ur_emulator.state()
    assert r.getActualQ() == pytest.approx(truth["q"])
    assert r.getActualTCPPose() == pytest.approx(truth["tcp"])
    assert r.getSafetyMode() == SafetyMode.NORMAL and r.getRobotMode() == RobotMode.RUNNING
    assert r.getRuntimeState() == RuntimeState.STOPPED
    assert r.getSafetyStatusBits() == SafetyStatusBits.NORMAL_MODE
    assert r.getSpeedScaling() == 1.0 and r.getTargetSpeedFraction() == 1.0
    first = r.getTimestamp()
    wait_for(lambda: r.getTimestamp() > first + 0.1, 5.0, "the controller timestamp to advance")
    steps = (r.getTimestamp() - first) * RATE[ur_series]
    assert steps == pytest.approx(round(steps), abs=1e-6)        # controller time moves in whole periods


def test_receive_streams_live_state(clients):
    r = clients("receive")
    assert r.isConnected() and len(r.getActualQ()) == 6
    assert r.getSafetyMode() in set(SafetyMode) and r.getRobotMode() in set(RobotMode)
    first = r.getTimestamp()
    wait_for(lambda: r.getTimestamp() > first, 5.0, "the controller timestamp to advance")


def test_receive_refuses_a_variable_the_controller_lacks(clients):
    with pytest.raises(RuntimeError, match="no_such_variable"):
        clients("receive", -1.0, ["timestamp", "no_such_variable"])


@BOTH
def test_slider_scales_speedj(ur_emulator, clients, ur_series):
    r, io, c = clients("receive"), clients("io"), clients("control")
    assert io.setSpeedSlider(0.5)
    wait_for(lambda: r.getTargetSpeedFraction() == 0.5, 5.0, "target_speed_fraction 0.5")
    assert r.getSpeedScaling() == 1.0                        # the slider is not the trajectory scaling
    assert c.speedJ([0.4, 0, 0, 0, 0, 0], 2.0, 0.0)
    wait_for(lambda: abs(r.getActualQd()[0] - 0.2) < 1e-9, 5.0, "qd[0] = 0.4 x 0.5")

    def at_speed():                       # the states logged at the slider's speed (counted, not timed)
        found = [s for s in states(ur_emulator) if s["qd"][0] == pytest.approx(0.2, abs=1e-12)]
        return found if len(found) > 10 else None

    cruising = wait_for(at_speed, 5.0, "more than 10 states logged cruising at 0.2 rad/s")
    first, last = cruising[0], cruising[-1]
    assert (last["q"][0] - first["q"][0]) / (last["timestamp"] - first["timestamp"]) == pytest.approx(0.2)
    slider = emulator_events(ur_emulator, "command", name="speed_slider")
    assert slider and slider[-1]["args"]["fraction"] == 0.5
    c.speedStop(10.0)


def test_io_outputs_show_and_a_second_io_client_gets_in_use(ur_emulator, clients):
    r, io = clients("receive"), clients("io")
    assert io.setStandardDigitalOut(2, True)
    wait_for(lambda: r.getActualDigitalOutputBits() == 4, 5.0, "digital output 2")
    with pytest.raises(RuntimeError, match="already in use"):
        clients("io")


@BOTH
def test_stopj_stops_the_arm_inside_the_stopping_data(ur_emulator, clients, ur_series):
    r, c = clients("receive"), clients("control")
    arm = arm_for_series(ur_series)
    assert c.speedJ([1.0, -0.5, 0, 0, 0, 0], 5.0, 0.0)
    wait_for(lambda: abs(r.getActualQd()[0] - 1.0) < 1e-6, 5.0, "full speed")
    speed = float(np.linalg.norm(r.getActualTCPSpeed()[:3]))
    issued = time.monotonic()
    c.stopJ(0.5)                                              # slower than the stopping data allow
    # at standstill when stopJ returns; the receive stream's newest state can be a few periods behind on a busy host
    wait_for(lambda: max(abs(v) for v in r.getActualQd()) == 0.0, 1.0, "standstill after stopJ")
    command = emulator_events(ur_emulator, "command", name="stopJ")[-1]
    assert issued <= command["t"]
    # the stop event is the period the controller applied the command in, on its own clock: a busy host may run its
    # periods late and write a state's line after a command that came later, so host time would misplace it
    braking_from = command["timestamp"]

    def logged_to_standstill() -> tuple[dict, list] | None:   # the emulator's log may trail the stream on a busy host
        logged = states(ur_emulator)
        after = [s for s in logged if s["timestamp"] > braking_from]
        if not any(max(abs(v) for v in s["qd"]) == 0 for s in after):
            return None
        return [s for s in logged if s["timestamp"] <= braking_from][-1], after

    at_stop, after = wait_for(logged_to_standstill, 5.0, "the emulator's log to show the standstill",
                              interval_s=0.05)
    moving = [s for s in after if max(abs(v) for v in s["qd"]) > 0]
    for s in moving:
        for qd, limit in zip(s["qd"], arm.joint_max_speed_rad_s, strict=True):
            assert abs(qd) <= monitored_fraction(s["timestamp"] - braking_from) * limit + 1e-9
    end = next(s for s in after if max(abs(v) for v in s["qd"]) == 0)
    travelled = math.dist(end["tcp"][:3], at_stop["tcp"][:3])
    assert travelled <= stopping_distance_m(speed)


def test_protective_stop_holds_until_unlocked_5_s_later(ur_emulator, clients):
    r, c, d = clients("receive"), clients("control"), clients("dashboard")
    assert c.speedJ([0.5, 0, 0, 0, 0, 0], 5.0, 0.0)
    wait_for(lambda: r.getActualQd()[0] > 0.49, 5.0, "the arm moving")
    assert c.triggerProtectiveStop()
    wait_for(r.isProtectiveStopped, 5.0, "the protective-stopped bit")
    assert r.getSafetyMode() == SafetyMode.PROTECTIVE_STOP
    wait_for(lambda: max(abs(v) for v in r.getActualQd()) == 0.0, 1.0, "standstill within the stopping time")
    wait_for(lambda: not c.isProgramRunning(), 2.0, "the control script to stop")
    assert not c.speedJ([0.5, 0, 0, 0, 0, 0], 5.0, 0.0)
    with pytest.raises(RuntimeError, match="5s after occurrence"):
        d.unlockProtectiveStop()
    # The 5 s are the controller's: its clock, as the receive stream gives it, passed the stop before this was read
    # (a busy host's emulator, more than 25 periods behind, drops the backlog, so its clock may lag the host's)
    stopped_at = r.getTimestamp()
    wait_for(lambda: r.getTimestamp() >= stopped_at + 5.01, 15.0, "5 s of controller time after the stop")
    d.unlockProtectiveStop()
    wait_for(lambda: r.getSafetyMode() == SafetyMode.NORMAL, 5.0, "normal mode after the unlock")
    assert c.reuploadScript()
    wait_for(c.isProgramRunning, 5.0, "the control script to run again")
    assert c.speedJ([0.1, 0, 0, 0, 0, 0], 5.0, 0.0)
    c.speedStop(10.0)


def test_watchdog_stops_the_program_when_kicks_stop(ur_emulator, clients):
    r, c = clients("receive"), clients("control")
    assert c.setWatchdog(5.0)                   # 200 ms: ten kick intervals, so a busy host's late kick is no stop
    assert c.speedJ([0.3, 0, 0, 0, 0, 0], 5.0, 0.0)
    for _ in range(20):
        assert c.kickWatchdog()
        time.sleep(0.02)
    assert c.isProgramRunning()
    wait_for(lambda: not c.isProgramRunning(), 2.0, "the watchdog to stop the program")
    wait_for(lambda: max(abs(v) for v in r.getActualQd()) == 0.0, 1.0, "the arm to stop")
    assert emulator_events(ur_emulator, "program", action="stopped", reason="watchdog")


def test_receive_reconnects_after_a_stall_that_killed_it(ur_emulator, clients):
    r = clients("receive")
    ur_emulator.inject("stall", seconds=4.5)          # well past the 2.5 s: a late last read cannot outlive it
    wait_for(lambda: not r.isConnected(), 6.0, "ur_rtde's receive thread to give up (2.5 s)")
    frozen = r.getTimestamp()
    time.sleep(0.8)
    assert r.reconnect()
    wait_for(lambda: r.getTimestamp() > frozen + 1.0, 5.0, "fresh state after the reconnect")


def test_control_needs_the_script_port(ur_emulator, clients):
    ur_emulator.inject("refuse_script")
    with pytest.raises(RuntimeError, match="refused"):
        clients("control")
    ur_emulator.inject("accept_script")
    assert clients("control").isProgramRunning()


def test_remote_control_is_checked_and_can_be_skipped(tmp_path, rig):
    from hil.robot.emulator.process import EmulatorProcess
    if not rig.emulated:
        pytest.skip("needs the UR emulator in local control")
    with EmulatorProcess(local_control=True) as emulator:
        with pytest.raises(RuntimeError, match="remote control"):
            rtde_control.RTDEControlInterface(emulator.host)
        flags = rtde_control.RTDEControlInterface.Flags
        c = rtde_control.RTDEControlInterface(
            emulator.host, -1.0, int(flags.FLAG_UPLOAD_SCRIPT) | int(flags.FLAG_DISABLE_REMOTE_CONTROL_CHECK))
        assert c.isProgramRunning()
        c.disconnect()


def test_emergency_stop_from_outside(ur_emulator, clients):
    r, c = clients("receive"), clients("control")
    ur_emulator.inject("emergency_stop")
    wait_for(r.isEmergencyStopped, 5.0, "the emergency-stopped bit")
    assert r.getSafetyMode() == SafetyMode.ROBOT_EMERGENCY_STOP
    wait_for(lambda: r.getRobotMode() == RobotMode.POWER_OFF, 2.0, "power off after the stop")
    wait_for(lambda: not c.isProgramRunning(), 2.0, "the program to stop")


def test_moves_reach_their_targets_and_stop_script_ends_the_program(ur_emulator, clients):
    r, c = clients("receive"), clients("control")
    target = [0.3, -1.4, 1.4, -1.6, -1.5, 0.1]
    assert c.moveJ(target, 1.0, 2.0)
    # the receive stream's newest state can be a few periods behind the move's end on a busy host
    wait_for(lambda: r.getActualQ() == pytest.approx(target, abs=1e-6), 2.0, "moveJ at its target")
    pose = list(r.getActualTCPPose())
    pose[2] -= 0.1
    assert c.moveL(pose, 0.25, 1.2)
    wait_for(lambda: r.getActualTCPPose()[:3] == pytest.approx(pose[:3], abs=1e-4), 2.0, "moveL at its target")
    assert c.servoJ(target, 0.5, 0.5, 0.008, 0.1, 300)
    wait_for(lambda: r.getActualQ() == pytest.approx(target, abs=1e-4), 5.0, "servoJ to the target")
    assert c.servoStop(2.0)
    assert c.speedL([0.05, 0, 0, 0, 0, 0], 1.0, 0.0)
    wait_for(lambda: abs(r.getActualTCPSpeed()[0] - 0.05) < 1e-3, 5.0, "speedL at 5 cm/s")
    assert c.speedStop(2.0)
    c.stopScript()
    wait_for(lambda: not c.isProgramRunning(), 2.0, "the program to end")
    assert not c.speedJ([0.1, 0, 0, 0, 0, 0], 1.0, 0.0)


def test_dashboard_speaks_urs_wording(ur_emulator, clients):
    d = clients("dashboard")
    assert d.robotmode() == "Robotmode: RUNNING"
    assert d.safetystatus() == "Safetystatus: NORMAL"
    assert d.polyscopeVersion() == "5.11.1.108318"
    assert d.isInRemoteControl()
    assert not d.running()
    d.loadURP("demo.urp")
    d.play()
    assert d.running() and d.programState().startswith("PLAYING")
    d.pause()
    assert d.programState().startswith("PAUSED")
    d.stop()
    assert d.programState().startswith("STOPPED")
    names = [e["name"] for e in emulator_events(ur_emulator, "command", source="dashboard")]
    assert "load demo.urp" in names and "stop" in names
