"""Captures: the recording format, its reader against broken files, record over a pty, decode of both kinds."""

from __future__ import annotations

import json
import struct
import threading
import time
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fixtures.waits import start_when, wait_for
from hil.errors import InputError
from hil.radar.capture import (
    FORMATS,
    MAGIC,
    CaptureReader,
    CaptureWriter,
    decode_file,
    is_recording,
    iter_chunks,
    record,
    sniff_format,
)
from hil.radar.frames import Frame, encode_frame, temperature_array
from hil.radar.pplcount import POINT_DTYPE, PeopleCountingFrame, encode_people_counting
from hil.radar.tracking3d import Tracking3dFrame, encode_tracking3d

from .ptys import PtyPeer


def frames_stream(count: int, start: int = 0, n: int = 4) -> list[bytes]:
    rng = np.random.default_rng(start)
    return [encode_frame(Frame(start + k, points=rng.normal(size=(n, 4)).astype(np.float32),
                               side_info=rng.integers(0, 300, (n, 2)), stats=np.zeros(6),
                               temperature=temperature_array(k))) for k in range(count)]


def write_recording(path, chunks, *, port="/dev/ttyUSB1", baud=921600):
    with CaptureWriter(path, port=port, baud=baud, started_monotonic=100.0) as writer:
        for t, data in chunks:
            writer.write(100.0 + t, data)
    return path


def test_the_recording_layout_is_as_documented(tmp_path):
    path = write_recording(tmp_path / "r.cap", [(0.5, b"abc"), (0.75, b"de")])
    raw = path.read_bytes()
    assert raw.startswith(MAGIC)
    (n,) = struct.unpack_from("<I", raw, 8)
    header = json.loads(raw[12:12 + n])
    assert header["format"] == 1 and header["port"] == "/dev/ttyUSB1" and header["baud"] == 921600
    assert header["started_monotonic"] == 100.0 and header["started_utc"].endswith("Z")
    assert raw[12 + n:] == struct.pack("<QI", 500_000_000, 3) + b"abc" + struct.pack("<QI", 750_000_000, 2) + b"de"


def test_chunks_come_back_with_their_times_and_iter_chunks_counts_from_the_first(tmp_path):
    path = write_recording(tmp_path / "r.cap", [(0.5, b"abc"), (0.75, b"de"), (2.0, b"f")])
    reader = CaptureReader(path)
    assert reader.port == "/dev/ttyUSB1" and reader.baud == 921600
    assert list(reader.chunks()) == [(0.5, b"abc"), (0.75, b"de"), (2.0, b"f")] and not reader.truncated
    assert list(iter_chunks(path)) == [(0.0, b"abc"), (0.25, b"de"), (1.5, b"f")]


@settings(max_examples=40)
@given(st.lists(st.tuples(st.floats(0, 1e4), st.binary(min_size=1, max_size=300)), max_size=20))
def test_random_chunks_round_trip(tmp_path_factory, chunks):
    chunks = sorted(chunks, key=lambda c: c[0])
    path = write_recording(tmp_path_factory.mktemp("rt") / "r.cap", chunks)
    back = list(CaptureReader(path).chunks())
    assert [d for _, d in back] == [d for _, d in chunks]
    assert all(abs(t - t0) < 1e-6 for (t, _), (t0, _) in zip(back, chunks, strict=True))


def test_a_recording_cut_short_keeps_every_byte_it_has(tmp_path):
    path = write_recording(tmp_path / "r.cap", [(0.1, b"0123456789"), (0.2, b"abcdefghij")])
    path.write_bytes(path.read_bytes()[:-4])
    reader = CaptureReader(path)
    assert list(reader.chunks()) == [(0.1, b"0123456789"), (0.2, b"abcdef")] and reader.truncated
    path.write_bytes(path.read_bytes()[:-10])   # now inside the second chunk's header
    reader = CaptureReader(path)
    assert list(reader.chunks()) == [(0.1, b"0123456789")] and reader.truncated


@pytest.mark.parametrize("blob, rule", [
    (MAGIC + b"\x05", "inside the header"),
    (MAGIC + struct.pack("<I", 100) + b"{}", "inside the header"),
    (MAGIC + struct.pack("<I", 1 << 20), "header length"),
    (MAGIC + struct.pack("<I", 4) + b"\xff\xfe{}", "not JSON"),
    (MAGIC + struct.pack("<I", 2) + b"[]", "not a JSON object"),
    (MAGIC + struct.pack("<I", 13) + b'{"format": 7}', "format 7"),
    (MAGIC + struct.pack("<I", 26) + b'{"format": 1, "baud": "x"}', "baud"),
])
def test_broken_recordings_are_input_errors_naming_file_and_rule(tmp_path, blob, rule):
    path = tmp_path / "bad.cap"
    path.write_bytes(blob)
    with pytest.raises(InputError, match=rule) as info:
        CaptureReader(path)
    assert str(path) in str(info.value) and info.value.exit_code == 2


