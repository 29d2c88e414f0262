"""The ring bring-up against the emulators: the clean boot, every fault it must report, and recovery."""

import time
from itertools import pairwise
from pathlib import Path

import pytest

import hil.bringup
from fixtures.sequencer import model_only
from fixtures.waits import wait_for
from hil.bringup import BANNER_MISSED, STATES
from hil.errors import BringUpError, FirmwareHalted, InputError
from hil.rig import DEFAULT_RIG, load_rig
from hil.rigs import open_rig

#: Each test boots an emulated ring (one module at a time, as the sequencer does): seconds each, so not in test-fast
pytestmark = pytest.mark.slow

FAST = """
[emulation]
scene = "default"
enumeration_delay_s = 0.05
boot_delay_s = {boot_delay_s}
wire_pacing = true
sequencer = "{sequencer}"
{extra_emulation}

[timing]
enumeration_timeout_s = {enumeration_timeout_s}
banner_timeout_s = 1.0
dwell_s = 0.02
"""


@pytest.fixture
def make_ring(tmp_path: Path, pytestconfig, sequencer_kind):
    """`make_ring(serials={slot: serial}, enumeration_timeout_s=1.0, **emulation_options)` -> an unbooted emulated
    rig with short emulation delays, closed after the test; its sequencer is the model or the firmware."""
    if pytestconfig.getoption("--hw"):
        pytest.skip("injects faults into the emulated rig")
    made = []

    def make(*, serials=None, enumeration_timeout_s=1.0, hub_power_switching=None, boot_delay_s=0.1, **options):
        base = DEFAULT_RIG.read_text()
        base = base[:base.index("[emulation]")]
        extra = f'hub_power_switching = "{hub_power_switching}"' if hub_power_switching else ""
        text = base + FAST.format(extra_emulation=extra, enumeration_timeout_s=enumeration_timeout_s,
                                  sequencer=sequencer_kind, boot_delay_s=boot_delay_s)
        for slot, serial in (serials or {}).items():
            text += f'\n[[radar.slot]]\nslot = {slot}\nserial = "{serial}"\n'
        text = text.replace('[radar]\nfirmware = "xwr64xx-aop"\n', '[radar]\nfirmware = "xwr64xx-aop"\n', 1)
        path = tmp_path / f"rig{len(made)}.toml"
        path.write_text(_move_radar_slots(text))
        ring = open_rig(load_rig(path), **options)
        made.append(ring)
        return ring

    yield make
    for ring in made:
        ring.close()


def _move_radar_slots(text: str) -> str:
    """[[radar.slot]] tables must follow [radar]; put the appended ones right after it."""
    head, sep, slots = text.partition("\n[[radar.slot]]")
    if not sep:
        return text
    slots = sep + slots
    i = head.index("[radar]")
    j = head.index("\n[", i + 1)
    return head[:j] + "\n" + slots.strip("\n").replace("\n\n", "\n") + "\n" + head[j:]


# -- the clean boot: both worlds ------------------------------------------------------------------------------


def test_every_slot_comes_up_at_its_own_hub_port(booted_ring):
    report = booted_ring.report
    board = booted_ring.board
    assert [s.slot for s in report.slots] == [s.index for s in board.slots]
    for s in report.slots:
        assert s.state == "ok", s.line()
        assert s.hub_port == board.slot(s.slot).hub_port
        assert s.cli and s.data and s.cli != s.data and s.serial
        assert s.platform
        if s.banner is None:                 # a host slower than the firmware's boot: documented, forgiven
            assert s.reason == BANNER_MISSED and s.banner_t is None
        else:
            assert "MMW Demo" in s.banner and s.enumerated_t <= s.banner_t <= s.ready_t
        assert s.powered_t <= s.enumerated_t <= s.ready_t
    assert len({s.serial for s in report.slots}) == len(report.slots)
    assert len({s.cli for s in report.slots}) == len(report.slots)


