"""The UR emulator's safety inputs driven by the emulated safety I/O module, as a cabinet wires them.

The module runs in the emulator's process (`--can`) and drives the Safeguard Stop and Reduced Mode lines; the host
channel runs here on python-can's slcan backend. Ground truth is the controller's own state (safety mode, runtime
state) and its dashboard's answer.
"""

from __future__ import annotations

import socket
import time

import pytest
from can_cell import SDO_TIMEOUT_S, TEST_PARAMS

from fixtures.waits import wait_for
from hil.can.host import SafetyChannel, open_bus
from hil.can.resource import CanResource
from hil.can.srdo import State
from hil.robot.emulator.process import EmulatorProcess
from hil.robot.modes import (
    RuntimeState,
    SafetyMode,
    SafetyStatusBits,
    safety_status_bits,
)

pytestmark = pytest.mark.xdist_group("ur_can")
MARGIN_S = 0.5


def _dashboard(host: str, port: int, command: str) -> str:
    with socket.create_connection((host, port), timeout=5.0) as s:
        f = s.makefile("rwb")
        f.readline()
        f.write(command.encode() + b"\n")
        f.flush()
        return f.readline().decode().strip()


def _wait_mode(emu: EmulatorProcess, mode: SafetyMode, timeout_s: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if emu.state()["safety_mode"] == mode:
            return time.monotonic() - t0
        time.sleep(0.01)
    return None


def test_a_lost_srdo_stream_safeguard_stops_the_arm_and_waits_for_the_reset_input():
    reset = "input"                    # the automatic reset is tested with the lines driven by hand below
    resource = CanResource("slcan", "emulated", TEST_PARAMS, sleep_after_open_s=0.0)
    with EmulatorProcess(can=True, safeguard_reset=reset, can_timing=(TEST_PARAMS.sct_ms, TEST_PARAMS.srvt_ms)) as emu:
        channel = SafetyChannel(open_bus(resource, emu.can_channel), resource, sdo_timeout_s=SDO_TIMEOUT_S)
        try:
            channel.bring_up(timeout_s=10.0)
            channel.demand(State.RUN)
            assert _wait_mode(emu, SafetyMode.NORMAL, 10.0) is not None
            channel.demand(State.REDUCED)
            assert _wait_mode(emu, SafetyMode.REDUCED, 10.0) is not None, emu.safety_state()
            channel.demand(State.RUN)
            assert _wait_mode(emu, SafetyMode.NORMAL, 10.0) is not None
            t0 = emu.can_fault("loss").t
            deadline = TEST_PARAMS.stop_deadline_s
            assert _wait_mode(emu, SafetyMode.SAFEGUARD_STOP, deadline + MARGIN_S + 5.0) is not None
            stopped = emu.safety_state()["safeguard_stopped_at"] - t0      # the emulator's own clock stamps
            assert stopped <= deadline + MARGIN_S, f"SAFEGUARD_STOP {stopped * 1000:.1f} ms after the loss"
            assert _dashboard(emu.host, emu.ports["dashboard"], "safetymode") == "Safetymode: SAFEGUARD_STOP"
            assert _dashboard(emu.host, emu.ports["dashboard"], "safetystatus") == "Safetystatus: SAFEGUARD_STOP"
            assert safety_status_bits(SafetyMode.SAFEGUARD_STOP) & SafetyStatusBits.SAFEGUARD_STOPPED
            state = emu.can_state()
            # SRVT where the loss began between a pair's two frames (a preempted sender): the same loss detected
            assert state["fault"] in ("SCT", "SRVT") and state["outputs"] == 0, state
            # lines high again by hand (as after a module reset and a healthy stream)
            emu.safety_inputs(safeguard_a=True, safeguard_b=True, reduced_a=True, reduced_b=True)
            time.sleep(0.3)
            assert emu.state()["safety_mode"] == SafetyMode.SAFEGUARD_STOP, "left without the reset input"
            emu.safety_inputs(reset=True)
            assert _wait_mode(emu, SafetyMode.NORMAL, 10.0) is not None
        finally:
            channel.close()


def test_a_safeguard_stop_pauses_the_program_resumes_it_automatically_and_a_discrepancy_is_a_fault():
    with EmulatorProcess() as emu:
        with socket.create_connection((emu.host, emu.ports["script"]), timeout=5.0) as s:
            s.sendall(b"def prog():\n  speedj([0.1,0,0,0,0,0], 1.0, 30)\nend\n")
        end = time.monotonic() + 3.0
        while emu.state()["runtime_state"] != RuntimeState.PLAYING and time.monotonic() < end:
            time.sleep(0.02)
        assert emu.state()["runtime_state"] == RuntimeState.PLAYING
        emu.safety_inputs(safeguard_a=False, safeguard_b=False)
        assert _wait_mode(emu, SafetyMode.SAFEGUARD_STOP, 2.0) is not None
        # Cat 2: braked to standstill along the path on the controller's clock, power on, paused
        s = wait_for(lambda: (s := emu.state())["runtime_state"] == RuntimeState.PAUSED
                     and max(abs(v) for v in s["qd"]) == 0.0 and s, 5.0, "standstill, paused")
        assert s["robot_mode"] == 7
        emu.safety_inputs(safeguard_a=True, safeguard_b=True)
        end = time.monotonic() + 2.0
        while emu.state()["runtime_state"] != RuntimeState.PLAYING and time.monotonic() < end:
            time.sleep(0.02)
        assert emu.state()["runtime_state"] == RuntimeState.PLAYING and emu.state()["safety_mode"] == 1
        emu.safety_inputs(safeguard_b=False)             # one channel only: a stop at once, a fault after 1 s
        assert _wait_mode(emu, SafetyMode.SAFEGUARD_STOP, 2.0) is not None
        assert _wait_mode(emu, SafetyMode.FAULT, 3.0) is not None