def test_not_a_recording_and_missing_files(tmp_path):
    raw = tmp_path / "dump.bin"
    raw.write_bytes(b"\x02\x01\x04\x03 raw")
    assert not is_recording(raw)
    with pytest.raises(InputError, match="raw dump"):
        CaptureReader(raw)
    with pytest.raises(InputError, match="cannot read"):
        decode_file(tmp_path / "missing.bin")


@settings(max_examples=60)
@given(st.binary(max_size=400))
def test_hostile_recordings_give_input_errors_or_chunks_nothing_else(tmp_path_factory, tail):
    path = tmp_path_factory.mktemp("h") / "h.cap"
    path.write_bytes(MAGIC + tail)
    try:
        summary = decode_file(path)
    except InputError:
        return
    assert summary.kind == "recording"


def test_decode_counts_only_accepted_frames_and_their_points(tmp_path):
    good = frames_stream(6)
    damaged = bytearray(good[2])
    damaged[45] ^= 0xFF          # the points TLV's length: the frame is refused
    stream = good[0] + good[1] + bytes(damaged) + b"junk" + good[3] + good[5]
    raw = tmp_path / "dump.bin"
    raw.write_bytes(stream)
    s = decode_file(raw)
    assert (s.kind, s.frames, s.points, s.rejected) == ("raw", 4, 16, 1)
    assert s.bytes == len(stream) and s.bytes_skipped == len(damaged) + 4
    assert sum(s.rejected_by_reason.values()) == 1
    assert s.tlv_types == {"1": 4, "6": 4, "7": 4, "9": 4}
    assert (s.first_frame, s.last_frame, s.frame_number_gaps) == (0, 5, 2)


def test_a_recording_and_a_raw_dump_of_the_same_bytes_decode_alike(tmp_path):
    stream = b"".join(frames_stream(5))
    cuts = [0, 17, 300, 301, 900, len(stream)]
    chunks = [(0.01 * k, stream[a:b]) for k, (a, b) in enumerate(pairwise(cuts))]
    rec = write_recording(tmp_path / "r.cap", chunks)
    raw = tmp_path / "dump.bin"
    raw.write_bytes(stream)
    a, b = decode_file(rec), decode_file(raw)
    assert (a.kind, b.kind) == ("recording", "raw")
    assert (a.frames, a.points, a.bytes) == (b.frames, b.points, b.bytes) == (5, 20, len(stream))
    assert a.chunks == 5 and a.duration_s == pytest.approx(0.04) and a.port == "/dev/ttyUSB1"


def test_decode_people_counting_captures(tmp_path):
    frames = [encode_people_counting(PeopleCountingFrame(k, point_units=np.ones(5, np.float32),
                                                         points=np.zeros(3, POINT_DTYPE), presence=1))
              for k in range(3)]
    raw = tmp_path / "ppl.bin"
    raw.write_bytes(b"".join(frames))
    s = decode_file(raw, format="pplcount")
    assert (s.frames, s.points, s.tlv_types, s.sniffed) == (3, 9, {"6": 3, "11": 3}, False)
    with pytest.raises(InputError, match="unknown format"):
        decode_file(raw, format="nope")


UNITS = np.array([0.01, 0.01, 0.00028, 0.00025, 0.04], np.float32)


def compressed_points(n: int, rng: np.random.Generator) -> np.ndarray:
    p = np.zeros(n, POINT_DTYPE)
    p["range"], p["azimuth"] = rng.integers(4000, 16000, n), rng.integers(-50, 50, n)
    p["doppler"], p["snr"] = rng.integers(-3000, 3000, n), rng.integers(100, 600, n)
    return p


def format_stream(format: str, count: int, n: int = 5) -> list[bytes]:
    """`count` frames of `format`, numbered from 1, `n` points each."""
    rng = np.random.default_rng(1)
    if format == "sdk3":
        return frames_stream(count, 1, n)
    if format == "pplcount":
        return [encode_people_counting(PeopleCountingFrame(k, point_units=UNITS, points=compressed_points(n, rng)))
                for k in range(1, count + 1)]
    return [encode_tracking3d(Tracking3dFrame(k, point_units=UNITS, points=compressed_points(n, rng), presence=1))
            for k in range(1, count + 1)]


