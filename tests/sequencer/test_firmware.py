"""The sequencer firmware itself, under simavr: enumeration and descriptors, the power sequence timed in simulated
cycles, the watchdog, hostile OUT reports, resets, DIP switches, power-good faults, the control pipe's endpoint
resets and flow control, and the generated headers.

These run the simulation as fast as the host allows (`speed=0`) and judge time in simulated cycles, never the wall
clock. They skip, saying why, where the firmware or its harness is not built (`make firmware`).
"""

import struct
import sys
from itertools import pairwise
from pathlib import Path

import pytest
import usb.core
import usb.util
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.errors import DeviceError
from hil.rig import DEFAULT_RIG, RIGS_DIR
from hil.sequencer import protocol as p
from hil.sequencer.driver import ChannelOverridden, Sequencer
from hil.sequencer.emulator import control as c
from hil.sequencer.emulator import simavr as firmware
from hil.usb.emulator import devices
from hil.usb.emulator.tree import EmulatedUsb

pytestmark = pytest.mark.skipif(firmware.unavailable() is not None, reason=str(firmware.unavailable()))

F = firmware.F_CPU
MS = F // 1000


@pytest.fixture
def fw(rig):
    seq = rig.board.sequencer
    mcu = firmware.FirmwareSequencer(len(rig.board.slots), vid=seq.id.vid, pid=seq.id.pid, speed=0)
    yield mcu
    mcu.close()


@pytest.fixture
def driver(fw):
    d = Sequencer.open(fw.device, vid=fw.vid, pid=fw.pid, timeout_s=2.0)
    yield d
    d.close()


@pytest.fixture
def handle(fw):
    """A non-blocking handle: `arrived(handle)` is what it received so far."""
    dev = fw.device()
    dev.open_path(fw.path)
    dev.set_nonblocking(1)
    yield dev
    dev.close()


def arrived(dev):
    return list(iter(lambda: bytes(dev.read(64)), b""))


def ask(command, seq, args=b""):
    return p.encode_request(p.Request(command, seq, args))


def set_halt(fw, ep, on=True):
    fw.control(c.TO_ENDPOINT, c.SET_FEATURE if on else c.CLEAR_FEATURE, c.ENDPOINT_HALT, ep)


def endpoint_status(fw, ep):
    return fw.control(0x82, c.GET_STATUS, 0, ep, 2)


def events_until(driver, kind, timeout_s=3.0):
    seen = []
    while (e := driver.next_event(timeout_s)) is not None:
        seen.append(e)
        if e.kind is kind:
            return seen
    raise AssertionError(f"no {kind.name} event; saw {[x.kind.name for x in seen]}")


# -- enumeration and descriptors -----------------------------------------------------------------------------------


def test_it_enumerates_with_the_descriptors_of_the_board_file(fw, rig):
    d = fw.descriptors
    made = devices.from_descriptors(d.device, d.configuration, d.strings, d.hid_report)
    assert made == devices.sequencer(rig.board, "RING-SEQ-0001")
    assert d.langid == devices.LANGID_EN_US
    assert 0 < fw.enumeration.cycles < 100 * MS, fw.enumeration


def test_pyusb_reads_the_firmwares_descriptors_from_the_emulated_tree(fw, rig):
    d = fw.descriptors
    tree = EmulatedUsb(rig.board, rig.hub_location)
    tree.plug(rig.board.sequencer.hub_port, devices.from_descriptors(d.device, d.configuration, d.strings,
                                                                     d.hid_report))
    dev = usb.core.find(idVendor=rig.board.sequencer.id.vid, idProduct=rig.board.sequencer.id.pid, backend=tree)
    assert dev is not None and dev.port_numbers[-1] == rig.board.sequencer.hub_port
    assert usb.util.get_string(dev, dev.iSerialNumber) == "RING-SEQ-0001"
    intf = dev.get_active_configuration()[(0, 0)]
    assert intf.bInterfaceClass == devices.HID_CLASS
    assert sorted((e.bEndpointAddress, e.wMaxPacketSize, e.bInterval) for e in intf) == [(0x02, 64, 1), (0x81, 64, 1)]


def test_a_firmware_built_for_another_usb_identity_is_refused_by_name(rig):
    seq = rig.board.sequencer.id
    with pytest.raises(DeviceError, match=f"enumerated as {seq.vid:04x}:{seq.pid:04x}, not {seq.vid ^ 1:04x}:\\*"):
        firmware.FirmwareSequencer(vid=seq.vid ^ 1, speed=0)


