"""The emulated MCU at the report level, as hidapi sees it, and its power model."""

import dataclasses

import pytest

from fixtures.waits import wait_for
from hil.board import load_board
from hil.sequencer import protocol as p
from hil.sequencer.emulator import control as c
from hil.sequencer.emulator.model import SequencerEmulator


@pytest.fixture
def handle(emulated_sequencer, rig):
    dev = emulated_sequencer.device()
    dev.open(rig.board.sequencer.id.vid, rig.board.sequencer.id.pid)
    yield dev
    dev.close()


def exchange(dev, body: bytes, timeout_ms=1000):
    assert dev.write(bytes([0]) + body) == len(body) + 1
    while True:
        report = bytes(dev.read(64, timeout_ms))
        assert report, "no reply"
        if report[0] != p.EVENT_CODE:
            return report


def test_a_short_report_is_answered_with_bad_length(handle):
    reply = exchange(handle, bytes([p.Command.POWER_ON, 9, 1]))
    assert reply[:3] == bytes([p.Command.POWER_ON | 0x80, 9, p.Status.BAD_LENGTH])


def test_an_unknown_command_is_answered_with_unknown_command(handle):
    reply = exchange(handle, bytes([0x55, 3]).ljust(64, b"\0"))
    assert reply[:3] == bytes([0xD5, 3, p.Status.UNKNOWN_COMMAND])


def test_a_zero_dwell_is_a_bad_argument(handle):
    reply = exchange(handle, p.encode_request(p.Request(p.Command.SEQUENCE, 4, p.sequence_args(1, 0))))
    assert p.decode_report(reply).status is p.Status.BAD_ARGUMENT


def test_hidapi_failure_modes(emulated_sequencer):
    dev = emulated_sequencer.device()
    with pytest.raises(ValueError, match="not open"):
        dev.read(64)
    with pytest.raises(OSError, match="open failed"):
        dev.open(0x1234, 0x5678)
    dev.open(0, 0)
    assert dev.read(64, 20) == []                               # timeout: an empty list
    assert dev.write(bytes([5]) + bytes(64)) == -1              # a report id on an unnumbered device
    dev.set_nonblocking(1)
    assert dev.read(64) == []
    assert dev.get_serial_number_string() == emulated_sequencer.serial
    dev.close()


def test_power_good_timeout_trips_the_switch_and_latches_the_fault():
    edges = []
    mcu = SequencerEmulator(6, on_power=lambda k, on: edges.append((k, on)), pgood_timeout_s=0.05)
    try:
        mcu.inject("no_power_good", channel=2)
        dev = mcu.device()
        dev.open()
        exchange(dev, p.encode_request(p.Request(p.Command.POWER_ON, 1, p.channel_args(2))))
        s = wait_for(lambda: (s := mcu.snapshot()).fault(2) is not p.Fault.NONE and s, 5.0, "channel 2's fault")
        assert not s.powered(2) and s.fault(2) is p.Fault.POWER_GOOD_TIMEOUT
        assert mcu.wait_idle() and edges == [(2, True), (2, False)]
        mcu.clear()
        exchange(dev, p.encode_request(p.Request(p.Command.POWER_ON, 2, p.channel_args(2))))
        s = wait_for(lambda: (s := mcu.snapshot()).power_good(2) and s, 5.0, "channel 2's power-good")
        assert s.powered(2) and s.fault(2) is p.Fault.NONE    # switching on clears the latch
    finally:
        mcu.close()


