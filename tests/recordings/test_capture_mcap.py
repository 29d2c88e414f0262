"""`hil capture export --mcap`: a capture's frames as ROS 2 point clouds, read back with the mcap library; any capture
the decoder accepts exports; hostile captures and options are one line and exit 2, with no file left behind."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hil.board import load_board
from hil.cli import COMMANDS, CommandTree
from hil.commands import radar_capture
from hil.errors import InputError
from hil.radar.capture import CaptureWriter, decode_file
from hil.radar.cloud import cloud
from hil.radar.frames import Frame, encode_frame
from hil.recordings.capture import export_capture
from hil.recordings.messages import cloud_points
from tests.commands.test_capture_command import tracking_recording
from tests.recordings.readback import matrix, profile, read_back


def hil(argv: list[str]) -> int:
    tree = CommandTree("hil", "test", COMMANDS)
    radar_capture.register(tree)
    return tree.main(argv)


def sdk3_frame(k: int, n: int, rng: np.random.Generator, *, side_info: bool = True) -> Frame:
    points = rng.normal(0.0, 2.0, size=(n, 4)).astype(np.float32)
    side = rng.integers(0, 400, size=(n, 2)).astype(np.int16) if side_info else None
    return Frame(k, points=points, side_info=side)


def recording(path, frames: list[Frame], period_s: float = 0.0667, junk: bytes = b"") -> list[float]:
    """A recording of `frames`, one chunk each (after `junk` in the first), at `period_s`; the chunks' times."""
    times = []
    with CaptureWriter(path, port="/dev/ttyUSB1", baud=921600, started_monotonic=0.0) as writer:
        for k, frame in enumerate(frames):
            t = 0.5 + k * period_s
            writer.write(t, (junk if k == 0 else b"") + encode_frame(frame))
            times.append(t)
    return times


def decoded_clouds(path) -> list[tuple[float | None, np.ndarray]]:
    """What the decoder produced: each accepted frame's arrival time and cloud, as float32 (the cloud's type)."""
    out: list[tuple[float | None, np.ndarray]] = []
    decode_file(path, on_frame=lambda f: out.append((f.arrival_time, cloud(f).astype(np.float32))))
    return out


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def test_the_export_is_one_point_cloud_per_frame_with_the_decoders_points(tmp_path, capsys):
    rng = np.random.default_rng(1)
    frames = [sdk3_frame(k, n, rng) for k, n in enumerate((5, 0, 12, 1, 30))]
    times = recording(tmp_path / "slot.cap", frames, junk=b"\x02\x01noise")
    out = tmp_path / "slot.mcap"
    assert hil(["capture", "export", "--mcap", str(out), str(tmp_path / "slot.cap")]) == 0
    line = capsys.readouterr().out.strip().splitlines()
    assert line == [f"{out}: 5 frames, 48 points from {tmp_path / 'slot.cap'} (recording, sdk3); /radar/points 5"]
    back = read_back(out)
    assert profile(out) == "ros2" and list(back) == ["/radar/points"]
    clouds = back["/radar/points"]
    assert {(r.type, r.encoding) for r in clouds} == {("sensor_msgs/msg/PointCloud2", "ros2msg/cdr")}
    assert [r.log_time_s for r in clouds] == pytest.approx(times)
    for r, (t, expected) in zip(clouds, decoded_clouds(tmp_path / "slot.cap"), strict=True):
        msg = r.message
        assert same(cloud_points(msg), expected)
        assert msg.header.frame_id == "radar" and msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9 == (
            pytest.approx(t))
        assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
            ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("doppler", 12, 7, 1), ("snr", 16, 7, 1)]
        assert (msg.height, msg.point_step, msg.row_step, msg.is_bigendian, msg.is_dense) == (
            1, 20, 20 * len(expected), False, True)
    assert not (tmp_path / "slot.mcap.part").exists()


def test_a_slot_puts_the_cloud_in_its_radar_frame_on_the_ring(tmp_path, capsys):
    rng = np.random.default_rng(2)
    recording(tmp_path / "s.cap", [sdk3_frame(k, 4, rng) for k in range(3)])
    out = tmp_path / "s.mcap"
    assert hil(["capture", "export", "--mcap", str(out), "--slot", "2", str(tmp_path / "s.cap")]) == 0
    back = read_back(out)
    assert set(back) == {"/radar_2/points", "/tf"} and len(back["/tf"]) == len(back["/radar_2/points"]) == 3
    assert {r.message.header.frame_id for r in back["/radar_2/points"]} == {"radar_2"}
    for r in back["/tf"]:
        (t,) = r.message.transforms
        assert (t.header.frame_id, t.child_frame_id) == ("ring", "radar_2")
        assert np.allclose(matrix(t.transform), load_board().slot(2).extrinsic(), atol=1e-9)


def test_a_raw_dump_is_stamped_in_frame_order_at_the_period(tmp_path, capsys):
    rng = np.random.default_rng(3)
    dump = tmp_path / "dump.bin"
    dump.write_bytes(b"".join(encode_frame(sdk3_frame(k, 3, rng, side_info=False)) for k in range(4)))
    out = tmp_path / "dump.mcap"
    assert hil(["capture", "export", "--mcap", str(out), "--period-ms", "50", str(dump)]) == 0
    clouds = read_back(out)["/radar/points"]
    assert [r.log_time_s for r in clouds] == pytest.approx([0.0, 0.05, 0.1, 0.15])
    assert all(not r.message.is_dense and np.isnan(cloud_points(r.message)[:, 4]).all() for r in clouds)  # no SNR