def test_the_serial_number_comes_from_eeprom(rig):
    with firmware.FirmwareSequencer(serial="RING-SEQ-0042", speed=0) as mcu:
        dev = mcu.device()
        dev.open(rig.board.sequencer.id.vid, rig.board.sequencer.id.pid, "RING-SEQ-0042")
        assert dev.get_serial_number_string() == "RING-SEQ-0042"
        assert dev.get_manufacturer_string() == "radar-ring"
        dev.close()


# -- the power sequence, in simulated time ----------------------------------------------------------------------


def test_the_sequence_keeps_its_dwell_in_simulated_cycles(fw, driver):
    start = len(fw.log)
    driver.run_sequence(0b10110, dwell_s=0.020)
    events_until(driver, p.EventKind.SEQUENCE_DONE)
    ons = [(t, k) for t, k, on in fw.log[start:] if on]
    assert [k for _, k in ons] == [1, 2, 4]
    gaps_ms = [(b - a) * 1000 for (a, _), (b, _) in pairwise(ons)]
    assert all(abs(g - 20) <= 1.0 for g in gaps_ms), gaps_ms       # one 1 ms tick of granularity
    fw.advance(15)
    s = driver.status()
    assert s.power_mask == s.pgood_mask == 0b10110 and not s.sequence_running


def test_power_good_that_never_comes_trips_the_channel_at_the_timeout(fw, driver):
    fw.inject("no_power_good", channel=3)
    start = len(fw.log)
    driver.power_on(3)
    fw.advance(p.POWER_GOOD_TIMEOUT_MS + 10)
    (t_on, k, on), (t_off, k2, off) = fw.log[start:start + 2]
    assert (k, on, k2, off) == (3, True, 3, False)
    assert abs((t_off - t_on) * 1000 - p.POWER_GOOD_TIMEOUT_MS) <= 2.0, (t_off - t_on)
    s = driver.status()
    assert s.fault(3) is p.Fault.POWER_GOOD_TIMEOUT and not s.powered(3)
    fw.clear()
    assert driver.power_on(3).fault(3) is p.Fault.NONE               # switching on again clears the latch


def test_over_current_opens_the_switch(fw, driver):
    driver.set_mask(0b11)
    fw.advance(15)
    fw.inject("over_current", channel=1)
    s = driver.status()
    assert s.power_mask == 0b01 and s.fault(1) is p.Fault.OVER_CURRENT


# -- the watchdog, resets -------------------------------------------------------------------------------------------


def test_the_watchdog_ends_a_hang_with_every_module_off(fw, driver):
    driver.set_mask(0b111)
    fw.advance(15)
    start = len(fw.log)
    fw.inject("hang")
    hung_at = fw.acked_at["H"]
    assert fw.wait_enumerated(2), "no re-enumeration after the hang"
    offs = [(t, k) for t, k, on in fw.log[start:] if not on]
    assert sorted(k for _, k in offs) == [0, 1, 2]
    after_ms = (offs[0][0] * F - hung_at) / MS
    assert 200 <= after_ms <= 300, after_ms                          # WDTO_250MS: 256 ms of the 128 kHz oscillator
    assert any(mcusr & p.ResetCause.WATCHDOG for _, mcusr in fw.resets)
    again = Sequencer.open(fw.device, vid=fw.vid, pid=fw.pid)
    assert again.diagnostics().reset_cause == p.ResetCause.WATCHDOG
    assert again.status().power_mask == 0
    again.close()


@pytest.mark.parametrize("cause", [p.ResetCause.EXTERNAL, p.ResetCause.BROWN_OUT])
def test_a_reset_in_the_middle_of_a_sequence_leaves_everything_off(rig, cause):
    fw = firmware.FirmwareSequencer(speed=1.0)                        # real time: the host reacts within a dwell
    driver = Sequencer.open(fw.device, vid=fw.vid, pid=fw.pid)
    driver.run_sequence(0b111111, dwell_s=0.1)
    while not any(e.kind is p.EventKind.SEQUENCE_STEP and e.channel == 1
                  for e in events_until(driver, p.EventKind.SEQUENCE_STEP)):
        pass
    fw.reset(cause)
    ons = [k for _, k, on in fw.log if on]
    assert 2 <= len(ons) < 6 and ons == list(range(len(ons)))
    assert [on for _, _, on in fw.log[-len(ons):]] == [False] * len(ons)   # the reset opened every switch
    again = Sequencer.open(fw.device, vid=fw.vid, pid=fw.pid)
    d, s = again.diagnostics(), again.status()
    assert d.reset_cause == cause and s.power_mask == 0 and not s.sequence_running
    fw.advance(200)
    assert again.status().power_mask == 0                              # the sequence does not resume
    again.close()
    fw.close()


