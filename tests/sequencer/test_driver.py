"""The sequencer driver against the emulated MCU, the Python model and the firmware under simavr (and, under --hw,
the bench's sequencer where no fault is needed)."""

import time
from itertools import pairwise

import pytest

from fixtures.sequencer import model_only
from fixtures.waits import wait_for
from hil.errors import DeviceDisconnected, DeviceError, DeviceTimeout, ProtocolError
from hil.sequencer import protocol as p
from hil.sequencer.driver import ChannelOverridden, Sequencer


def test_version_reports_the_protocol_and_channel_count(sequencer, rig):
    v = sequencer.version()
    assert v.protocol == p.PROTOCOL_VERSION and v.channels == len(rig.board.slots)


def test_power_on_closes_the_switch_and_power_good_follows(sequencer):
    sequencer.set_mask(0)
    s = sequencer.power_on(2)
    assert s.powered(2) and s.drive_mask == 0b100
    assert wait_for(lambda: sequencer.status().power_good(2))
    s = sequencer.power_off(2)
    assert not s.powered(2) and not s.power_good(2)


def test_set_mask_switches_every_channel_at_once(sequencer):
    assert sequencer.set_mask(0b101001).power_mask == 0b101001
    assert sequencer.set_mask(0).power_mask == 0


def test_uptime_advances(sequencer):
    first = sequencer.status().uptime_ms
    time.sleep(0.05)
    # the device's clock: under simavr it runs as fast as the simulation gets the CPU, so it is waited for
    wait_for(lambda: sequencer.status().uptime_ms >= first + 40, 5.0, "the sequencer's uptime to advance 40 ms")


def test_events_arrive_for_every_switch_change_and_are_queued_during_requests(sequencer):
    sequencer.set_mask(0)
    while sequencer.next_event(0.05):
        pass
    sequencer.power_on(1)
    sequencer.status()                                   # events read while waiting for this reply are kept
    kinds = []
    while (e := sequencer.next_event(0.5)) is not None:
        kinds.append((e.kind, e.channel, e.snapshot.powered(1), e.snapshot.power_good(1)))
        if e.snapshot.power_good(1):
            break
    assert (p.EventKind.CHANNEL, 1, True, False) in kinds
    assert (p.EventKind.CHANNEL, 1, True, True) in kinds


def test_a_dip_switch_overrides_the_channel(sequencer, emulated_sequencer):
    emulated_sequencer.set_dip(3, True)
    with pytest.raises(ChannelOverridden, match="POWER_OFF channel 3: a DIP switch overrides it .channel 3 held on."):
        sequencer.power_off(3)
    with pytest.raises(ChannelOverridden) as err:
        sequencer.set_mask(0)
    s = err.value.snapshot
    assert s.power_mask == 0b1000 and s.dip_on_mask == 0b1000 and s.override_mask == 0b1000 and s.dip(3) is True
    emulated_sequencer.set_dip(4, False)
    with pytest.raises(ChannelOverridden):
        sequencer.power_on(4)
    assert not sequencer.status().powered(4)
    emulated_sequencer.set_dip(3, None)
    assert not sequencer.status().powered(3)              # back to the MCU, which drives it off


def test_the_boot_sequence_powers_one_channel_per_dwell(sequencer):
    sequencer.set_mask(0)
    while sequencer.next_event(0.02):
        pass
    start = time.monotonic()
    sequencer.run_sequence(0b000111, dwell_s=0.05)
    with pytest.raises(DeviceError, match="a boot sequence is running"):
        sequencer.power_on(5)
    steps, done = [], None
    while done is None and time.monotonic() - start < 5:
        e = sequencer.next_event(0.5)
        if e is not None and e.kind is p.EventKind.SEQUENCE_STEP:
            steps.append((e.channel, e.snapshot.uptime_ms))
        elif e is not None and e.kind is p.EventKind.SEQUENCE_DONE:
            done = time.monotonic() - start
    assert [c for c, _ in steps] == [0, 1, 2]
    # the dwell on the device's own clock (each event's uptime): a busy host may read the events together
    assert all(b - a >= 45 for (_, a), (_, b) in pairwise(steps)), steps
    assert sequencer.status().power_mask == 0b111