def test_two_modules_are_never_in_their_boot_transient_at_once(booted_ring):
    slots = booted_ring.report.slots
    for before, after in pairwise(slots):
        assert after.powered_t >= before.ready_t + booted_ring.timing.dwell_s * 0.9
    ons = [e for e in booted_ring.report.power_events if e.on]
    assert [e.slot for e in ons] == [s.slot for s in slots]
    assert all(a.t < b.t for a, b in pairwise(ons))


def test_a_booted_slot_answers_on_its_cli(booted_ring):
    with booted_ring.cli(0) as cli:
        assert cli.version().platform


def test_the_report_serialises_as_the_issue_says(booted_ring):
    data = booted_ring.report.to_json()
    assert set(data) >= {"slots", "power_events", "boot_s"}
    for s in data["slots"]:
        assert set(s) >= {"slot", "hub_port", "cli", "data", "serial", "state", "reason", "powered_t", "enumerated_t"}
        assert s["state"] in STATES
    assert all(set(e) == {"t", "slot", "on"} for e in data["power_events"])


# -- faults: the emulated world ---------------------------------------------------------------------------------


def test_a_dead_module_is_reported_and_switched_off_and_the_rest_come_up(make_ring):
    ring = make_ring()
    ring.emulator.inject("dead", slot=2, power_ons=None)
    report = ring.boot(retries=0)
    bad = report.slot(2)
    assert bad.state == "no-banner" and bad.enumerated_t is not None
    assert "no banner within 1 s of enumeration and no answer to `version` (nothing received)" in bad.reason
    assert all(s.ok for s in report.slots if s.slot != 2)
    assert not ring.emulator.module_powered(2)
    assert [(e.slot, e.on) for e in report.power_events if e.slot == 2] == [(2, True), (2, False)]
    assert not report.ok


def test_a_banner_that_went_by_before_the_port_opened_is_forgiven_when_version_answers(make_ring, monkeypatch):
    late = 0.4                                   # longer than the rig's boot_delay_s: the banner is out and gone
    radar_cli = hil.bringup.RadarCli
    opened = []

    def slow_host(*args, **kwargs):              # opens slot 0's CLI late, as a loaded host does
        if not opened:
            time.sleep(late)
        opened.append(args)
        return radar_cli(*args, **kwargs)

    monkeypatch.setattr(hil.bringup, "RadarCli", slow_host)
    report = make_ring().boot(retries=0)
    assert report.ok, [s.line() for s in report.slots]
    first, rest = report.slots[0], report.slots[1:]
    assert first.banner is None and first.banner_t is None and first.reason == BANNER_MISSED and first.platform
    assert first.ready_t >= first.enumerated_t + late
    assert rest[0].powered_t >= first.ready_t
    assert all(s.banner and not s.reason for s in rest)


def test_a_module_that_never_enumerates(make_ring):
    ring = make_ring(enumeration_timeout_s=0.5)
    ring.emulator.inject("no_enumeration", slot=4)
    report = ring.boot()
    bad = report.slot(4)
    assert bad.state == "no-enumeration" and bad.enumerated_t is None and bad.cli is None
    assert bad.reason.startswith("no CP2105 at hub port 5 0.5 s after power-on")
    assert all(s.ok for s in report.slots if s.slot != 4)


def test_a_power_fault_the_sequencer_saw_is_named(make_ring):
    ring = make_ring(enumeration_timeout_s=0.5)
    model_only(ring.emulator.sequencer, "the model's power-good timeout is a knob; the firmware's is 200 ms (test_firmware.py)")
    ring.emulator.sequencer.pgood_timeout_s = 0.02     # trips before the CP2105 would enumerate
    ring.emulator.sequencer.inject("no_power_good", channel=1)
    report = ring.boot(retries=0)
    assert report.slot(1).state == "no-enumeration"
    assert "the sequencer reports POWER_GOOD_TIMEOUT on channel 1" in report.slot(1).reason