# -- DIP switches ------------------------------------------------------------------------------------------------------


def test_dip_switch_readings(fw, driver):
    enables_before = [g for g in fw.gpio if g[1] == "B" and g[2] < 6]
    fw.set_dip(0, True)
    fw.set_dip(5, False)
    s = driver.status()
    assert (s.dip_on_mask, s.dip_off_mask, s.power_mask, s.drive_mask) == (0b1, 0b100000, 0b1, 0)
    assert fw.log[-1][1:] == (0, True)                                 # the DIP powers the module ...
    assert [g for g in fw.gpio if g[1] == "B" and g[2] < 6] == enables_before   # ... not the enable
    with pytest.raises(ChannelOverridden):
        driver.power_on(5)
    kinds = [(e.kind, e.channel) for e in iter(lambda: driver.next_event(0.05), None)]
    assert (p.EventKind.DIP, 0) in kinds and (p.EventKind.DIP, 5) in kinds
    fw.set_dip(0, None)
    assert driver.status().override_mask == 0b100000 and not driver.status().powered(0)


# -- hostile OUT reports ------------------------------------------------------------------------------------------------

reports = st.one_of(
    st.binary(max_size=64),
    st.builds(lambda c, body: bytes([c]) + body, st.sampled_from([int(c) for c in p.Command] + [0, 0x40, 0x7F, 0xFF]),
              st.binary(min_size=0, max_size=63)),
    st.builds(lambda c, body: (bytes([c]) + body).ljust(64, b"\0"), st.sampled_from([int(c) for c in p.Command]),
              st.binary(min_size=1, max_size=8)),
)


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(report=reports)
def test_hostile_out_reports_get_an_error_or_an_answer_and_never_hang_it(fw, report):
    dev = fw.device()
    dev.open_path(fw.path)
    try:
        before = fw.log[:]
        assert dev.write(b"\0" + report) == len(report) + 1
        probe = p.encode_request(p.Request(p.Command.GET_STATUS, 0xEE))
        assert dev.write(b"\0" + probe) == 65
        replies = []
        while True:
            data = bytes(dev.read(64, 2000))
            assert data, f"no reply after {report.hex()}: the firmware hangs"
            if data[0] != p.EVENT_CODE:
                replies.append(data)
            if data[:2] == bytes([0x90, 0xEE]):
                break
        status = p.decode_report(replies[-1])
        if len(report) < 2:
            assert len(replies) == 1                                   # nothing to answer to
            return
        first = replies[0]
        assert first[:2] == bytes([report[0] | 0x80, report[1]])
        if len(report) != 64:
            assert first[2] == p.Status.BAD_LENGTH
        elif report[0] not in set(p.Command):
            assert first[2] == p.Status.UNKNOWN_COMMAND
        else:
            p.decode_report(first)                                     # a well-formed reply
        if first[2] in (p.Status.BAD_LENGTH, p.Status.UNKNOWN_COMMAND):
            assert fw.log == before                                    # pins untouched by what it refused
    finally:
        if not dev._gone:
            Sequencer(dev).set_mask(0)                                  # the next example starts all off
        dev.close()
    assert isinstance(status, p.Reply)


def test_refused_reports_are_counted(fw, driver):
    dev = fw.device()
    dev.open_path(fw.path)
    dev.write(b"\0\x01\x02\x03")
    dev.write(b"\0" + bytes([0x7E, 1]).ljust(64, b"\0"))
    dev.close()
    fw.advance(5)
    assert driver.diagnostics().bad_reports == 2


# -- the control pipe: what simavr does not show, and flow control ------------------------------------------------------

EPEN, RSTDT, STALLRQC = 1 << 0, 1 << 3, 1 << 4          # UECONX's bits (datasheet 22.18)


def test_clearing_a_halt_restarts_the_pipe_with_its_data_toggle_at_data0(fw):
    """USB 2.0 9.4.5: CLEAR_FEATURE(ENDPOINT_HALT) resets the data toggle. simavr models neither toggles nor endpoint
    resets, so this checks what the firmware writes for it: STALLRQC, the endpoint's UERST bit, RSTDT."""
    for ep in c.ENDPOINTS:
        n = ep & 0x0F
        set_halt(fw, ep)
        start = len(fw.pipe_writes)
        set_halt(fw, ep, on=False)
        writes = [(reg, num, value) for _, reg, num, value in fw.pipe_writes[start:]]
        assert writes == [("UECONX", n, EPEN | STALLRQC), ("UERST", n, 1 << n), ("UERST", n, 0),
                          ("UECONX", n, EPEN | RSTDT)]


