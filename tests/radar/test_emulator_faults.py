"""Faults injected into an emulated module, as the unmodified drivers see them. They need the emulator, so they
skip on the bench (`emulated_radar`)."""

from __future__ import annotations

import time
from itertools import pairwise

import pytest
import serial

from hil.board import PROFILES_DIR
from hil.errors import DeviceDisconnected, DeviceTimeout, FirmwareHalted, InputError
from hil.faults import FaultRegistry
from hil.radar.console import RadarCli
from hil.radar.emulator.faults import FAULTS, FaultState
from hil.radar.reader import FrameReader

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
TIMEOUT_S = 10.0
PERIOD_S = 0.066667


@pytest.fixture
def streaming(emulated_radar):
    """The module configured with the ring's cfg and streaming; yields (endpoint, cli driver, frame reader)."""
    with RadarCli(emulated_radar.cli, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, \
            FrameReader(emulated_radar.data) as reader:
        cli.configure(RING_CFG)
        reader.get(TIMEOUT_S)
        yield emulated_radar, cli, reader


def frames_for(reader: FrameReader, seconds: float) -> list:
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            out.append(reader.get(max(0.01, deadline - time.monotonic())))
        except DeviceTimeout:
            break
    return out


def next_frames(reader: FrameReader, count: int) -> list:
    """The next `count` frames, each within TIMEOUT_S: as many as asked however slowly a busy host reads them."""
    return [reader.get(TIMEOUT_S) for _ in range(count)]


def latest(reader: FrameReader) -> int:
    """The newest frame's number, after what was already on the line."""
    return (frames_for(reader, 0.2) or next_frames(reader, 1))[-1].frame_number


def test_stall_silences_both_ports_and_frames_due_meanwhile_are_lost(streaming):
    endpoint, cli, reader = streaming
    before = reader.get(TIMEOUT_S).frame_number
    endpoint.emulator.inject("stall", seconds=0.6)
    t0 = time.monotonic()
    cli.command("queryDemoStatus")                       # the reply waits for the stall to end
    assert time.monotonic() - t0 >= 0.5
    frames = frames_for(reader, 0.5)
    numbers = [f.frame_number for f in frames]
    gaps = [b - a for a, b in pairwise([before] + numbers)]
    assert max(gaps) >= 6                                # about 9 frames of 66.7 ms were never sent
    assert reader.counters.rejected_total == 0


def test_dropped_bytes_cost_one_frame_and_the_next_is_intact(streaming):
    endpoint, _, reader = streaming
    last = latest(reader)
    endpoint.emulator.inject("drop_bytes", count=20)
    frames = next_frames(reader, 6)
    numbers = [last] + [f.frame_number for f in frames]
    assert [b - a for a, b in pairwise(numbers)].count(2) == 1, numbers    # exactly one frame lost
    assert reader.counters.bytes_skipped > 0


def test_a_drop_rate_loses_frames_until_it_is_set_back_to_zero(streaming):
    endpoint, _, reader = streaming
    endpoint.emulator.inject("drop_bytes", rate=0.01)
    frames_for(reader, 0.7)
    rejected = reader.counters.rejected_total + reader.counters.bytes_skipped
    assert rejected > 0
    endpoint.emulator.inject("drop_bytes", rate=0)
    frames_for(reader, 0.2)
    frames = next_frames(reader, 6)
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))


def test_a_garbage_burst_is_skipped_and_no_frame_is_lost(streaming):
    endpoint, _, reader = streaming
    frames_for(reader, 0.2)
    skipped = reader.counters.bytes_skipped
    endpoint.emulator.inject("garbage", bytes=500)
    frames = next_frames(reader, 6)
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert reader.counters.bytes_skipped - skipped >= 500


def test_a_truncated_frame_is_rejected_and_the_next_one_arrives(streaming):
    endpoint, _, reader = streaming
    last = latest(reader)
    endpoint.emulator.inject("truncate", keep_fraction=0.4)
    frames = next_frames(reader, 6)
    numbers = [last] + [f.frame_number for f in frames]
    assert [b - a for a, b in pairwise(numbers)].count(2) == 1, numbers
    assert reader.counters.rejected_total >= 1


def test_disconnect_makes_both_ports_vanish_until_a_power_cycle(streaming):
    endpoint, cli, reader = streaming
    emulator = endpoint.emulator
    emulator.inject("disconnect")
    assert emulator.ports() is None
    assert reader.disconnected.wait(TIMEOUT_S)
    with pytest.raises(DeviceDisconnected):
        cli.command("queryDemoStatus")
    emulator.set_power(True)                             # still powered: nothing changes
    assert emulator.ports() is None
    emulator.set_power(False)
    emulator.set_power(True)
    assert emulator.wait_booted(TIMEOUT_S)
    cli_path, _ = emulator.ports()
    with RadarCli(cli_path, timeout_s=TIMEOUT_S) as fresh:
        assert fresh.status().state_name == "INIT"        # a freshly booted firmware


