"""Every injected fault takes the module to its safe state within SCT + response time, and the latch holds.

Deadlines come from the channel's configuration (`ChannelParams.stop_deadline_s`) plus a margin for a loaded
machine; the measured figure is printed on failure. Judged from the module's output lines (the cabinet's wiring).
"""

from __future__ import annotations

import dataclasses
import time

import pytest

from fixtures.waits import wait_for
from hil.can.emulator.faults import FAULTS
from hil.can.emulator.slcan import COMMAND_HISTORY
from hil.can.records import decode_log
from hil.can.srdo import Fault, State, StatusFlags

MARGIN_S = 0.5           # scheduling noise on a shared 2-core machine; the protocol's own deadline is in params

EXPECTED = {"corruption": {Fault.INVERSION}, "repetition": {Fault.REPETITION},
            "sequence": {Fault.SEQUENCE, Fault.SRVT}, "loss": {Fault.SCT, Fault.SRVT}, "delay": {Fault.SCT, Fault.SRVT},
            "insertion": {Fault.REPETITION, Fault.SEQUENCE, Fault.PAIR},
            "masquerade": {Fault.SOURCE, Fault.PAIR}, "addressing": {Fault.ADDRESS, Fault.PAIR},
            "bus_off": {Fault.SCT, Fault.SRVT},
            "adapter_unplugged": {Fault.SCT, Fault.SRVT}, "module_reset": {Fault.BOOT}}
# A stream that ends (a loss, bus-off, an unplugged adapter) can end between the two frames of a pair (on a busy
# host the sender can be preempted there): SRVT then trips before SCT, and both are that loss detected.


@pytest.mark.parametrize("name", FAULTS)
def test_each_fault_ends_in_the_safe_state_within_sct_plus_response(cell, name, tmp_path):
    world, channel, outputs = cell
    deadline = world.params.stop_deadline_s
    t0 = time.monotonic()
    world.inject(name)
    while outputs.low_after(t0) is None and time.monotonic() - t0 < deadline + MARGIN_S:
        time.sleep(0.005)
    took = outputs.low_after(t0)
    assert took is not None, f"{name}: outputs never went low; module events {world.module.events[-5:]}"
    assert took <= deadline + MARGIN_S, f"{name}: outputs low after {took * 1000:.1f} ms (deadline {deadline * 1000:.0f} ms)"
    assert world.module.latched
    assert world.module.fault in EXPECTED[name], f"{name}: fault {world.module.fault.name}"
    # the latch holds: nothing rises again while the fault lasts and no reset is given
    time.sleep(0.5 * world.params.sct_ms / 1000)
    assert not outputs.rose_after(t0), f"{name}: an output rose again without a reset"


def test_a_demand_no_kick_vouches_for_is_withheld_until_the_module_trips(cell):
    """A safety path that stops kicking (a stalled host) stops vouching for RUN: the sender withholds it, the
    module's SCT runs out and it latches its safe state; a STOP demand needs no vouch, a fresh vouch sends RUN."""
    world, channel, outputs = cell
    deadline = world.params.stop_deadline_s
    t0 = time.monotonic()
    channel.vouch(t0 + 0.05)
    while outputs.low_after(t0) is None and time.monotonic() - t0 < 0.05 + deadline + MARGIN_S:
        time.sleep(0.005)
    took = outputs.low_after(t0)
    assert took is not None and 0.05 <= took <= 0.05 + deadline + MARGIN_S, \
        f"outputs low after {took} s (vouched 50 ms, deadline {deadline * 1000:.0f} ms); " \
        f"events {world.module.events[-5:]}"
    assert world.module.latched and world.module.fault is Fault.SCT
    assert len(channel.withheld) == 1 and channel.withheld[0] >= t0 + 0.05
    pairs = channel.sent_pairs
    channel.demand(State.STOP)                         # unvouched, yet sent: STOP is the safe state
    wait_for(lambda: channel.sent_pairs > pairs, 5.0, "the STOP demand sent")
    channel.vouch(time.monotonic() + 60.0)
    channel.demand(State.RUN)
    channel.request_reset()
    wait_for(lambda: not world.module.latched and world.module.applied == State.RUN, 10.0,
             lambda: f"RUN again once vouched, after the reset; the module's last events {world.module.events[-6:]}, "
                     f"healthy for {world.module.checker.healthy_for_s(time.monotonic()):.3f} s; {channel.describe()}")