def test_a_module_that_loses_power_while_booting(make_ring):
    # the CP2105 enumerates 0.05 s after power, the banner comes 1.05 s after; the timeout trips at 0.5 s, in the
    # middle (at 0.08 s of a 0.15 s boot, a busy host had not seen the enumeration before the port went away)
    ring = make_ring(boot_delay_s=1.0)
    model_only(ring.emulator.sequencer, "the model's power-good timeout is a knob; the firmware's is 200 ms (test_firmware.py)")
    ring.emulator.sequencer.pgood_timeout_s = 0.5
    ring.emulator.sequencer.inject("no_power_good", channel=1)
    s = ring.boot(retries=0).slot(1)
    assert s.state == "no-banner" and s.enumerated_t is not None
    assert "its CLI port went away while it booted" in s.reason
    assert "the sequencer reports POWER_GOOD_TIMEOUT on channel 1" in s.reason


def test_modules_in_swapped_hub_ports_are_caught(make_ring):
    ring = make_ring()
    ring.emulator.inject("cable", slot=2, hub_port=5)
    ring.emulator.inject("cable", slot=4, hub_port=3)
    report = ring.boot()
    assert report.slot(2).state == "wrong-port"
    assert report.slot(2).reason == "its CP2105 enumerated at hub port 5, not at its own port 3: check the cable"
    assert report.slot(4).state == "wrong-port" and "hub port 3, not at its own port 5" in report.slot(4).reason
    assert {s.slot for s in report.slots if s.ok} == {0, 1, 3, 5}


def test_a_module_with_another_serial_than_the_rig_expects(make_ring):
    ring = make_ring(serials={1: "00E2FFFF"})
    ring.emulator.serials[1] = "00E24283"           # slot 3's module sits in slot 1
    report = ring.boot()
    assert report.slot(1).state == "wrong-port"
    assert "hub port 2 has CP2105 00E24283, the rig expects 00E2FFFF in slot 1: modules swapped?" == report.slot(1).reason


def enumerated(ring, slot: int) -> None:
    """Wait for a module the DIP switch forced on to enumerate at its hub port."""
    port = ring.board.slot(slot).hub_port
    wait_for(lambda: ring.discover().at_hub_port(port) is not None, 5.0, f"slot {slot}'s module at hub port {port}")


def test_dip_switches_override_the_sequence(make_ring):
    ring = make_ring()
    ring.emulator.set_dip(1, False)
    ring.emulator.set_dip(3, True)
    enumerated(ring, 3)                               # the forced-on module enumerates before the bring-up
    report = ring.boot()
    off, on = report.slot(1), report.slot(3)
    assert off.state == on.state == "forced-by-DIP"
    assert off.reason == "the DIP switch holds channel 1 off: the module is not powered"
    assert on.reason.startswith("the DIP switch holds channel 3 on: powered outside the sequence; enumerated at hub port 4")
    assert on.cli is not None and on.serial == ring.emulator.serials[3]
    assert {s.slot for s in report.slots if s.ok} == {0, 2, 4, 5}


def test_a_sequencer_that_does_not_answer_stops_the_bring_up_clearly(make_ring):
    ring = make_ring()
    model_only(ring.emulator.sequencer, "a silent MCU that no watchdog resets")
    ring.emulator.sequencer.inject("silent")
    with pytest.raises(BringUpError) as err:
        ring.boot()
    text = str(err.value)
    seq = ring.board.sequencer.id
    assert text.startswith(f"sequencer (ATmega32u4 {seq.vid:04x}:{seq.pid:04x} on hub port 7)")
    assert "the sequencer does not answer: sent GET_VERSION (seq 1), waited 1 s for its reply; received nothing" in text


def test_a_sequencer_that_is_not_there(make_ring):
    ring = make_ring()
    ring.emulator.usb.ring_hub.hub.power[7] = False      # as if its port were dark from the start
    ring.emulator.sequencer.usb_power(False)
    with pytest.raises(BringUpError, match="cannot open it"):
        ring.boot()


