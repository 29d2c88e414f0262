"""Captures of a radar data port: a recording format with arrival times, and decoding of recordings and raw dumps.

Recording format (little-endian; one file per port):

    magic      8 bytes   89 48 49 4C 43 41 50 0A   ("\\x89HILCAP\\n": never the start of a raw dump of frames)
    header_len u32       length of the header that follows
    header     JSON      UTF-8 object: {"format": 1, "port": "...", "baud": 921600, "started_utc": "...Z",
                                        "started_monotonic": <time.monotonic() at the start>}
    chunks     repeated  u64 t_ns (arrival of the chunk's last byte, ns after started_monotonic), u32 n, n bytes

A chunk is what one read of the port returned, so a replay reproduces the stream's timing and chunking. A recording
cut short (the recorder was killed) is read up to its last whole chunk, and the bytes of a partial last chunk are
kept too; `CaptureReader.truncated` says so. A raw dump (`cat /dev/ttyUSB1 > dump.bin`) has no times; `decode_file`
tells the two apart by the magic, and the data-port format (FORMATS) by the frames it finds first (`sniff_format`).
This module knows files; ports are `FrameReader`'s.
"""

from __future__ import annotations

import datetime as dt
import json
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import serial

from hil.errors import DeviceDisconnected, InputError
from hil.radar.frames import FrameDecoder, StreamDecoder
from hil.radar.port import DATA_BAUD, open_serial, port_label
from hil.radar.pplcount import PeopleCountingDecoder
from hil.radar.reader import READ_TIMEOUT_S, FrameReader
from hil.radar.tracking3d import Tracking3dDecoder

MAGIC = b"\x89HILCAP\n"
FORMAT_VERSION = 1
_LEN = struct.Struct("<I")
_CHUNK = struct.Struct("<QI")
_MAX_HEADER_BYTES = 1 << 16
_RAW_BLOCK_BYTES = 1 << 16


class CaptureWriter:
    """Writes a recording: the header now, then `write(t, data)` per chunk (t: monotonic arrival time)."""

    def __init__(self, path: str | Path, *, port: str, baud: int, started_monotonic: float | None = None) -> None:
        self.path = Path(path)
        self.started_monotonic = time.monotonic() if started_monotonic is None else started_monotonic
        header = {"format": FORMAT_VERSION, "port": port, "baud": baud,
                  "started_utc": dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace(
                      "+00:00", "Z"),
                  "started_monotonic": self.started_monotonic}
        blob = json.dumps(header).encode()
        try:
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as err:
            raise InputError(f"cannot write: {err.strerror}", path=str(self.path)) from None
        self._file.write(MAGIC + _LEN.pack(len(blob)) + blob)
        self._file.flush()
        self._lock = threading.Lock()
        self.chunks = 0
        self.bytes = 0

    def write(self, t: float, data: bytes) -> None:
        """Append one chunk that arrived (its last byte) at monotonic time `t`; flushed, so a kill loses nothing."""
        t_ns = max(0, round((t - self.started_monotonic) * 1e9))
        with self._lock:
            self._file.write(_CHUNK.pack(t_ns, len(data)) + data)
            self._file.flush()
            self.chunks += 1
            self.bytes += len(data)

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CaptureReader:
    """Reads a recording: `header` at once, `chunks()` lazily; errors name the file and the rule broken."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.truncated = False
        try:
            self._file: BinaryIO = open(self.path, "rb")
        except OSError as err:
            raise InputError(f"cannot read: {err.strerror}", path=str(self.path)) from None
        head = self._file.read(len(MAGIC) + _LEN.size)
        if head[:len(MAGIC)] != MAGIC:
            self._file.close()
            raise InputError("not a recording (no \\x89HILCAP magic): decode it as a raw dump", path=str(self.path))
        if len(head) < len(MAGIC) + _LEN.size:
            raise self._bad("ends inside the header")
        (n,) = _LEN.unpack_from(head, len(MAGIC))
        if n > _MAX_HEADER_BYTES:
            raise self._bad(f"header length {n} is over {_MAX_HEADER_BYTES} bytes")
        blob = self._file.read(n)
        try:
            header = json.loads(blob.decode("utf-8")) if len(blob) == n else None
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise self._bad(f"header is not JSON ({err})") from None
        if not isinstance(header, dict):
            raise self._bad("ends inside the header" if len(blob) < n else "header is not a JSON object")
        if header.get("format") != FORMAT_VERSION:
            raise self._bad(f"format {header.get('format')!r} (this suite reads format {FORMAT_VERSION})")
        baud = header.get("baud")
        if not isinstance(baud, int) or baud <= 0:
            raise self._bad(f"header baud {baud!r} is not a positive integer")
        self.header: dict[str, Any] = header
        self.port: str = str(header.get("port", "?"))
        self.baud: int = baud

    def _bad(self, rule: str) -> InputError:
        self._file.close()
        return InputError(f"broken recording: {rule}", path=str(self.path))

    def chunks(self) -> Iterator[tuple[float, bytes]]:
        """(seconds after the recording started, data) of every chunk, in order."""
        with self._file as f:   # closed at the end, or when the caller stops early
            while True:
                head = f.read(_CHUNK.size)
                if not head:
                    break
                if len(head) < _CHUNK.size:
                    self.truncated = True
                    break
                t_ns, n = _CHUNK.unpack(head)
                data = f.read(n)
                if len(data) < n:
                    self.truncated = True
                if data:
                    yield t_ns / 1e9, data
                if len(data) < n:
                    break

    def close(self) -> None:
        self._file.close()


def is_recording(path: str | Path) -> bool:
    """Whether `path` starts with the recording magic (else: a raw dump)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", path=str(path)) from None


