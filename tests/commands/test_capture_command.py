"""`hil capture record|decode|stats|export`: output shapes, exit codes, one-line errors."""

from __future__ import annotations

import json
import os
import tty

import numpy as np
import pytest

from fixtures.waits import start_when
from hil.cli import COMMANDS, CommandTree
from hil.commands import radar_capture
from hil.radar.capture import CaptureWriter
from hil.radar.frames import Frame, encode_frame
from hil.radar.pplcount import POINT_DTYPE
from hil.radar.tracking3d import Tracking3dFrame, encode_tracking3d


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
    (["capture", "decode", "/nonexistent/dump.bin"], "/nonexistent/dump.bin: no such file"),
    (["capture", "record", "--port", "nosuch://x", "out.cap"], "not a serial port path or pyserial URL"),
    (["capture", "record", "--port", "/dev/pts/no-such-pty", "--seconds", "1", "out.cap"],
     "/dev/pts/no-such-pty: no such file"),
    (["capture", "record", "--port", "loop://", "--seconds", "0", "out.cap"], "--seconds 0"),
    (["capture", "record", "--port", "loop://", "--seconds", "nan", "out.cap"], "--seconds nan"),
    (["capture", "record", "--port", "loop://", "--frames", "0", "out.cap"], "--frames 0"),
    (["capture", "record", "--port", "loop://", "--seconds", "inf", "out.cap"], "--seconds inf"),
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
        assert hil(["capture", "record", "--port", os.ttyname(slave), "--frames", "5", "--seconds", "30", "--json",
                    str(out)]) == 0
    finally:
        os.close(master)
        os.close(slave)
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 5 and summary["bytes"] == len(data) and summary["disconnected"] is None
    assert hil(["capture", "decode", "--json", str(out)]) == 0
    decoded = json.loads(capsys.readouterr().out)
    assert decoded["kind"] == "recording" and decoded["frames"] == 5 and decoded["points"] == 15


def test_a_recording_of_no_frame_exits_1_as_its_decode_does(tmp_path, capsys):
    master, slave = os.openpty()
    tty.setraw(master)
    out, port = tmp_path / "silent.cap", os.ttyname(slave)
    try:
        code = hil(["capture", "record", "--port", port, "--seconds", "0.3", "--json", str(out)])
    finally:
        os.close(master)
        os.close(slave)
    captured = capsys.readouterr()
    assert json.loads(captured.out)["frames"] == 0
    assert code == 1
    assert captured.err.strip().splitlines() == [f"hil: {out}: no frame recorded in 0.3 s from {port} "
                                                 "(0 bytes: silent at 921600 baud)"]
    assert hil(["capture", "decode", "--format", "sdk3", str(out)]) == 1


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
        code = hil(["capture", "record", "--rig", str(rig), "--slot", "2", "--frames", "3", "--seconds", "30",
                    "--json", str(tmp_path / "s2.cap")])
    finally:
        os.close(master)
        os.close(slave)
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 3 and summary["baud"] == 921600 and summary["port"] == path


UNITS = np.array([0.01, 0.01, 0.00028, 0.00025, 0.04], np.float32)


def tracking_frames(count: int) -> bytes:
    """A walker 2.5 m out along boresight, 30 points in a 0.4 m column, and two stray points per frame."""
    rng = np.random.default_rng(3)
    out = b""
    for k in range(1, count + 1):
        p = np.zeros(32, POINT_DTYPE)
        p["range"] = np.r_[rng.normal(2.5, 0.05, 30), 0.3, 5.0] / 0.00025
        p["elevation"] = np.r_[rng.uniform(-0.08, 0.08, 30), 0.0, 0.0] / 0.01
        p["doppler"] = np.r_[rng.normal(-0.4, 0.03, 30), 0.0, 0.0] / 0.00028
        p["snr"] = rng.uniform(20, 40, 32) / 0.04
        out += encode_tracking3d(Tracking3dFrame(k, point_units=UNITS, points=p, presence=1))
    return out


def tracking_recording(path, count: int = 20, period_s: float = 0.055):
    with CaptureWriter(path, port="/dev/ttyUSB1", baud=921600, started_monotonic=0.0) as writer:
        data = tracking_frames(count)
        size = len(data) // count
        for k in range(count):
            writer.write(period_s * k, data[k * size:(k + 1) * size])
    return path


def test_the_stats_and_export_commands_are_in_the_hil_tree():
    assert COMMANDS["capture stats"][0] == COMMANDS["capture export"][0] == "hil.commands.radar_capture"