def test_a_hung_module_is_retried_once_by_default(make_ring):
    ring = make_ring()
    ring.emulator.inject("hang_after_boot", slot=3, power_ons=1)
    report = ring.boot()
    s = report.slot(3)
    assert s.ok and s.attempts == 2
    assert s.reason.startswith("came up after 1 power-cycle(s); first no-answer: printed its banner but does not answer")


def test_a_module_that_hangs_after_boot_is_recovered_through_the_sequencer(make_ring):
    ring = make_ring()
    ring.emulator.inject("hang_after_boot", slot=3, power_ons=1)
    report = ring.boot(retries=0)
    assert report.slot(3).state == "no-answer"
    recovered = ring.recover(3)
    assert recovered.ok and recovered.reason == "power-cycled through the sequencer"
    assert ring.report.slot(3) is recovered and ring.report.ok
    with ring.cli(3) as cli:
        assert cli.version().platform


def test_a_halted_module_is_recovered(make_ring):
    ring = make_ring()
    assert ring.boot().ok
    with ring.cli(0) as cli:
        ring.emulator.inject("halt", slot=0)
        with pytest.raises(FirmwareHalted):
            cli.version()
    boots = ring.emulator.host.module(0).power_ons
    assert ring.recover(0).ok
    assert ring.emulator.host.module(0).power_ons == boots + 1       # it was really power-cycled
    with ring.cli(0) as cli:
        assert cli.version().platform


def test_a_dip_held_module_is_recovered_through_hub_port_power(make_ring):
    ring = make_ring()
    ring.emulator.set_dip(2, True)
    enumerated(ring, 2)
    ring.boot()
    ring.emulator.inject("halt", slot=2)
    r = ring.recover(2)
    assert r.ok and r.reason == "power-cycled through the hub port 3 power"
    assert r.banner is not None                          # it really rebooted
    assert [(e.slot, e.on) for e in ring.report.power_events[-2:]] == [(2, False), (2, True)]


def test_a_silent_sequencer_falls_back_to_hub_port_power(make_ring):
    ring = make_ring()
    model_only(ring.emulator.sequencer, "a silent MCU that no watchdog resets")
    assert ring.boot().ok
    ring.emulator.sequencer.inject("silent")
    assert ring.recover(5).reason == "power-cycled through the hub port 6 power"


def test_without_per_port_switching_recovery_says_why_it_cannot(make_ring):
    ring = make_ring(hub_power_switching="ganged")
    assert ring.hub().power_switching == "ganged"
    ring.emulator.set_dip(4, True)
    enumerated(ring, 4)
    report = ring.boot()                                 # the bring-up itself needs no port power
    assert {s.slot for s in report.slots if s.ok} == {0, 1, 2, 3, 5}
    with pytest.raises(BringUpError) as err:
        ring.recover(4)
    assert str(err.value).startswith("slot 4: cannot power-cycle it: the sequencer cannot (POWER_OFF channel 4: a DIP"
                                     " switch overrides it (channel 4 held on)) and the hub switches port power"
                                     " ganged, not per port")


def test_cutting_a_hub_port_powers_its_module_off_and_back(make_ring):
    ring = make_ring()
    assert ring.boot().ok
    hub = ring.hub()
    hub.set_port_power(2, False)
    assert not ring.emulator.module_powered(1) and ring.discover().at_hub_port(2) is None
    hub.set_port_power(2, True, settle=False)
    assert ring.emulator.module_powered(1)
    wait_for(lambda: (found := ring.discover().at_hub_port(2)) is not None and found.complete, 5.0,
             "the module at hub port 2 again, both its ports")


def test_an_emulated_rig_needs_an_emulated_description():
    from hil.emulation.rig import EmulatedRig
    from hil.rig import BENCH_RIG
    with pytest.raises(InputError, match="emulated"):
        EmulatedRig(load_rig(BENCH_RIG))