def test_a_status_read_late_does_not_end_the_reset_request_before_the_module_saw_it(cell):
    """A busy host reads the module's status late: one sent before the latch ("not latched") can be taken after the
    reset request. It answers nothing: the demands carry the request until a status that echoes one of them says
    the latch is clear."""
    world, channel, outputs = cell
    world.inject("loss")
    wait_for(lambda: world.module.latched and channel.module.status is not None
             and channel.module.status.flags & StatusFlags.LATCHED, 5.0, "the latch, reported")
    world.clear()
    stale = channel.module.status
    world.module.silence()                            # no fresher status may overwrite the stale one meanwhile
    channel.request_reset()
    channel.module.status = dataclasses.replace(stale, flags=StatusFlags.OPERATIONAL)
    channel.module.status_at = time.monotonic()
    assert not channel.reset_done(), "a status from before the request ended it"
    pairs = channel.sent_pairs
    wait_for(lambda: channel.sent_pairs > pairs + 5, 5.0, "more demand pairs")
    wait_for(lambda: not world.module.latched, 10.0,
             lambda: f"the module's reset; its last events {world.module.events[-4:]}; {channel.describe()}")
    world.module.silence(False)
    wait_for(channel.reset_done, 5.0, "the module's status answering the reset")


def test_the_latch_clears_only_on_a_reset_after_a_healthy_stream(cell):
    world, channel, outputs = cell
    world.inject("masquerade")
    wait_for(lambda: world.module.latched, 5.0, "the latch")
    t1 = time.monotonic()
    time.sleep(world.params.sct_ms / 1000)
    assert not outputs.rose_after(t1), "the stream came back healthy but the module released without a reset"
    channel.request_reset()
    end = time.monotonic() + 10.0
    while world.module.latched and time.monotonic() < end:
        time.sleep(0.01)
    assert not world.module.latched and world.module.applied == State.RUN


def test_the_log_shows_the_fault_and_error_frames(cell, tmp_path):
    world, channel, outputs = cell
    world.inject("corruption")
    wait_for(lambda: world.module.latched and world.module.outputs == 0, 5.0, "the safe state")
    time.sleep(0.1)
    world.recorder.close()
    decoded = decode_log(world.recorder.path)
    kinds = {f["fault"] for f in decoded.faults}
    assert "INVERSION" in kinds and "error_frame" in kinds and "module:INVERSION" in kinds
    counts = decoded.counts()
    assert counts["demand"] > 5 and counts["status"] > 5 and counts["sdo"] >= 20 and counts["nmt"] == 1
    world.recorder = None


def test_a_module_configured_for_its_reset_input_ignores_the_reset_request(resource, tmp_path):
    from can_cell import SDO_TIMEOUT_S

    from hil.can.emulator.module import RESET_BY_INPUT
    from hil.can.emulator.network import CanNetwork
    from hil.can.host import SafetyChannel, open_bus
    world = CanNetwork(resource.params, reset_source=RESET_BY_INPUT)
    channel = SafetyChannel(open_bus(resource, world.channel), resource, sdo_timeout_s=SDO_TIMEOUT_S)
    try:
        channel.check_module()
        channel.node.nmt.send_command(0x01)
        channel.start()
        channel.request_reset()
        channel.demand(State.RUN)
        wait_for(lambda: world.module.operational and world.module.checker.healthy_for_s(time.monotonic())
                 > 2 * world.params.sct_ms / 1000, 10.0, "a healthy stream")
        assert world.module.latched and world.module.outputs == 0, "the SRDO reset request was taken"
        assert world.module.press_reset()
        wait_for(lambda: world.module.outputs == 0xF, 5.0, "RUN after the reset input")
    finally:
        channel.close()
        world.close()


def test_a_running_channel_leaves_nothing_piling_up_in_the_emulated_network(cell):
    """Hours of demand pairs: the rogue node (it only sends) queues none of them, and the adapter remembers only
    its latest command lines."""
    world, channel, outputs = cell
    sent = channel.sent_pairs
    wait_for(lambda: channel.sent_pairs >= sent + 20, 10.0, "demand pairs on the wire")
    assert world.rogue._rx.qsize() == 0
    for _ in range(COMMAND_HISTORY + 500):
        world.adapter._command(b"V")                # the version query: answered, changes nothing
    assert len(world.adapter.commands) == COMMAND_HISTORY
