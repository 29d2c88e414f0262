"""The emulated controller's safety inputs, stepped period by period: Cat 2 safeguard stop inside the monitored
envelope, the program paused and resumed, the reset the configuration asks for, Reduced Mode's limits."""

from __future__ import annotations

import numpy as np
import pytest

from hil.robot.emulator.config import EmulatorConfig
from hil.robot.emulator.controller import Controller
from hil.robot.emulator.safety_io import SafetyInputConfig
from hil.robot.modes import RuntimeState, SafetyMode, SafetyStatusBits
from hil.robot.stopping import BRAKING_DELAY_S, monitored_fraction

PROGRAM = "def p():\n  speedj([0,1.5,0,0,0,0], 5.0, 60)\nend\n"


def moving(reset: str = "automatic") -> Controller:
    c = Controller(EmulatorConfig(safety_inputs=SafetyInputConfig(reset=reset)))
    assert c.run_program(PROGRAM)
    steps(c, 0.4)
    return c


def steps(c: Controller, seconds: float) -> None:
    for _ in range(int(round(seconds / c.period_s))):
        c._step()


def tcp_speed(c: Controller) -> float:
    return float(np.linalg.norm(c.arm.tcp_speed[:3]))


def test_a_low_channel_is_a_category_2_stop_inside_the_monitored_envelope_and_the_program_pauses():
    c = moving()
    qd0 = np.abs(c.arm.qd).max()
    assert qd0 > 1.0
    c.safety_inputs.set_lines(safeguard_a=False, safeguard_b=False)
    limit = c.arm.model.joint_max_speed_rad_s[1]
    for k in range(1, int(0.6 / c.period_s)):
        c._step()
        assert abs(c.arm.qd[1]) <= monitored_fraction(k * c.period_s) * limit + 1e-9
    assert c.arm.safety_mode == SafetyMode.SAFEGUARD_STOP and not c.arm.qd.any()
    values = c._values()
    assert values["safety_mode"] == 5 and values["safety_status"] == 5
    assert values["safety_status_bits"] & SafetyStatusBits.SAFEGUARD_STOPPED
    assert values["runtime_state"] == RuntimeState.PAUSED and c.program_running and c.arm.powered
    assert BRAKING_DELAY_S < 0.6


def test_automatic_reset_resumes_the_paused_program():
    c = moving()
    c.safety_inputs.set_lines(safeguard_a=False, safeguard_b=False)
    steps(c, 0.6)
    c.safety_inputs.set_lines(safeguard_a=True, safeguard_b=True)
    steps(c, 0.3)
    assert c.arm.safety_mode == SafetyMode.NORMAL and c.runtime_state == RuntimeState.PLAYING
    assert abs(c.arm.qd[1]) > 0.5


def test_reset_by_input_holds_the_stop_until_a_rising_edge_with_both_channels_high():
    c = moving("input")
    c.safety_inputs.set_lines(safeguard_a=False, safeguard_b=False)
    steps(c, 0.6)
    c.safety_inputs.set_lines(reset=True)             # pressed while the inputs are low: does not count
    c.safety_inputs.set_lines(reset=False)
    c.safety_inputs.set_lines(safeguard_a=True, safeguard_b=True)
    steps(c, 0.5)
    assert c.arm.safety_mode == SafetyMode.SAFEGUARD_STOP and c.runtime_state == RuntimeState.PAUSED
    c.safety_inputs.set_lines(reset=True)
    steps(c, 0.1)
    assert c.arm.safety_mode == SafetyMode.NORMAL and c.runtime_state == RuntimeState.PLAYING


def test_reduced_mode_holds_the_reduced_tcp_limit_while_its_input_is_low():
    c = moving()
    steps(c, 0.3)
    assert tcp_speed(c) > 0.9
    c.safety_inputs.set_lines(reduced_a=False, reduced_b=False)
    steps(c, 0.5)
    assert c.arm.safety_mode == SafetyMode.REDUCED and c._values()["safety_status_bits"] & 2
    assert tcp_speed(c) <= c.safety_inputs.config.reduced_tcp_speed_mps * 1.001
    c.safety_inputs.set_lines(reduced_a=True, reduced_b=True)
    steps(c, 0.3)
    assert c.arm.safety_mode == SafetyMode.NORMAL and tcp_speed(c) > 0.9


def test_unknown_lines_and_configurations_are_refused():
    c = Controller(EmulatorConfig())
    with pytest.raises(ValueError, match="unknown safety input"):
        c.safety_inputs.set_lines(estop=False)
    with pytest.raises(ValueError, match="safeguard reset"):
        SafetyInputConfig(reset="manual")
