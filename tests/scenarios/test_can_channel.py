"""The CAN stop channel in the scenario world: every CAN channel fault ends in the arm's Safeguard Stop within its
deadline and holds until the host asks for the reset (`make test` plays four of them, `IN_MAKE_TEST`), and a
person's stop reaches the robot on the CAN channel.

Judged from the UR emulator's log (its safety input lines, its arm), not from the path's own records. The world
here stops on CAN alone; test_scenarios.py plays the catalog on RTDE alone, test_demo.py runs `hil demo` on both
(its default), and `make test-channels` plays both modules on each channel. Skipped on RTDE alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.robot.modes import SafetyMode
from hil.scenarios import logs
from hil.scenarios.catalog import SCENARIOS

from .test_scenarios import played, window_decisions

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("world")]

STOP_CHANNEL = "can"                                  # this module's world (conftest.py)

#: A Safeguard Stop is a Stop Category 2: the arm brakes along its path (up to ~0.5 s from full speed) first.
STOP_SETTLE_S = 0.6


@pytest.fixture(autouse=True)
def _needs_can(world):
    if world.safety_io is None:
        pytest.skip(f"the world's stop channel is {world.config.stop.channel}: no CAN")


#: The faults whose world scene `make test` plays: each ends the demand stream a different way for the path (a loss
#: the module times out, a bus-off the adapter reports, the adapter gone from the host, the module restarting). The
#: others (a corrupted, repeated, out-of-sequence, delayed, inserted, masquerading or misaddressed SRDO) look to the
#: path and the arm exactly as a loss does, a latched module with its outputs low; they are marked `long` here and
#: each still meets its deadline in `make test` at the module (tests/can/test_can_faults.py).
IN_MAKE_TEST = {"can_loss", "can_bus_off", "can_adapter_unplugged", "can_module_reset"}


@pytest.mark.parametrize("name", [n if n in IN_MAKE_TEST else pytest.param(n, marks=pytest.mark.long)
                                  for n in SCENARIOS if n.startswith("can_")])
def test_a_can_channel_fault_ends_in_safeguard_stop_until_the_reset(world, judge, name):
    outcome = played(world, judge, name)             # the Safeguard Stop within the fault's deadline: fail_safe
    rec, fault = outcome.recording, outcome.verdict.faults[0]
    assert fault.safe_state == "safeguard" and fault.ok, fault
    stopped = rec.t0 + fault.reached_t
    resets = [r["t"] for r in window_decisions(outcome) if r["t"] > stopped
              and any(c["kind"] == "request_reset" for c in r["commands"])]
    states = logs.arm_states(rec.ur_log, stopped + STOP_SETTLE_S, resets[0] if resets else rec.t_end)
    assert len(states.t), "no arm states between the Safeguard Stop and the reset"
    moving = np.abs(states.qd).max(axis=1) > 0.01
    assert not moving.any(), f"{name}: the arm moved at {states.t[moving][0] - rec.t0:.2f} s before any reset"
    assert SafetyMode.SAFEGUARD_STOP in set(states.safety_mode.tolist())


def test_a_stop_reaches_the_robot_on_the_can_channel(world, judge):
    outcome = played(world, judge, "pass_by_1m")
    rec = outcome.recording
    print(f"stop latency by channel: {outcome.latency_by_channel_ms()}")    # only stops decided on a frame count
    demanded = [r["t"] for r in window_decisions(outcome)
                if any(c["kind"] == "demand" and c["value"] == "STOP" for c in r["commands"])]
    assert demanded, "the path never demanded STOP on CAN"
    arrivals = [t for t, what in logs.stop_arrivals(rec.ur_log, rec.t0, rec.t_end) if what == logs.SAFEGUARD_STOP]
    assert any(t >= demanded[0] for t in arrivals), "the STOP demanded on CAN never reached the Safeguard Stop input"
    if world.config.stop.channel == "can":       # on both, RTDE's protective stop goes out beside it
        assert not any(c["kind"] == "protective_stop" for r in window_decisions(outcome) for c in r["commands"])