def test_over_current_opens_the_switch():
    # a rail that rises in 1 s, so the first injection finds it still rising however slow the host (a fresh run
    # at load 4.4 took longer than the default 10 ms between the reply and the injection)
    mcu = SequencerEmulator(6, pgood_delay_s=1.0)
    try:
        dev = mcu.device()
        dev.open()
        exchange(dev, p.encode_request(p.Request(p.Command.SET_MASK, 1, p.mask_args(0b11))))
        mcu.inject("over_current", channel=0)                 # still rising: nothing to pull down yet
        s = mcu.snapshot()
        assert not s.power_good(0), "the rail rose before the injection: the host stalled for a second"
        assert s.fault(0) is p.Fault.NONE
        wait_for(lambda: mcu.snapshot().power_good(1), 5.0, "channel 1's rail to rise")
        mcu.inject("over_current", channel=1)
        s = mcu.snapshot()
        assert s.power_mask == 0b01 and s.fault(1) is p.Fault.OVER_CURRENT
    finally:
        mcu.close()


def test_dip_forced_channels_power_their_module_whatever_the_mcu_does():
    edges = []
    mcu = SequencerEmulator(6, on_power=lambda k, on: edges.append((k, on)))
    try:
        mcu.set_dip(5, True)
        mcu.usb_power(False)
        mcu.usb_power(True)
        assert mcu.snapshot().power_mask == 0b100000
        assert mcu.wait_idle() and edges == [(5, True)]
        assert [(k, on) for _, k, on in mcu.log] == [(5, True)]
    finally:
        mcu.close()


def test_every_handle_sees_the_events():
    mcu = SequencerEmulator(6)
    try:
        a, b = mcu.device(), mcu.device()
        a.open()
        b.open()
        mcu.set_dip(0, True)
        for dev in (a, b):
            event = p.decode_report(dev.read(64, 500))
            assert isinstance(event, p.Event) and event.kind is p.EventKind.DIP and event.channel == 0
    finally:
        mcu.close()


def test_the_model_takes_its_usb_identity_from_the_board_file():
    mcu = SequencerEmulator(6)
    try:
        seq = load_board().sequencer.id
        (listed,) = mcu.enumerate()
        assert (listed["vendor_id"], listed["product_id"]) == (mcu.vid, mcu.pid) == (seq.vid, seq.pid)
    finally:
        mcu.close()


def test_the_models_control_pipe_halts_the_endpoints_and_reports_the_state_now():
    """What tests/sequencer/test_conformance.py holds to the firmware, where the firmware is not built."""
    mcu = SequencerEmulator(6, reply_delay_s=0.0)
    try:
        dev = mcu.device()
        dev.open()
        mcu.control(c.TO_ENDPOINT, c.SET_FEATURE, c.ENDPOINT_HALT, c.EP_OUT)
        assert mcu.control(0x82, c.GET_STATUS, 0, c.EP_OUT, 2) == b"\x01\x00"
        assert dev.write(bytes(65)) == -1 and "Pipe error" in dev.error()
        mcu.control(c.TO_ENDPOINT, c.CLEAR_FEATURE, c.ENDPOINT_HALT, c.EP_OUT)
        mcu.control(c.TO_ENDPOINT, c.SET_FEATURE, c.ENDPOINT_HALT, c.EP_IN)
        assert dev.write(b"\0" + p.encode_request(p.Request(p.Command.GET_STATUS, 5))) == 65
        assert mcu.wait_quiet() and dev.read(64, 20) == []                     # held for the halted IN endpoint
        mcu.control(c.TO_ENDPOINT, c.CLEAR_FEATURE, c.ENDPOINT_HALT, c.EP_IN)
        assert bytes(dev.read(64, 500))[:2] == bytes([0x90, 5])
        report = p.decode_report(bytes(dev.get_input_report(0, 65))[1:])
        assert report.command is p.Command.GET_STATUS and report.seq == p.INPUT_REPORT_SEQ
        assert report.snapshot == dataclasses.replace(mcu.snapshot(), uptime_ms=report.snapshot.uptime_ms)
        with pytest.raises(c.ControlStall):
            mcu.control(c.CLASS_IN, c.HID_GET_REPORT, c.REPORT_FEATURE << 8, c.INTERFACE, 64)
    finally:
        mcu.close()