def test_set_configuration_restarts_halted_endpoints(fw, handle):
    for ep in c.ENDPOINTS:
        set_halt(fw, ep)
    start = len(fw.pipe_writes)
    fw.control(0x00, c.SET_CONFIGURATION, 1, 0)                    # USB 2.0 9.1.1.5: every pipe starts afresh
    assert [endpoint_status(fw, ep) for ep in c.ENDPOINTS] == [bytes(2)] * 2
    # the firmware configures after the status stage; the next request is answered once that is done
    restarted = {num for _, reg, num, value in fw.pipe_writes[start:] if reg == "UECONX" and value & RSTDT}
    assert restarted == {ep & 0x0F for ep in c.ENDPOINTS}
    assert handle.write(b"\0" + ask(p.Command.GET_STATUS, 3)) == 65
    fw.advance(5)
    assert [r[:2] for r in arrived(handle)] == [bytes([0x90, 3])]


def test_a_set_report_that_finds_no_room_for_its_reply_is_refused_and_none_is_lost(fw, handle):
    """While the IN endpoint is halted the replies wait in the queue; SET_REPORT(Output) is taken only with room for
    a reply and its events, as the OUT endpoint is (which NAKs instead: a control transfer cannot wait)."""
    set_halt(fw, c.EP_IN)
    taken = []
    for seq in range(1, 64):
        try:
            fw.control(c.CLASS_OUT, c.HID_SET_REPORT, c.REPORT_OUTPUT << 8, c.INTERFACE, ask(p.Command.GET_STATUS, seq))
        except c.ControlStall:
            break
        taken.append(seq)
    assert 1 <= len(taken) < 63, taken
    assert bytes(handle.get_input_report(0, 65))[1:3] == bytes([0x90, p.INPUT_REPORT_SEQ])   # GET_REPORT still is
    fw.advance(5)
    assert arrived(handle) == []
    set_halt(fw, c.EP_IN, on=False)
    fw.advance(len(taken) + 10)                                      # one report per 1 ms frame
    assert [r[1] for r in arrived(handle)] == taken


def test_hidapi_reports_on_the_control_pipe(fw, handle):
    """get_input_report as hidapi's libusb backend makes it; the device has no feature report and no report ids."""
    got = handle.get_input_report(0, 65)
    assert len(got) == 65 and got[0] == 0
    assert p.decode_report(bytes(got[1:])).snapshot.channels == fw.n
    assert handle.get_input_report(0, 9)[1:3] == [0x90, p.INPUT_REPORT_SEQ]
    for call in (lambda: handle.get_input_report(1, 65), lambda: handle.get_feature_report(0, 65)):
        with pytest.raises(OSError, match="read error"):
            call()
    assert handle.send_feature_report(bytes(65)) == -1 and "Pipe error" in handle.error()


# -- one source of truth -------------------------------------------------------------------------------------------------


def test_the_built_headers_are_what_the_python_sources_generate(tmp_path):
    sys.path.insert(0, str(firmware.FIRMWARE_DIR))
    try:
        import gen_headers
    finally:
        sys.path.remove(str(firmware.FIRMWARE_DIR))
    built = firmware.BUILD_DIR / "gen"
    assert (built / "protocol.h").read_text() == gen_headers.protocol_h()
    assert (built / "pins.h").read_text() == gen_headers.pins_h(None)
    assert (built / "descriptors.h").read_text() == gen_headers.descriptors_h(None)
    snap = gen_headers._offsets()
    raw = p.encode_snapshot(p.Snapshot(1, 2, 4, 8, 16, 6, True, 3, (p.Fault.OVER_CURRENT,) * 6, 0x01020304))
    assert raw[snap["uptime_ms"]:snap["uptime_ms"] + 4] == struct.pack("<I", 0x01020304)


def test_the_firmware_rig_is_the_default_rig_but_for_its_sequencer():
    body = lambda path: [line for line in path.read_text().splitlines() if not line.startswith("#")]  # noqa: E731
    default, other = body(DEFAULT_RIG), body(RIGS_DIR / "emulated-firmware.toml")
    assert len(default) == len(other)
    differ = [b for a, b in zip(default, other, strict=True) if a != b]
    assert differ == ['name = "emulated-firmware"',
                      'sequencer = "firmware"        # the boot sequencer: the Python model, or "firmware" (the C'
                      ' firmware under simavr)']


def test_make_firmware_is_incremental():
    assert Path(firmware.ELF).stat().st_mtime >= (firmware.FIRMWARE_DIR / "build" / "gen.stamp").stat().st_mtime
