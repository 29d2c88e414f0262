"""The CLI driver: reply grammar, echo and line endings, timeouts, halt and disconnect over real ptys.

These tests drive the far end by hand (a scripted peer), for replies and failures an emulator would not produce
(garbled text, a prompt left over from a late banner, silence); `test_cli_emulated.py` runs the driver against the
emulated firmware.
"""

from __future__ import annotations

import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import (
    DeviceDisconnected,
    DeviceTimeout,
    FirmwareHalted,
    InputError,
    ProtocolError,
)
from hil.radar.console import CommandRefused, RadarCli, ReplyKind, classify
from hil.radar.firmware import SensorState

from .ptys import PROMPT, ScriptedCli


@pytest.mark.parametrize("lines, kind, code", [
    ([], ReplyKind.EMPTY, None),
    (["Done"], ReplyKind.DONE, None),
    (["Debug: Init Calibration Status = 0x1ffe", "Done"], ReplyKind.DONE, None),
    (["Ignored: Sensor is already stopped", "Done"], ReplyKind.IGNORED, None),
    (["Skipped"], ReplyKind.SKIPPED, None),
    (["Error -1"], ReplyKind.ERROR, -1),
    (["Error -204734462"], ReplyKind.ERROR, -204734462),
    (["Error: Full configuration must be provided before sensor can be started the first time", "Error -1"],
     ReplyKind.ERROR, -1),
    (["Error: Invalid usage of the CLI command", "Error -1"], ReplyKind.INVALID_USAGE, -1),
    (["'fooCfg' is not recognized as a CLI command"], ReplyKind.NOT_RECOGNIZED, None),
])
def test_reply_classification(lines, kind, code):
    reply = classify("cmd", lines)
    assert reply.kind is kind and reply.error_code == code
    assert reply.ok == (kind in (ReplyKind.EMPTY, ReplyKind.DONE, ReplyKind.IGNORED, ReplyKind.SKIPPED))


def test_a_reply_outside_the_grammar_is_refused():
    with pytest.raises(ValueError, match="grammar"):
        classify("cmd", ["Dome"])


@settings(max_examples=200)
@given(st.lists(st.text(max_size=60), max_size=5))
def test_classification_of_random_replies_only_raises_value_error(lines):
    try:
        reply = classify("cmd", lines)
    except ValueError:
        return
    assert reply.kind in ReplyKind


ANSWERS = {
    "sensorStop": ["Ignored: Sensor is already stopped", "Done"],
    "flushCfg": ["Done"],
    "profileCfg 0 60": ["Error: Invalid usage of the CLI command", "Error -1"],
    "fooCfg": ["'fooCfg' is not recognized as a CLI command"],
    "% comment": ["Skipped"],
    "sensorStart": ["Debug: Init Calibration Status = 0x1ffe", "Done"],
    "sensorStart 0": ["Error -1"],
    "queryDemoStatus": ["Sensor State: 2", "Data port baud rate: 921600", "Done"],
    "version": ["Platform                : xWR64xx", "mmWave SDK Version      : 03.05.00.04",
                "RF F/W Version          : 06.03.02.06.20.08.11", "Done"],
    "configDataPort 1843200 1": ["Data port baud rate changed to 1843200", "Done"],
    "configDataPort 5000000 1": ["Ignored: Invalid baud rate (5000000) specified", "Done"],
}


@pytest.fixture
def scripted():
    peers = []

    def make(respond=lambda line: ANSWERS.get(line, ["Done"]), *, open_cli=True, **kw):
        peer = ScriptedCli(respond, **kw)
        peers.append(peer)
        if not open_cli:
            return peer, None
        cli = RadarCli(peer.path, label="slot 0 CLI", timeout_s=0.5, start_timeout_s=1.0)
        peers.append(cli)
        return peer, cli

    yield make
    for p in reversed(peers):
        p.close()


def test_commands_send_one_line_with_a_bare_lf_and_strip_echo_and_line_endings(scripted):
    peer, cli = scripted()
    reply = cli.command("flushCfg")
    assert reply.kind is ReplyKind.DONE and reply.lines == ("Done",)
    assert peer.received == ["", "flushCfg"]        # the sync's blank line, then the command, no CR
    assert cli.stop().ignored == "Ignored: Sensor is already stopped"
    assert cli.command("% comment").kind is ReplyKind.SKIPPED
    assert cli.start().lines == ("Debug: Init Calibration Status = 0x1ffe", "Done")


