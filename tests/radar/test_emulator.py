"""The emulated module's CLI port: banner, echo, LF CR, prompt, every reply through the firmware model, the data baud.

Tests that only speak the CLI use `radar_ports` and run against the bench too (`--hw`); tests that need to see the
emulator from inside (its boot, its image, its data-port pacing) construct it or use `emulated_radar`.
"""

from __future__ import annotations

import time

import pytest
import serial

from hil.board import PROFILES_DIR
from hil.errors import ConfigurationError
from hil.radar.console import CommandRefused, RadarCli, ReplyKind
from hil.radar.emulator.module import RadarEmulator
from hil.radar.grammar import Firmware
from hil.radar.reader import FrameReader
from hil.scenes.catalog import make_scene

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
PROMPT = b"mmwDemo:/>"
TIMEOUT_S = 10.0


def read_until(port: serial.Serial, marker: bytes, timeout_s: float = TIMEOUT_S) -> bytes:
    data = bytearray()
    deadline = time.monotonic() + timeout_s
    while marker not in data and time.monotonic() < deadline:
        data += port.read(port.in_waiting or 1)
    assert marker in data, f"no {marker!r} in {bytes(data)!r}"
    return bytes(data)


@pytest.fixture
def cli(radar_ports):
    endpoint = radar_ports(0)
    with RadarCli(endpoint.cli, label="slot 0 CLI", timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as driver:
        yield driver


def test_banner_at_power_up_then_the_prompt():
    emulator = RadarEmulator(0, scene=make_scene("empty"), boot_delay_s=0.3)
    try:
        emulator.power_on()
        with serial.Serial(emulator.ports()[0], 115200, timeout=0.1) as port:
            data = read_until(port, PROMPT)
        stars = b"*" * 42
        assert data == stars + b"\n\rxWR64xx MMW Demo 03.05.00.04\n\r" + stars + b"\n\r" + PROMPT
    finally:
        emulator.close()


def test_the_xwr68xx_image_prints_its_own_banner_and_needs_bpmcfg():
    emulator = RadarEmulator(0, scene=make_scene("empty"), firmware=Firmware.XWR68XX, boot_delay_s=0.3)
    try:
        emulator.power_on()
        with serial.Serial(emulator.ports()[0], 115200, timeout=0.1) as port:
            assert b"xWR68xx MMW Demo 03.05.00.04" in read_until(port, PROMPT)
        with RadarCli(emulator.ports()[0], firmware="xwr68xx", timeout_s=TIMEOUT_S) as driver:
            with pytest.raises(ConfigurationError, match="bpmCfg"):
                driver.configure(RING_CFG)          # the validator refuses it before a byte is sent
            for line in RING_CFG.read_text().splitlines():
                if line and not line.startswith("%") and line != "sensorStart":
                    driver.command(line)
            reply = driver.command("sensorStart", check=False)
        assert reply.kind is ReplyKind.ERROR
        assert "Full configuration must be provided" in reply.text
    finally:
        emulator.close()


def test_every_byte_is_echoed_and_lines_end_in_lf_cr(radar_ports):
    endpoint = radar_ports(0)
    with serial.Serial(endpoint.cli, 115200, timeout=0.1) as port:
        port.write(b"\n")
        read_until(port, PROMPT)
        port.write(b"flushCfg\n")
        assert read_until(port, PROMPT) == b"flushCfg\nDone\n\r" + PROMPT
        port.write(b"queryDemoStatus\r")                 # a CR is echoed CR LF and ends the line as LF does
        data = read_until(port, PROMPT)
        assert data.startswith(b"queryDemoStatus\r\n") and b"Sensor State: 0\n\r" in data
        port.write(b"% a comment\n")
        assert read_until(port, PROMPT) == b"% a comment\nSkipped\n\r" + PROMPT
        port.write(b"   \n")                             # a blank line: only the prompt again
        assert read_until(port, PROMPT) == b"   \n" + PROMPT


def test_a_line_longer_than_the_read_buffer_is_taken_in_pieces(emulated_radar):
    with serial.Serial(emulated_radar.cli, 115200, timeout=0.1) as port:
        port.write(b"\n")
        read_until(port, PROMPT)
        port.write(b"x" * 300 + b"\n")
        data = read_until(port, PROMPT) + read_until(port, PROMPT)
    assert data.count(b"is not recognized as a CLI command") == 2      # 255 bytes, then the other 45


def test_the_driver_configures_starts_stops_and_restarts(cli):
    assert cli.version().platform == "xWR68xx_AOP"
    replies = cli.configure(RING_CFG)
    assert replies[-1].command == "sensorStart" and replies[-1].kind is ReplyKind.DONE
    assert cli.status().started
    assert cli.stop().kind is ReplyKind.DONE
    assert cli.status().state_name == "STOPPED"
    assert cli.stop().kind is ReplyKind.IGNORED                          # already stopped
    assert cli.restart().kind is ReplyKind.DONE
    assert cli.status().started
    assert cli.start().ignored == "Ignored: Sensor is already started"


@pytest.mark.parametrize("line, kind, text", [
    ("fooCfg 1 2", ReplyKind.NOT_RECOGNIZED, "'fooCfg' is not recognized as a CLI command"),
    ("profileCfg 0 60", ReplyKind.INVALID_USAGE, "Error: Invalid usage of the CLI command"),
    ("sensorStart", ReplyKind.ERROR, "Full configuration must be provided"),
    ("sensorStart 1", ReplyKind.ERROR, "Reconfig is not supported"),
    ("guiMonitor 4 1 0 0 0 0 0", ReplyKind.ERROR, "Subframe number is invalid"),
])
def test_the_firmware_models_refusals_reach_the_driver(cli, line, kind, text):
    with pytest.raises(CommandRefused) as refused:
        cli.command(line)
    assert refused.value.reply.kind is kind and text in refused.value.reply.text


def test_commands_not_allowed_while_running_are_ignored(cli):
    cli.configure(RING_CFG)
    reply = cli.command("configDataPort 460800 1")
    assert reply.kind is ReplyKind.IGNORED
    assert reply.ignored == "Ignored: This command is not allowed after sensor has started"
    assert cli.status().data_baud == 921600


def test_config_data_port_rebauds_the_data_side_and_pings(emulated_radar):
    with RadarCli(emulated_radar.cli, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, \
            serial.Serial(emulated_radar.data, 460800, timeout=0.1) as data:
        reply = cli.set_data_baud(460800)
        assert "Data port baud rate changed to 460800" in reply.lines
        assert read_until(data, b"\xff" * 16) == b"\xff" * 16
        assert cli.status().data_baud == 460800
        cli.configure(RING_CFG)
        deadline = time.monotonic() + TIMEOUT_S
        while len(emulated_radar.emulator.frame_log.records()) < 3 and time.monotonic() < deadline:
            data.read(data.in_waiting or 1)
        record = emulated_radar.emulator.frame_log.records()[-1]
    # Paced at the new baud: the frame's last byte is due its size x 10 bits / 460800 after it was ready.
    assert record.scheduled_s - record.frame_start_s >= record.bytes * 10 / 460800


def test_a_changed_channel_cfg_after_the_first_start_halts_the_firmware(cli):
    from hil.errors import FirmwareHalted

    cli.configure(RING_CFG)
    cli.stop()
    for line in RING_CFG.read_text().splitlines():
        if line and not line.startswith("%") and line not in ("sensorStart", "sensorStop"):
            cli.command(line.replace("channelCfg 15 7 0", "channelCfg 15 5 0"), check=False)
    with pytest.raises(FirmwareHalted, match="Exception: mmw_cli.c, line"):
        cli.command("sensorStart")


def test_the_data_port_streams_once_the_driver_starts_the_sensor(radar_ports):
    endpoint = radar_ports(0)
    with RadarCli(endpoint.cli, timeout_s=TIMEOUT_S, start_timeout_s=TIMEOUT_S) as cli, \
            FrameReader(endpoint.data) as reader:
        cli.configure(RING_CFG)
        frames = [reader.get(TIMEOUT_S) for _ in range(5)]
        cli.stop()
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + 5))
    assert all(f.tlv_types() in ([1, 7], [1]) for f in frames)            # guiMonitor -1 1 0 0 0 0 0