def test_decode_reads_the_format_from_the_stream_and_says_so(tmp_path, capsys):
    dump = tmp_path / "t3d.bin"
    dump.write_bytes(tracking_frames(4))
    assert hil(["capture", "decode", "--json", str(dump)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["format"], out["sniffed"], out["frames"], out["points"]) == ("tracking3d", True, 4, 128)
    assert out["tlv_types"] == {"1020": 4, "1021": 4}
    assert hil(["capture", "decode", str(dump)]) == 0
    assert "raw, tracking3d frames (format read from the stream)" in capsys.readouterr().out
    assert hil(["capture", "decode", "--json", "--format", "sdk3", str(dump)]) == 1   # forced: none of its frames
    forced = json.loads(capsys.readouterr().out)
    assert (forced["format"], forced["sniffed"], forced["frames"]) == ("sdk3", False, 0)
    assert forced["rejected_by_reason"] == {"tlv_type": 4}


def test_stats_of_a_tracking_recording(tmp_path, capsys):
    rec = tracking_recording(tmp_path / "t3d.cap")
    assert hil(["capture", "stats", "--json", "--height", "1.5", "--tilt", "0", str(rec)]) == 0
    f = json.loads(capsys.readouterr().out)
    assert (f["format"], f["kind"], f["frames"]) == ("tracking3d", "recording", 20)
    assert f["mounting"] == {"height_m": 1.5, "tilt_deg": 0.0, "given": True}
    assert f["points_per_frame"]["p50"] == 32 and f["frames_under_10_points"] == 0.0 and f["count_cv"] == 0.0
    assert f["near_field_per_frame"] == 1 and f["below_floor_or_above_2_6_m_per_frame"] == 0
    assert f["person"]["frames_share"] == 1.0 and f["person"]["points_per_frame"]["p50"] == 30
    assert {v for v in f["person"]["points_by_range_m"].values() if v is not None} == {30}   # 2-2.5 or 2.5-3 m
    assert f["person"]["doppler_spread_mps_by_speed"]["0.2-0.5"] == pytest.approx(0.077, abs=0.03)
    assert 14 < f["person"]["snr_db"]["p50"] < 16 and f["stray"]["per_frame_with_person"]["mean"] == 2
    assert f["intervals"]["p50_ms"] == pytest.approx(55.0) and f["intervals"]["over_1_5_periods"] == 0.0
    assert hil(["capture", "stats", str(rec)]) == 0
    text = capsys.readouterr().out
    assert "tracking3d frames (format read from the stream), 20 frames" in text
    assert "⚠ the reference recording's mounting" in text and "frame intervals p1/p5/p50/p95/p99" in text


def test_stats_of_a_raw_dump_has_no_intervals(tmp_path, capsys):
    dump = tmp_path / "t3d.bin"
    dump.write_bytes(tracking_frames(5))
    assert hil(["capture", "stats", "--json", str(dump)]) == 0
    f = json.loads(capsys.readouterr().out)
    assert f["intervals"] is None and f["mounting"]["given"] is False and f["frames"] == 5
    assert hil(["capture", "stats", str(dump)]) == 0
    assert "no arrival times (a raw dump)" in capsys.readouterr().out


def test_export_writes_one_json_line_per_frame(tmp_path, capsys):
    rec = tracking_recording(tmp_path / "t3d.cap", count=6)
    assert hil(["capture", "export", "--jsonl", str(rec)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["frame"] for r in lines] == [1, 2, 3, 4, 5, 6]
    assert [r["t"] for r in lines] == pytest.approx([0.055 * k for k in range(6)])
    assert all(len(r["points"]) == 32 and all(len(p) == 5 for p in r["points"]) for r in lines)
    x, y, z, v, snr = lines[0]["points"][0]
    assert 2.3 < y < 2.7 and abs(x) < 0.01 and -0.5 < v < -0.3 and 14 < snr < 16   # sensor frame: y boresight


def test_stats_and_export_of_an_emulated_recording(emulated_radar, tmp_path, capsys):
    from hil.board import PROFILES_DIR
    from hil.radar.console import RadarCli
    out = tmp_path / "slot0.cap"
    with RadarCli(emulated_radar.cli, timeout_s=10, start_timeout_s=10) as cli:
        cli.configure(PROFILES_DIR / "ring_ssm.cfg")
        # twelve frames however long a busy host takes to deliver them (1.5 s gave 9 at load 9)
        assert hil(["capture", "record", "--port", emulated_radar.data, "--frames", "12", "--seconds", "60", "--json",
                    str(out)]) == 0
    capsys.readouterr()
    assert hil(["capture", "decode", "--json", str(out)]) == 0
    decoded = json.loads(capsys.readouterr().out)
    assert decoded["format"] == "sdk3" and decoded["sniffed"] and 12 <= decoded["frames"] < 100   # not 60 s
    assert hil(["capture", "stats", "--json", str(out)]) == 0
    f = json.loads(capsys.readouterr().out)
    assert f["format"] == "sdk3" and f["frames"] == decoded["frames"]
    assert f["points_per_frame"]["mean"] == pytest.approx(decoded["points"] / decoded["frames"], abs=1e-3)
    assert f["snr_db"]["p50"] is not None and f["intervals"] is not None   # side info (TLV 7) and arrival times
    assert hil(["capture", "export", "--jsonl", str(out)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == decoded["frames"] and sum(len(r["points"]) for r in lines) == decoded["points"]
    arrivals = [r["t"] for r in lines]
    assert arrivals == sorted(arrivals)
    # the intervals are the recording's own (how fast a busy host delivered them is not this test's business)
    assert f["intervals"]["p50_ms"] == pytest.approx(float(np.median(np.diff(arrivals))) * 1000.0, abs=1e-3)


@pytest.mark.parametrize("command", [["decode"], ["stats"], ["stats", "--json"], ["export", "--jsonl"]])
@pytest.mark.parametrize("content, message", [
    (b"", "the file is empty"),
    (bytes(range(256)) * 40, "no intact frame of sdk3, pplcount, tracking3d"),
    (tracking_frames(1)[:100], "no intact frame"),                  # a dump cut short inside its only frame
    (b"\x89HILCAP\n\x40\x00\x00\x00{\"format\"", "broken recording: ends inside the header"),
])
def test_hostile_captures_exit_2_with_one_line_naming_the_file(tmp_path, capsys, command, content, message):
    path = tmp_path / "hostile.bin"
    path.write_bytes(content)
    code = hil(["capture", *command, str(path)])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"hil: {path}: ") and message in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize("option, message", [
    (["--height", "0"], "--height 0.0"), (["--tilt", "120"], "--tilt 120.0"), (["--period-ms", "-5"], "--period-ms"),
])
def test_stats_refuses_bad_mounting_values_with_one_line(tmp_path, capsys, option, message):
    dump = tmp_path / "t3d.bin"
    dump.write_bytes(tracking_frames(2))
    assert hil(["capture", "stats", *option, str(dump)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