def test_power_off_is_a_usb_unplug_for_an_open_port(emulated_radar):
    with serial.Serial(emulated_radar.data, 921600, timeout=0.1) as port:
        emulated_radar.emulator.power_off()
        with pytest.raises(serial.SerialException):
            port.read(1)
            port.read(1)


def test_halt_prints_the_exception_then_nothing_until_power_cycled(streaming):
    endpoint, cli, reader = streaming
    endpoint.emulator.inject("halt", file="mss_main.c", line=1204)
    with pytest.raises(FirmwareHalted, match=r"Exception: mss_main\.c, line 1204\."):
        cli.command("queryDemoStatus")
    frames_for(reader, 0.2)
    assert frames_for(reader, 0.5) == []                  # the data port is silent too
    with serial.Serial(endpoint.cli, 115200, timeout=0.3) as port:
        port.write(b"version\n")
        assert port.read(100) == b""                      # no echo, no prompt
    endpoint.emulator.set_power(False)
    endpoint.emulator.set_power(True)
    assert endpoint.emulator.wait_booted(TIMEOUT_S)
    with RadarCli(endpoint.emulator.ports()[0], timeout_s=TIMEOUT_S) as fresh:
        assert fresh.status().state_name == "INIT"


def test_slow_cli_delays_every_reply(emulated_radar):
    emulated_radar.emulator.inject("slow_cli", seconds=0.3)
    with RadarCli(emulated_radar.cli, timeout_s=TIMEOUT_S) as cli:
        cli.sync()
        t0 = time.monotonic()
        cli.command("flushCfg")
        cli.command("queryDemoStatus")
        assert time.monotonic() - t0 >= 0.6
        emulated_radar.emulator.inject("slow_cli", seconds=0)
        t0 = time.monotonic()
        cli.command("flushCfg")
        assert time.monotonic() - t0 < 0.3
    with RadarCli(emulated_radar.cli, timeout_s=0.1) as impatient:
        emulated_radar.emulator.inject("slow_cli", seconds=1.0)
        with pytest.raises(DeviceTimeout, match="sent 'flushCfg'"):
            impatient.sync(timeout_s=2.0)
            impatient.command("flushCfg")


def test_a_dead_module_never_speaks_after_its_next_power_on(emulated_radar):
    emulator = emulated_radar.emulator
    emulator.inject("dead")
    emulator.set_power(False)
    emulator.set_power(True)
    assert emulator.ports() is not None                   # it enumerates...
    assert not emulator.wait_booted(0.8)                  # ...but prints no banner
    with RadarCli(emulator.ports()[0], timeout_s=0.5) as cli:
        with pytest.raises(DeviceTimeout):
            cli.sync()
    emulator.set_power(False)
    emulator.set_power(True)                              # the fault was for one power-on
    assert emulator.wait_booted(TIMEOUT_S)


def test_a_module_that_hangs_after_boot_banners_then_stays_silent(emulated_radar):
    emulator = emulated_radar.emulator
    emulator.inject("hang_after_boot", power_ons=None)
    for _ in range(2):
        emulator.set_power(False)
        emulator.set_power(True)
        assert emulator.wait_booted(TIMEOUT_S)
        with RadarCli(emulator.ports()[0], timeout_s=0.5) as cli:
            with pytest.raises(DeviceTimeout):
                cli.sync()
    emulator.clear()
    emulator.set_power(False)
    emulator.set_power(True)
    assert emulator.wait_booted(TIMEOUT_S)
    with RadarCli(emulator.ports()[0], timeout_s=TIMEOUT_S) as cli:
        cli.sync()


@pytest.mark.parametrize("fault, params, match", [
    ("explode", {}, "unknown fault"),
    ("stall", {}, "needs seconds"),
    ("stall", {"seconds": -1}, "seconds"),
    ("stall", {"minutes": 1}, "no parameter minutes"),
    ("drop_bytes", {}, "exactly one of count or rate"),
    ("drop_bytes", {"rate": 2.0}, "rate"),
    ("garbage", {"bytes": "many"}, "bytes"),
    ("truncate", {"keep_fraction": 1.5}, "keep_fraction"),
    ("dead", {"power_ons": 0}, "power_ons"),
    ("halt", {"line": "x"}, "line"),
])
def test_bad_faults_are_input_errors(emulated_radar, fault, params, match):
    with pytest.raises(InputError, match=match):
        emulated_radar.emulator.inject(fault, **params)


def test_every_documented_fault_is_known():
    faults = FaultRegistry("radar", FaultState().handlers())
    for fault in FAULTS:
        if fault not in ("disconnect", "halt"):
            params = {"stall": {"seconds": 0.1}, "drop_bytes": {"count": 1}, "slow_cli": {"seconds": 0.0}}.get(fault, {})
            assert faults.inject(fault, **params).name == fault