def test_a_tracking_recording_exports_its_cartesian_points(tmp_path, capsys):
    rec = tracking_recording(tmp_path / "t3d.cap", count=4)
    out = tmp_path / "t3d.mcap"
    assert hil(["capture", "export", "--mcap", str(out), str(rec)]) == 0
    clouds = read_back(out)["/radar/points"]
    decoded = decoded_clouds(rec)
    assert len(clouds) == len(decoded) == 4
    assert all(same(cloud_points(r.message), c) for r, (_, c) in zip(clouds, decoded, strict=True))
    y = cloud_points(clouds[0].message)[:30, 1]
    assert 2.3 < float(np.median(y)) < 2.7                  # the walker 2.5 m out along boresight


@st.composite
def captures(draw) -> tuple[list[Frame], bytes, list[int]]:
    """Frames of any size (points, with or without side info), junk before them, and the stream cut anywhere."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    frames = [sdk3_frame(draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 40)), rng,
                         side_info=draw(st.booleans())) for _ in range(draw(st.integers(1, 5)))]
    junk = draw(st.binary(max_size=64))
    stream = junk + b"".join(encode_frame(f) for f in frames)
    cuts = sorted(draw(st.lists(st.integers(1, max(1, len(stream) - 1)), max_size=6, unique=True)))
    return frames, stream, cuts


@settings(max_examples=40)
@given(captures())
def test_any_capture_the_decoder_accepts_exports_to_its_clouds(tmp_path_factory, capture):
    _, stream, cuts = capture
    path = tmp_path_factory.mktemp("cap") / "any.cap"
    with CaptureWriter(path, port="p", baud=921600, started_monotonic=0.0) as writer:
        for k, (a, b) in enumerate(zip([0, *cuts], [*cuts, len(stream)], strict=True)):
            writer.write(0.01 * (k + 1), stream[a:b])
    try:
        decoded = decoded_clouds(path)
    except InputError:                 # the junk made every frame unreadable: nothing the decoder accepts
        assume(False)
    out = path.with_suffix(".mcap")
    written = export_capture(path, out)
    clouds = read_back(out).get("/radar/points", [])
    assert written.frames == len(clouds) == len(decoded) > 0
    assert all(same(cloud_points(r.message), c) for r, (_, c) in zip(clouds, decoded, strict=True))
    assert [r.log_time_s for r in clouds] == pytest.approx([t for t, _ in decoded])


@pytest.mark.parametrize("content, message", [
    (b"", "the file is empty"),
    (bytes(range(256)) * 40, "no intact frame of sdk3, pplcount, tracking3d"),
    (b"\x89HILCAP\n\x40\x00\x00\x00{\"format\"", "broken recording: ends inside the header"),
])
def test_a_hostile_capture_is_one_line_exit_2_and_no_file(tmp_path, capsys, content, message):
    path = tmp_path / "hostile.bin"
    path.write_bytes(content)
    out = tmp_path / "out.mcap"
    assert hil(["capture", "export", "--mcap", str(out), str(path)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == "" and len(err) == 1 and err[0].startswith(f"hil: {path}: ") and message in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hostile.bin"]


@settings(max_examples=60)
@given(st.binary(max_size=3000))
def test_garbage_never_escapes_as_a_traceback(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("junk")
    path = folder / "junk.bin"
    path.write_bytes(data)
    out = folder / "junk.mcap"
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = hil(["capture", "export", "--mcap", str(out), str(path)])
    lines = err.getvalue().strip().splitlines()
    assert code in (0, 1, 2) and "Traceback" not in err.getvalue()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("hil: ") and not out.exists()
    else:
        assert "/radar/points" in read_back(out) or code == 1
    assert not (folder / "junk.mcap.part").exists()


@pytest.mark.parametrize("argv, message", [
    (["--slot", "9"], "--slot 9: the board has slots 0, 1, 2, 3, 4, 5"),
    (["--period-ms", "0"], "--period-ms 0.0"),
])
def test_bad_options_are_one_line(tmp_path, capsys, argv, message):
    rng = np.random.default_rng(4)
    recording(tmp_path / "s.cap", [sdk3_frame(0, 2, rng)])
    assert hil(["capture", "export", "--mcap", str(tmp_path / "o.mcap"), *argv, str(tmp_path / "s.cap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "o.mcap").exists()


def test_the_mcap_options_are_refused_without_mcap(tmp_path, capsys):
    rng = np.random.default_rng(7)
    recording(tmp_path / "s.cap", [sdk3_frame(0, 2, rng)])
    assert hil(["capture", "export", "--jsonl", "--slot", "1", str(tmp_path / "s.cap")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "--slot and --period-ms go with --mcap" in captured.err


def test_an_unwritable_output_is_one_line(tmp_path, capsys):
    rng = np.random.default_rng(5)
    recording(tmp_path / "s.cap", [sdk3_frame(0, 2, rng)])
    assert hil(["capture", "export", "--mcap", str(tmp_path / "no" / "o.mcap"), str(tmp_path / "s.cap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "o.mcap: no such file" in err[0]


def test_the_export_takes_one_of_jsonl_or_mcap(tmp_path, capsys):
    rng = np.random.default_rng(6)
    recording(tmp_path / "s.cap", [sdk3_frame(0, 2, rng)])
    for argv, message in ((["--jsonl", "--mcap", "o.mcap"], "argument --mcap: not allowed with argument --jsonl"),
                          ([], "one of the arguments --jsonl --mcap is required")):
        with pytest.raises(SystemExit) as usage:
            hil(["capture", "export", *argv, str(tmp_path / "s.cap")])
        assert usage.value.code == 2 and message in capsys.readouterr().err