@pytest.mark.parametrize("line, kind", [
    ("profileCfg 0 60", ReplyKind.INVALID_USAGE), ("fooCfg", ReplyKind.NOT_RECOGNIZED),
    ("sensorStart 0", ReplyKind.ERROR),
])
def test_refusals_raise_command_refused_naming_the_command_and_reply(scripted, line, kind):
    _, cli = scripted()
    with pytest.raises(CommandRefused) as info:
        cli.restart() if line == "sensorStart 0" else cli.command(line)
    assert info.value.reply.kind is kind and line in str(info.value) and "slot 0 CLI (/dev/pts/" in str(info.value)
    assert cli.command(line, check=False).kind is kind


def test_status_and_version(scripted):
    _, cli = scripted()
    status = cli.status()
    assert (status.sensor_state, status.data_baud, status.started) == (SensorState.STARTED, 921600, True)
    version = cli.version()
    assert version.platform == "xWR64xx" and version.sdk_version == "03.05.00.04"
    assert version.fields["RF F/W Version"] == "06.03.02.06.20.08.11"


def test_set_data_baud(scripted):
    peer, cli = scripted()
    assert cli.set_data_baud(1843200).lines[0] == "Data port baud rate changed to 1843200"
    with pytest.raises(CommandRefused, match="Invalid baud rate"):
        cli.set_data_baud(5000000)
    assert peer.received[-2:] == ["configDataPort 1843200 1", "configDataPort 5000000 1"]


def test_a_garbled_reply_is_a_protocol_error(scripted):
    _, cli = scripted(lambda line: [b"\x00\xffDo#e".decode("latin-1")])
    with pytest.raises(ProtocolError, match="grammar"):
        cli.command("flushCfg")


def test_a_prompt_left_over_from_a_late_banner_does_not_end_the_next_reply(scripted):
    def late(line):
        if line == "":
            return b"\n\r" + PROMPT + b"\n\r***\n\rxWR64xx MMW Demo 03.05.00.04\n\r***\n\r" + PROMPT
        return ["Done"]
    _, cli = scripted(late, banner=False)
    cli.sync()
    time.sleep(0.05)   # let the second prompt arrive before the command goes out
    assert cli.command("flushCfg").lines == ("Done",)


def test_a_silent_firmware_times_out_with_what_was_sent_awaited_and_received(scripted):
    _, cli = scripted(lambda line: None if line == "sensorStart" else ["Done"])
    with pytest.raises(DeviceTimeout) as info:
        cli.start()
    message = str(info.value)
    assert "slot 0 CLI (/dev/pts/" in message and "sent 'sensorStart'" in message
    assert "waited 1.0 s for 'mmwDemo:/>'" in message and "last bytes: b'" in message and "sensorStart\\n" in message


def test_expect_waits_for_a_pattern_and_times_out_like_pytest_embedded(scripted):
    peer, cli = scripted(banner=False)
    threading.Timer(0.1, peer.write, [b"noise Data port baud rate changed to 42\n\r"]).start()
    m = cli.expect(rb"changed to (\d+)", timeout_s=5)
    assert m.group(1) == b"42"
    with pytest.raises(DeviceTimeout, match=r"waited 0.2 s for 'never'; last bytes: .*changed to 42"):
        cli.expect_exact("never", timeout_s=0.2)


def test_a_halted_firmware_raises_firmware_halted_and_stays_halted(scripted):
    _, cli = scripted(lambda line: b"Exception: mmw_main.c, line 812.\n\r" if line == "sensorStart" else ["Done"])
    with pytest.raises(FirmwareHalted, match=r"sent 'sensorStart'.*Exception: mmw_main.c, line 812\..*power-cycle"):
        cli.start()
    with pytest.raises(FirmwareHalted, match="halted earlier"):
        cli.command("flushCfg")


def test_an_unsolicited_exception_between_commands_is_noticed(scripted):
    peer, cli = scripted()
    cli.command("flushCfg")
    peer.write(b"Exception: dss_main.c, line 77.\n\r")
    time.sleep(0.05)
    with pytest.raises(FirmwareHalted, match="dss_main.c, line 77"):
        cli.command("flushCfg")


