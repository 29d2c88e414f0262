"""`hil capture record` / `hil capture decode`: output shapes, exit codes, one-line errors."""

from __future__ import annotations

import json
import os
import tty

import numpy as np
import pytest

from fixtures.waits import start_when
from hil.cli import COMMANDS, CommandTree
from hil.commands import radar_capture
from hil.radar.frames import Frame, encode_frame


def hil(argv: list[str]) -> int:
    """The `hil` command with the capture commands (the tree as `hil.cli.build_tree` makes it, capture part)."""
    tree = CommandTree("hil", "test", COMMANDS)
    radar_capture.register(tree)
    return tree.main(argv)


def frames(count: int) -> bytes:
    rng = np.random.default_rng(0)
    return b"".join(encode_frame(Frame(k, points=rng.normal(size=(3, 4)).astype(np.float32), stats=np.zeros(6)))
                    for k in range(count))


def test_the_capture_commands_are_in_the_hil_tree():
    assert COMMANDS["capture record"][0] == COMMANDS["capture decode"][0] == "hil.commands.radar_capture"


def test_decode_json_shape(tmp_path, capsys):
    dump = tmp_path / "dump.bin"
    dump.write_bytes(b"noise" + frames(4) + frames(1)[:50])
    assert hil(["capture", "decode", "--json", str(dump)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {k: out[k] for k in ("frames", "points", "rejected", "bytes_skipped")} == {
        "frames": 4, "points": 12, "rejected": 1, "bytes_skipped": 55}
    assert out["rejected_by_reason"] == {"truncated": 1} and out["tlv_types"] == {"1": 4, "6": 4}
    assert out["kind"] == "raw" and out["format"] == "sdk3"


def test_decode_human_output(tmp_path, capsys):
    dump = tmp_path / "dump.bin"
    dump.write_bytes(frames(3))
    assert hil(["capture", "decode", str(dump)]) == 0
    out = capsys.readouterr().out
    assert "frames 3 (numbers 0..2, 0 missing), points 9" in out and "TLV types: 1 x3, 6 x3" in out


def test_decode_of_a_capture_without_frames_in_a_forced_format_exits_1(tmp_path, capsys):
    dump = tmp_path / "noise.bin"
    dump.write_bytes(os.urandom(2000).replace(b"\x02", b"\x03"))
    assert hil(["capture", "decode", "--json", "--format", "sdk3", str(dump)]) == 1
    assert json.loads(capsys.readouterr().out)["frames"] == 0


@pytest.mark.parametrize("argv, message", [
    (["capture", "decode", "/nonexistent/dump.bin"], "/nonexistent/dump.bin: cannot read"),
    (["capture", "record", "--port", "nosuch://x", "out.cap"], "not a serial port path or pyserial URL"),
    (["capture", "record", "--port", "/dev/pts/no-such-pty", "--seconds", "1", "out.cap"], "cannot open the port"),
    (["capture", "record", "--port", "loop://", "--seconds", "0", "out.cap"], "--seconds 0"),
    (["capture", "record", "--slot", "0", "out.cap"], "names no data port for slot 0"),
    (["capture", "record", "--slot", "9", "out.cap"], "--slot 9"),
])
def test_bad_input_is_one_line_no_traceback(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code = hil(argv)
    err = capsys.readouterr().err
    assert code in (1, 2) and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_broken_recording_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.cap"
    bad.write_bytes(b"\x89HILCAP\n\x01")
    assert hil(["capture", "decode", str(bad)]) == 2
    assert "broken recording" in capsys.readouterr().err


def test_record_then_decode(tmp_path, capsys):
    master, slave = os.openpty()
    tty.setraw(master)
    data = frames(5)
    out = tmp_path / "rec.cap"
    # pyserial empties a port's input when it opens it: the frames go out once the recording (its file) has begun
    start_when(out.exists, os.write, master, data)
    try:
        assert hil(["capture", "record", "--port", os.ttyname(slave), "--seconds", "1", "--json", str(out)]) == 0
    finally:
        os.close(master)
        os.close(slave)
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 5 and summary["bytes"] == len(data) and summary["disconnected"] is None
    assert hil(["capture", "decode", "--json", str(out)]) == 0
    decoded = json.loads(capsys.readouterr().out)
    assert decoded["kind"] == "recording" and decoded["frames"] == 5 and decoded["points"] == 15


def test_the_hil_command_decodes_as_a_subprocess(tmp_path):
    import subprocess
    import sys
    dump = tmp_path / "dump.bin"
    dump.write_bytes(frames(2))
    done = subprocess.run([sys.executable, "-m", "hil.cli", "capture", "decode", "--json", str(dump)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["frames"] == 2


def test_record_a_slot_named_by_the_rig_description(tmp_path, capsys):
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    rig = tmp_path / "bench.toml"
    rig.write_text(f"""[rig]
name = "t"
kind = "bench"
[usb]
hub_location = "1-2"
[[radar.slot]]
slot = 2
cli = "/dev/null"
data = "{path}"
[robot]
host = "192.0.2.1"
""")
    start_when((tmp_path / "s2.cap").exists, os.write, master, frames(3))
    try:
        code = hil(["capture", "record", "--rig", str(rig), "--slot", "2", "--seconds", "1", "--json",
                    str(tmp_path / "s2.cap")])
    finally:
        os.close(master)
        os.close(slave)
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 3 and summary["baud"] == 921600 and summary["port"] == path
