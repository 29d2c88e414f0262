"""The CLI driver against the emulated firmware over real ptys (and against a bench module with `--hw`).

Tests that only speak the CLI take `radar_ports` and run on the bench too; tests that need a fault, a second image or
the emulator's inside take `emulated_radar` or build an emulator, and skip under `--hw`.
"""

from __future__ import annotations

import time

import pytest

from hil.board import PROFILES_DIR
from hil.errors import (
    ConfigurationError,
    DeviceDisconnected,
    DeviceTimeout,
    FirmwareHalted,
)
from hil.radar.console import CommandRefused, RadarCli, ReplyKind
from hil.radar.firmware import Firmware, SensorState
from hil.radar.reader import FrameReader

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
TIMEOUT_S = 10.0


def driver(endpoint, **options) -> RadarCli:
    options = {"timeout_s": TIMEOUT_S, "start_timeout_s": TIMEOUT_S, **options}
    return RadarCli(endpoint.cli, label=f"slot {endpoint.slot} CLI", **options)


def ring_cfg(**replace: str) -> str:
    text = RING_CFG.read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return text


@pytest.fixture
def emulated_only(rig):
    if not rig.emulated:
        pytest.skip("needs the emulator (another image, a fault): not on the bench rig")


def test_configure_sends_the_cfg_line_by_line_and_the_sensor_streams(radar_ports):
    endpoint = radar_ports(0)
    with driver(endpoint) as cli, FrameReader(endpoint.data, label="slot 0 data") as reader:
        replies = cli.configure(RING_CFG)
        sent = [line.strip() for line in RING_CFG.read_text().splitlines() if line.strip() and line[0] != "%"]
        assert [r.command for r in replies] == sent and all(r.ok for r in replies)
        assert cli.status().sensor_state is SensorState.STARTED
        frame = reader.get(TIMEOUT_S)
        assert frame.points is not None and frame.side_info is not None and frame.arrival_time is not None


def test_stop_restart_and_start_again(radar_ports):
    endpoint = radar_ports(0)
    with driver(endpoint) as cli, FrameReader(endpoint.data) as reader:
        cli.configure(RING_CFG)
        assert cli.stop().kind is ReplyKind.DONE
        assert cli.status().sensor_state is SensorState.STOPPED
        assert cli.stop().ignored == "Ignored: Sensor is already stopped"
        assert cli.restart().ok and cli.status().started
        reader.get(TIMEOUT_S)
        assert cli.start().ignored == "Ignored: Sensor is already started"


def test_version_reports_the_aop_image(radar_ports):
    with driver(radar_ports(0)) as cli:
        version = cli.version()
        # TI's AOP test log shows "xWR64xx"; the AOP build's CLI source prints "xWR68xx_AOP": either is that image
        assert version.platform in ("xWR64xx", "xWR68xx_AOP") and version.sdk_version == "03.05.00.04"
        assert "RF F/W Version" in version.fields


def test_an_invalid_cfg_is_refused_before_anything_is_sent(radar_ports):
    bad = ring_cfg(**{"profileCfg 0 60.25 30 6 32": "profileCfg 0 60.25 30 6 30"})
    with driver(radar_ports(0)) as cli:
        with pytest.raises(ConfigurationError, match=r"not sent to slot 0 CLI.*line \d+: profileCfg: rampEndTime"):
            cli.configure(bad, source="bad.cfg")
        assert cli.status().sensor_state is SensorState.INIT   # nothing reached the firmware


def test_restart_with_nothing_to_restart_is_refused(radar_ports):
    with driver(radar_ports(0)) as cli:
        with pytest.raises(CommandRefused, match=r"'sensorStart 0' refused: .*Error -1") as info:
            cli.restart()
        assert info.value.reply.kind is ReplyKind.ERROR


def test_every_refusal_form_of_the_firmware(radar_ports):
    with driver(radar_ports(0)) as cli:
        assert cli.command("profileCfg 0 60", check=False).kind is ReplyKind.INVALID_USAGE
        assert cli.command("fooCfg 1", check=False).kind is ReplyKind.NOT_RECOGNIZED
        assert cli.command("% a comment", check=False).kind is ReplyKind.SKIPPED
        reply = cli.command("sensorStart 1", check=False)
        assert reply.kind is ReplyKind.ERROR and reply.error_code == -1
        with pytest.raises(CommandRefused, match="Invalid baud rate"):
            cli.set_data_baud(5_000_000)


def test_a_harmless_unknown_command_passes_where_the_validator_said_so(radar_ports):
    cfg = ring_cfg(**{"\nsensorStart": "\nbpmCfg -1 0 0 1\nsensorStart"})
    with driver(radar_ports(0)) as cli:
        replies = cli.configure(cfg)
        assert [r.kind for r in replies if r.command.startswith("bpmCfg")] == [ReplyKind.NOT_RECOGNIZED]
        assert cli.status().started