@pytest.mark.parametrize("kind", ["raw", "recording"])
@pytest.mark.parametrize("format", FORMATS)
def test_the_format_is_read_from_the_first_frames(tmp_path, format, kind):
    stream = b"line noise" + b"".join(format_stream(format, 6))
    if kind == "raw":
        path = tmp_path / "dump.bin"
        path.write_bytes(stream)
    else:
        path = write_recording(tmp_path / "r.cap", [(0.01 * k, stream[k * 100:(k + 1) * 100])
                                                     for k in range(len(stream) // 100 + 1)])
    assert sniff_format(path) == format
    s = decode_file(path)
    assert (s.format, s.sniffed, s.kind, s.frames, s.points, s.rejected) == (format, True, kind, 6, 30, 0)


def test_frames_without_tlvs_are_sdk3_unless_frames_of_another_format_come_too(tmp_path):
    path = tmp_path / "dump.bin"
    bare = encode_frame(Frame(1))   # the SDK 3.5 header and no TLV: both 40-byte formats accept it
    path.write_bytes(bare * 3)
    assert sniff_format(path) == "sdk3"
    path.write_bytes(bare * 3 + b"".join(format_stream("tracking3d", 1)))
    assert sniff_format(path) == "tracking3d" and decode_file(path).frames == 4


@pytest.mark.parametrize("content, why", [
    (b"", "the file is empty"),
    (bytes(range(256)) * 8, "no intact frame of sdk3, pplcount, tracking3d in its first 2048 bytes"),
    (b"".join(format_stream("tracking3d", 1))[:-40], "no intact frame"),   # the one frame cut short
    (b"".join(format_stream("pplcount", 1))[:47], "no intact frame"),      # inside the header
    (MAGIC + struct.pack("<I", 27) + b'{"format": 1, "baud": 9600}', "the recording holds no data-port bytes"),
    (MAGIC + struct.pack("<I", 40) + b"{", "broken recording"),
])
def test_a_capture_of_no_known_format_is_an_input_error_naming_the_file(tmp_path, content, why):
    path = tmp_path / "capture.bin"
    path.write_bytes(content)
    with pytest.raises(InputError, match=why) as info:
        decode_file(path)
    assert str(info.value).startswith(f"{path}: ") and info.value.exit_code == 2 and "\n" not in str(info.value)
    if "broken" not in why:   # forced, the same bytes decode to no frame (the commands exit 1)
        assert decode_file(path, format="sdk3").frames == 0


def test_each_frame_comes_with_its_arrival_time_in_a_recording_and_none_in_a_dump(tmp_path):
    parts = format_stream("tracking3d", 3)
    rec = write_recording(tmp_path / "r.cap", [(0.055 * k, part) for k, part in enumerate(parts)])
    raw = tmp_path / "dump.bin"
    raw.write_bytes(b"".join(parts))
    seen: list[tuple[int, float | None]] = []
    decode_file(rec, on_frame=lambda f: seen.append((f.frame_number, f.arrival_time)))
    assert seen == [(1, 0.0), (2, 0.055), (3, 0.11)]
    seen.clear()
    decode_file(raw, on_frame=lambda f: seen.append((f.frame_number, f.arrival_time)))
    assert seen == [(1, None), (2, None), (3, None)]


def test_record_a_pty_data_port_and_decode_the_recording(tmp_path):
    peer = PtyPeer()
    stop = threading.Event()
    chunks = frames_stream(200)

    def stream():
        for data in chunks:
            if stop.is_set():
                return
            peer.write(data)
            time.sleep(0.002)

    feeder = threading.Thread(target=stream)
    out = tmp_path / "rec.cap"
    try:
        feeder.start()
        summary = record(peer.path, 0.6, out, label="slot 0 data")
    finally:
        stop.set()
        feeder.join()
        peer.close()
    assert summary.disconnected is None and summary.frames > 0 and summary.seconds >= 0.6
    decoded = decode_file(out)
    assert decoded.frames >= summary.frames - 1 and decoded.bytes == summary.bytes
    assert decoded.frame_number_gaps == 0 and decoded.port == peer.path
    times = [t for t, _ in iter_chunks(out)]
    assert times[0] == 0.0 and times == sorted(times)


def test_record_ends_early_on_a_disconnect_and_keeps_what_it_had(tmp_path):
    peer = PtyPeer()
    data = b"".join(frames_stream(3))
    out = tmp_path / "rec.cap"

    def send_then_hang_up() -> None:           # once recording: the data, and the far end gone once it is recorded
        header = out.stat().st_size
        peer.write(data)
        wait_for(lambda: out.stat().st_size >= header + len(data), 10.0, "the data in the recording")
        peer.close()

    start_when(out.exists, send_then_hang_up)
    t0 = time.monotonic()
    summary = record(peer.path, 30, out)
    assert time.monotonic() - t0 < 20
    assert summary.disconnected and "went away" in summary.disconnected
    assert summary.frames == 3 and summary.bytes == len(data)
    assert decode_file(out).frames == 3


def test_record_the_emulated_data_port_and_replay_its_timing(emulated_radar, tmp_path):
    from hil.board import PROFILES_DIR
    from hil.radar.console import RadarCli
    out = tmp_path / "slot0.cap"
    with RadarCli(emulated_radar.cli, timeout_s=10, start_timeout_s=10) as cli:
        cli.configure(PROFILES_DIR / "ring_ssm.cfg")
        summary = record(emulated_radar.data, 1.5, out, label="slot 0 data")
    assert summary.frames >= 10 and summary.disconnected is None
    decoded = decode_file(out)
    assert decoded.frames >= summary.frames and decoded.frame_number_gaps == 0
    assert decoded.rejected == 0, f"rejected {decoded.rejected_by_reason}, {decoded.bytes_skipped} bytes skipped"
    assert decoded.tlv_types.get("1") == decoded.frames and decoded.points > 0
    times = [t for t, _ in iter_chunks(out)]
    # each chunk keeps its arrival time: from the first, in order, none after the recording ended (the host's
    # clock, so nothing here depends on how fast the host kept up)
    assert times[0] == 0.0 and times == sorted(times) and times[-1] <= summary.seconds + 0.0005   # it is rounded