def iter_chunks(path: str | Path) -> Iterator[tuple[float, bytes]]:
    """(seconds after the first chunk, data) of each chunk of a recording; for `hil emulate radar --replay`."""
    first: float | None = None
    for t, data in CaptureReader(path).chunks():
        if first is None:
            first = t
        yield t - first, data


@dataclass
class RecordSummary:
    path: str
    port: str
    baud: int
    seconds: float
    chunks: int
    bytes: int
    frames: int
    disconnected: str | None = None   # the disconnect that ended the recording early, if one did

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


#: How often `record` reports its progress (elapsed seconds, bytes and frames so far) to its `progress` callback.
PROGRESS_EVERY_S = 2.0
FRAMES_POLL_S = 0.05            # how often a recording checks its frame count
#: How long a recording that is due to end waits for the frame the port is sending to complete (one frame's bytes
#: take ~5 ms at 921600 baud), so that its file ends on a frame boundary rather than inside a frame.
FRAME_END_WAIT_S = 1.0


def record(port: str | serial.SerialBase, seconds: float, out: str | Path, *, baud: int = DATA_BAUD,
           label: str = "radar data", frames: int | None = None,
           progress: Callable[[float, int, int], None] | None = None) -> RecordSummary:
    """Record the data port `port` (a path, a pyserial URL or an open port) for `seconds` into `out`, or until
    `frames` frames came if that is sooner, then to the end of the frame under way (at most `FRAME_END_WAIT_S`), so
    that the file does not end inside a frame; frames are decoded on the way, to count them. A disconnect ends the
    recording early: what came before it stays in the file and the summary says so. `progress(elapsed_s, bytes,
    frames)` is called every `PROGRESS_EVERY_S` meanwhile."""
    owns = isinstance(port, str)
    if isinstance(port, str):
        ser = open_serial(port, baud, timeout_s=READ_TIMEOUT_S, name=port_label(label, port))
        name = port
    else:
        ser = port
        name = str(ser.name or ser.port or "?")
    try:
        with CaptureWriter(out, port=name, baud=baud) as writer:
            reader = FrameReader(ser, label=label, on_frame=_discard, on_chunk=writer.write)
            started = time.monotonic()
            reader.start()
            try:
                deadline, said = started + seconds, started
                while not reader.wait(min(FRAMES_POLL_S, max(0.0, deadline - time.monotonic()))):
                    now = time.monotonic()
                    if now >= deadline or (frames is not None and reader.counters.frames >= frames):
                        break
                    if progress is not None and now - said >= PROGRESS_EVERY_S:
                        said = now
                        progress(now - started, writer.bytes, reader.counters.frames)
            finally:
                reader.stop_at_frame_end(FRAME_END_WAIT_S)
            elapsed = time.monotonic() - started
    finally:
        if owns:
            ser.close()
    if isinstance(reader.error, OSError):   # the file could not take a chunk
        raise InputError(f"cannot write: {reader.error}", path=str(out))
    if reader.error is not None and not isinstance(reader.error, DeviceDisconnected):
        raise reader.error
    return RecordSummary(str(out), name, baud, round(elapsed, 3), writer.chunks, writer.bytes,
                         reader.counters.frames, str(reader.error) if reader.error else None)


def _discard(frame: object) -> None:
    """Frames are only counted while recording."""


@dataclass
class DecodeSummary:
    """What decoding a capture found. Counts cover accepted frames only."""

    path: str
    kind: str                   # "recording" or "raw"
    format: str                 # one of FORMATS
    frames: int = 0
    points: int = 0
    rejected: int = 0
    bytes: int = 0
    bytes_skipped: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    tlv_types: dict[str, int] = field(default_factory=dict)   # TLV type -> accepted frames carrying it
    first_frame: int | None = None
    last_frame: int | None = None
    frame_number_gaps: int = 0  # frames missing from the frame-number sequence between accepted ones
    port: str | None = None
    baud: int | None = None
    duration_s: float | None = None
    chunks: int | None = None
    truncated: bool = False
    sniffed: bool = False       # the format was read from the stream, not given

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