def test_configure_stops_at_the_first_refused_line_naming_it(emulated_only, radar_ports):
    # validated for the 68xx image, sent to an AOP module: bpmCfg is unknown there, and nothing said it was harmless
    cfg = ring_cfg(**{"\nsensorStart": "\nbpmCfg -1 0 0 1\nsensorStart"})
    number = cfg.splitlines().index("bpmCfg -1 0 0 1") + 1
    with driver(radar_ports(0), firmware=Firmware.XWR68XX) as cli:
        with pytest.raises(CommandRefused) as info:
            cli.configure(cfg, source="isk.cfg")
        message = str(info.value)
        assert f"isk.cfg:{number}: 'bpmCfg -1 0 0 1' refused: 'bpmCfg' is not recognized" in message
        assert info.value.line == number and "slot 0 CLI" in message
        assert cli.status().sensor_state is SensorState.INIT   # it stopped there: sensorStart was never sent


def test_the_68xx_image_refuses_an_aop_cfg_at_sensor_start(emulated_only, radar_ports):
    endpoint = radar_ports(0, firmware=Firmware.XWR68XX)
    number = RING_CFG.read_text().splitlines().index("sensorStart") + 1
    with driver(endpoint) as cli:   # the driver believes it talks to the AOP image
        with pytest.raises(CommandRefused, match=rf"ring_ssm.cfg:{number}: 'sensorStart' refused: "
                                                 r"Error: Full configuration.* / Error -1"):
            cli.configure(RING_CFG)


def test_a_change_the_firmware_asserts_on_halts_it(emulated_only, radar_ports):
    other = ring_cfg(**{"channelCfg 15 7 0": "channelCfg 15 3 0", "chirpCfg 2 2 0 0 0 0 0 4\n": "",
                        "frameCfg 0 2 64": "frameCfg 0 1 64"})
    with driver(radar_ports(0)) as cli:
        cli.configure(RING_CFG)
        with pytest.raises(FirmwareHalted, match=r"sent 'sensorStart'; the firmware halted: 'Exception: "):
            cli.configure(other)
        with pytest.raises(FirmwareHalted, match="halted earlier"):
            cli.status()


def test_a_halt_between_commands_is_seen_at_the_next_one(emulated_radar):
    with driver(emulated_radar) as cli:
        cli.configure(RING_CFG)
        emulated_radar.emulator.inject("halt", file="mss_main.c", line=812)
        time.sleep(0.2)
        with pytest.raises(FirmwareHalted, match=r"Exception: mss_main.c, line 812\."):
            cli.stop()


def test_slow_replies_time_out_naming_what_was_sent_and_the_driver_recovers(emulated_radar):
    with driver(emulated_radar, timeout_s=0.5) as cli:
        cli.command("flushCfg")
        emulated_radar.emulator.inject("slow_cli", seconds=1.5)
        with pytest.raises(DeviceTimeout) as info:
            cli.command("flushCfg")
        message = str(info.value)
        assert "slot 0 CLI" in message and "sent 'flushCfg'" in message and "'mmwDemo:/>'" in message
        assert "last bytes: b'" in message
        emulated_radar.emulator.inject("slow_cli", seconds=0)
        time.sleep(2.0)                       # the late reply arrives and is left behind
        assert cli.command("queryDemoStatus").lines[-1] == "Done"


def test_a_module_that_never_boots_times_out_waiting_for_the_prompt(emulated_radar):
    emulator = emulated_radar.emulator
    emulator.inject("dead")
    emulator.power_off()
    emulator.power_on()
    with RadarCli(emulator.ports()[0], timeout_s=0.5) as cli:
        with pytest.raises(DeviceTimeout, match=r"waited 0.5 s for 'mmwDemo:/>'"):
            cli.version()


def test_an_unplugged_module_is_a_disconnect_on_both_ports(emulated_radar):
    reported = []
    with driver(emulated_radar) as cli, FrameReader(emulated_radar.data, on_disconnect=reported.append) as reader:
        cli.configure(RING_CFG)
        reader.get(TIMEOUT_S)
        emulated_radar.emulator.inject("disconnect")
        with pytest.raises(DeviceDisconnected, match="slot 0 CLI.*went away"):
            cli.status()
        assert reader.disconnected.wait(TIMEOUT_S) and isinstance(reported[0], DeviceDisconnected)


def test_the_data_baud_change_with_its_ack_ping(emulated_radar):
    with driver(emulated_radar) as cli, FrameReader(emulated_radar.data) as reader:
        cli.configure(RING_CFG)
        reader.get(TIMEOUT_S)
        with pytest.raises(CommandRefused, match="not allowed after sensor has started"):
            cli.set_data_baud(1843200)
        cli.stop()
        ping = reader.set_baud(1843200)
        assert cli.set_data_baud(1843200).lines[0] == "Data port baud rate changed to 1843200"
        assert ping.wait(TIMEOUT_S)
        assert cli.status().data_baud == 1843200
        before = reader.counters.frames
        cli.restart()
        for _ in range(10):                      # frames queued before the stop come first: read past them
            frame = reader.get(TIMEOUT_S)
            if reader.counters.frames > before:
                break
        assert reader.counters.frames > before and frame.frame_number >= 1