def test_a_closed_port_is_a_disconnect(scripted):
    peer, cli = scripted(lambda line: None if line == "sensorStart" else ["Done"])
    cli.command("flushCfg")
    threading.Timer(0.1, peer.close).start()
    with pytest.raises(DeviceDisconnected, match="slot 0 CLI.*went away.*sensorStart"):
        cli.start()
    with pytest.raises(DeviceDisconnected):
        cli.command("flushCfg")


def test_lines_the_cli_cannot_take_are_input_errors(scripted):
    _, cli = scripted()
    with pytest.raises(InputError, match="one CLI line"):
        cli.command("flushCfg\nsensorStart")
    with pytest.raises(InputError, match="255-byte"):
        cli.command("x" * 256)


def test_a_missing_port_cannot_be_opened():
    with pytest.raises(DeviceDisconnected, match="cannot open"):
        RadarCli("/dev/pts/does-not-exist")
    with pytest.raises(InputError):
        RadarCli("nosuchscheme://x")


def test_an_open_pyserial_port_and_a_spy_url_work(scripted, tmp_path):
    import serial
    peer, _ = scripted(open_cli=False)
    spy = tmp_path / "spy.txt"
    with RadarCli(f"spy://{peer.path}?file={spy}", label="spied", timeout_s=0.5) as cli:
        assert cli.command("flushCfg").ok
    assert "flushCfg" in spy.read_text()
    port = serial.Serial(peer.path, 115200, timeout=0.1)
    with RadarCli(port, timeout_s=0.5) as cli:
        assert cli.command("flushCfg").ok
    assert port.is_open   # a port handed in stays the caller's
    port.close()


def test_log_path_keeps_a_transcript_and_timeouts_point_at_it(scripted, tmp_path):
    peer, _ = scripted(lambda line: None if line == "sensorStart" else ["Done"], open_cli=False)
    log = tmp_path / "cli.log"
    with RadarCli(peer.path, timeout_s=0.5, start_timeout_s=0.3, log_path=log) as cli:
        cli.command("flushCfg")
        with pytest.raises(DeviceTimeout, match=f"full log: {log}"):
            cli.start()
    assert b">>> flushCfg\n" in log.read_bytes() and b"Done\n\r" in log.read_bytes()


@settings(max_examples=40)
@given(st.binary(max_size=120).filter(lambda b: PROMPT not in b and b"Exception" not in b))
def test_hostile_reply_bytes_give_a_reply_or_a_protocol_error(hostile_cli, junk):
    peer, cli = hostile_cli
    peer.respond = lambda line: junk + b"\n\r" + PROMPT
    try:
        reply = cli.command("flushCfg", check=False)
    except ProtocolError as err:
        assert "flushCfg" in str(err)
    else:
        assert reply.kind in ReplyKind


@pytest.fixture(scope="module")
def hostile_cli():
    peer = ScriptedCli(lambda line: ["Done"])
    cli = RadarCli(peer.path, timeout_s=2)
    yield peer, cli
    cli.close()
    peer.close()


def test_an_exception_line_arriving_in_pieces_around_a_command_is_still_seen(scripted):
    peer, cli = scripted(lambda line: None if line == "queryDemoStatus" else ["Done"])
    cli.command("flushCfg")
    peer.echo = False                 # a halting firmware echoes nothing more
    peer.write(b"Exception: mss_main.c, li")
    time.sleep(0.1)
    threading.Timer(0.2, peer.write, [b"ne 1204.\n\r"]).start()
    with pytest.raises(FirmwareHalted, match=r"Exception: mss_main.c, line 1204\."):
        cli.command("queryDemoStatus")


def test_a_port_that_fails_in_termios_is_a_disconnect_too(scripted):
    import serial
    peer, _ = scripted(open_cli=False)

    class UnpluggedAfterWrite(serial.Serial):
        """A real pty port whose far end goes away right after a write, before pyserial's tcdrain (which then fails
        with termios.error, not an OSError): the timing of an unplug, made certain."""

        def write(self, data):
            n = super().write(data)
            if data != b"\n":
                peer.close()
            return n

    port = UnpluggedAfterWrite(peer.path, 115200, timeout=0.02)
    with RadarCli(port, label="slot 5 CLI", timeout_s=2) as cli:
        with pytest.raises(DeviceDisconnected, match="slot 5 CLI .*went away"):
            cli.command("flushCfg")
    port.close()