#: The data-port formats: the SDK 3.x out-of-box demo, the 3D People Counting lab (4.x header with checksum), the
#: 3D People Tracking demo (SDK 3.5 header, tracking TLVs). Their decoders refuse each other's frames, but for a
#: frame with no TLV, which fits both 40-byte formats.
FORMATS = ("sdk3", "pplcount", "tracking3d")
_DECODERS: dict[str, Callable[..., StreamDecoder]] = {
    "sdk3": FrameDecoder, "pplcount": PeopleCountingDecoder, "tracking3d": Tracking3dDecoder}
#: How much of a capture `sniff_format` reads: many frames of any format.
SNIFF_BYTES = 1 << 18


def sniff_format(path: str | Path) -> str:
    """The format of a capture: the one whose decoder accepts the most frames in its first `SNIFF_BYTES` (a tie,
    such as frames with no TLV at all, goes to the first in FORMATS). An `InputError` when none accepts any."""
    prefix = _prefix(path, SNIFF_BYTES)
    accepted = {}
    for name, make in _DECODERS.items():
        decoder = make(name=str(path))
        accepted[name] = len(decoder.feed(prefix, 0.0) + decoder.finish())
    best = max(FORMATS, key=lambda name: accepted[name])
    if not accepted[best]:
        what = (f"no intact frame of {', '.join(FORMATS)} in its first {len(prefix)} bytes" if prefix
                else "the recording holds no data-port bytes" if is_recording(path) else "the file is empty")
        raise InputError(f"not a radar data-port capture: {what} (give --format to force one)", path=str(path))
    return best


def _prefix(path: str | Path, size: int) -> bytes:
    """The first `size` bytes of the stream in a recording or a raw dump."""
    chunks = (data for _, data in CaptureReader(path).chunks()) if is_recording(path) else _raw_blocks(path)
    out = bytearray()
    for data in chunks:
        out += data
        if len(out) >= size:
            break
    return bytes(out[:size])


def decode_file(path: str | Path, *, format: str | None = None,
                on_frame: Callable[[Any], None] | None = None) -> DecodeSummary:
    """Decode a recording or a raw dump of a data port. `format` is one of FORMATS, or None: `sniff_format` picks it.
    `on_frame` sees every accepted frame in order, its `arrival_time` in seconds after the recording started (None
    in a raw dump, which has no times)."""
    sniffed = format is None
    name = sniff_format(path) if format is None else format
    decoder = _decoder(name, str(path))
    summary = DecodeSummary(str(path), "recording" if is_recording(path) else "raw", name, sniffed=sniffed)
    raw = summary.kind == "raw"
    previous: int | None = None

    def take(frames: list) -> None:
        nonlocal previous
        for frame in frames:
            points = frame.points
            summary.points += 0 if points is None else len(points)
            number = frame.frame_number
            if previous is not None and number > previous + 1:
                summary.frame_number_gaps += number - previous - 1
            if summary.first_frame is None:
                summary.first_frame = number
            summary.last_frame = previous = number
            if on_frame is not None:
                if raw:
                    frame.arrival_time = None
                on_frame(frame)

    if summary.kind == "recording":
        capture = CaptureReader(path)
        summary.port, summary.baud, summary.chunks = capture.port, capture.baud, 0
        last_t: float | None = None
        first_t: float | None = None
        for t, data in capture.chunks():
            if last_t is not None and t - last_t > READ_TIMEOUT_S:
                take(decoder.idle())   # the reader would have seen the line idle here
            take(decoder.feed(data, t))
            first_t = t if first_t is None else first_t
            last_t = t
            summary.chunks += 1
        summary.duration_s = round(last_t - first_t, 6) if last_t is not None and first_t is not None else 0.0
        summary.truncated = capture.truncated
    else:
        for block in _raw_blocks(path):
            take(decoder.feed(block, 0.0))
    take(decoder.finish())
    c = decoder.counters
    summary.frames, summary.bytes, summary.bytes_skipped = c.frames, c.bytes, c.bytes_skipped
    summary.rejected, summary.rejected_by_reason = c.rejected_total, dict(sorted(c.rejected.items()))
    summary.tlv_types = {str(t): n for t, n in sorted(c.tlv_types.items())}
    return summary


def _raw_blocks(path: str | Path) -> Iterator[bytes]:
    """A raw dump in blocks; a read error is the file's (an error of what takes the blocks is not)."""
    try:
        f = open(path, "rb")
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", path=str(path)) from None
    with f:
        while True:
            try:
                block = f.read(_RAW_BLOCK_BYTES)
            except OSError as err:
                raise InputError(f"cannot read: {err.strerror}", path=str(path)) from None
            if not block:
                return
            yield block


def _decoder(format: str, path: str) -> StreamDecoder:
    make = _DECODERS.get(format)
    if make is None:
        raise InputError(f"unknown format {format!r}: {', '.join(FORMATS)}")
    return make(name=path)
