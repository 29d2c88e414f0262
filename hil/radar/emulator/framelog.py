"""When each frame left an emulated module: the record the latency and jitter measurements start from.

Every frame the data port writes is logged with the monotonic time its last byte was written (`last_byte_s`) and
the time it was due (`scheduled_s`: frame start, plus the firmware's processing, plus its time on the wire at the
data baud), so "the last byte of frame k left the emulator at t" is a lookup. Records live in a bounded in-memory
ring per module and, optionally, in a JSON-lines file shared by several modules (one object per line).
"""

from __future__ import annotations

import json
import threading
from collections import deque
from collections.abc import Mapping
from typing import NamedTuple, Protocol

#: Frames each module's ring keeps: 100 s at 30 frames/s, 5 min at 10 (the file keeps everything). A ring of 10 000
#: took 17 minutes to fill at 10 frames/s, and the process grew 1.4 MB a minute all that time.
MAXLEN = 3000


class SentFrame(NamedTuple):
    """One frame as it left the emulator (times are `time.monotonic()` seconds).

    A tuple of numbers, so that the garbage collector stops scanning a long log: its pauses would be frame jitter."""

    slot: int
    frame_number: int
    subframe: int
    frame_start_s: float     # the frame's chirps began: the instant of the scene it shows
    scheduled_s: float       # when its last byte was due on the wire
    last_byte_s: float       # when its last byte was written to the pty
    bytes: int               # bytes written (after any injected fault)
    points: int

    def as_dict(self) -> dict[str, float | int]:
        return self._asdict()


class FrameLog:
    """Bounded in-memory log of one module's frames, mirrored to an optional shared JSON-lines sink."""

    def __init__(self, slot: int, *, maxlen: int = MAXLEN, sink: JsonLinesSink | None = None) -> None:
        self.slot = slot
        self._records: deque[SentFrame] = deque(maxlen=maxlen)
        self._sink = sink
        self._lock = threading.Lock()

    def add(self, record: SentFrame) -> None:
        with self._lock:
            self._records.append(record)
        if self._sink is not None:
            self._sink.write(record.as_dict())

    def records(self, last: int | None = None) -> list[SentFrame]:
        """The logged frames, oldest first (only the `last` ones if given)."""
        with self._lock:
            items = list(self._records)
        return items[-last:] if last else items

    def clear(self) -> None:
        with self._lock:
            self._records.clear()


class LineStream(Protocol):
    """A text file, or a `hil.logfiles.RotatingFile`."""

    def write(self, text: str, /) -> int: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


class JsonLinesSink:
    """A JSON-lines file several modules' logs write to, one flushed line per record (written through: nothing is
    kept here)."""

    def __init__(self, stream: LineStream) -> None:
        self._stream = stream
        self._lock = threading.Lock()

    def write(self, obj: Mapping[str, object]) -> None:
        line = json.dumps(obj, separators=(",", ":"))
        with self._lock:
            self._stream.write(line + "\n")
            self._stream.flush()

    def close(self) -> None:
        with self._lock:
            self._stream.close()