def test_set_mask_aborts_a_running_sequence(sequencer):
    sequencer.run_sequence(0b111111, dwell_s=0.2)
    assert sequencer.set_mask(0).sequence_running is False
    kinds = set()
    while (e := sequencer.next_event(0.1)) is not None:
        kinds.add(e.kind)
    assert p.EventKind.SEQUENCE_ABORTED in kinds
    time.sleep(0.3)
    assert sequencer.status().power_mask == 0


def test_a_bad_channel_is_refused_by_the_firmware(sequencer):
    with pytest.raises(ProtocolError, match="POWER_ON channel 7: refused with BAD_CHANNEL"):
        sequencer.power_on(7)
    with pytest.raises(ProtocolError, match="BAD_CHANNEL"):
        sequencer.set_mask(0b1000000)


def test_a_sequencer_that_does_not_answer_times_out_saying_what_was_asked(sequencer, emulated_sequencer, rig):
    model_only(emulated_sequencer, "a silent MCU that no watchdog resets (the firmware's hang: test_firmware.py)")
    emulated_sequencer.inject("silent")
    sequencer.timeout_s = 0.3
    with pytest.raises(DeviceTimeout) as err:
        sequencer.power_on(2)
    text = str(err.value)
    assert "sent POWER_ON channel 2 (seq" in text and "waited 0.3 s for its reply; received nothing" in text
    seq_id = rig.board.sequencer.id
    assert text.startswith(f"sequencer {seq_id.vid:04x}:{seq_id.pid:04x}")


def test_stale_replies_are_dropped_and_counted(sequencer, emulated_sequencer):
    model_only(emulated_sequencer, "the firmware does not resend stale replies")
    sequencer.status()
    emulated_sequencer.inject("stale")
    for k in range(3):
        assert sequencer.power_on(k).powered(k)
    assert sequencer.stale_replies >= 3


def test_a_reply_that_comes_after_its_timeout_is_dropped_later(sequencer, emulated_sequencer):
    model_only(emulated_sequencer, "the model's reply delay is a knob")
    emulated_sequencer.reply_delay_s = 0.4
    sequencer.timeout_s = 0.1
    with pytest.raises(DeviceTimeout):
        sequencer.status()
    emulated_sequencer.reply_delay_s = 0.0
    sequencer.timeout_s = 2.0
    time.sleep(0.5)
    assert sequencer.power_on(0).powered(0)           # the late GET_STATUS reply is skipped, not taken for this one
    assert sequencer.stale_replies == 1


def test_malformed_reports_are_dropped_and_counted(sequencer, emulated_sequencer):
    model_only(emulated_sequencer, "the firmware sends no malformed reports")
    emulated_sequencer.inject("garbage")
    assert sequencer.power_on(1).powered(1)
    assert sequencer.malformed_reports >= 1


def test_losing_the_usb_power_disconnects_the_driver(sequencer, emulated_sequencer):
    sequencer.power_on(0)
    emulated_sequencer.usb_power(False)
    with pytest.raises(DeviceDisconnected, match="sequencer"):
        sequencer.status()
    emulated_sequencer.usb_power(True)
    assert emulated_sequencer.snapshot().power_mask == 0       # the MCU came back from reset with all off


def test_open_by_a_serial_that_is_not_there_fails_clearly(emulated_sequencer, rig):
    seq_id = rig.board.sequencer.id
    with pytest.raises(DeviceError, match=f"sequencer {seq_id.vid:04x}:{seq_id.pid:04x} serial NOPE: cannot open it"):
        Sequencer.open(emulated_sequencer.device, vid=seq_id.vid, pid=seq_id.pid, serial="NOPE")
    seq = Sequencer.open(emulated_sequencer.device, vid=0, pid=0, path=emulated_sequencer.path)
    assert seq.version().channels == 6
    seq.close()
