"""Reader of one radar's data port: a thread that turns the bytes the port gives into frames as they complete.

The thread blocks on the port with a short timeout, takes every chunk the port has (`in_waiting`), feeds the decoder
and hands each frame to a callback and/or a queue the moment its last byte arrives (no polling with sleeps). A read
that times out tells the decoder the line is idle; while the decoder holds a complete frame for its ambiguous tail,
the read waits only `LINE_IDLE_S`, so such a frame is late by at most that. A disconnect (the port's far end went away: `OSError` /
`SerialException`) ends the thread and is reported through `on_disconnect`, the `disconnected` event and `error`;
it is never swallowed. The reader knows ports and threads, not what is at the far end.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import serial

from hil.errors import DeviceDisconnected, DeviceTimeout
from hil.radar.frames import DecoderCounters, FrameDecoder, StreamDecoder
from hil.radar.port import DATA_BAUD, PORT_ERRORS, open_serial, port_label

#: How long one blocking read waits for the next bytes.
READ_TIMEOUT_S = 0.01
#: Silence that tells a frame held for its ambiguous tail is complete: a UART sends a frame back to back and a USB
#: bridge hands it over every 1 ms frame, so 3 ms without a byte means nothing of the next frame is under way.
LINE_IDLE_S = 0.003
ACK_PING = b"\xff" * 16   # what `configDataPort <baud> 1` sends on the data port after the switch
_END = object()            # put on the reader's own queue after the last frame when the thread ends on an error


class FrameReader:
    """One per radar data port. Start it (or use it as a context manager), then take frames from `get`, from the
    queue you gave, or in your `on_frame` callback (called on the reader's thread: keep it short).

    `port` is a device path or pyserial URL (opened here, closed on `stop`) or an open pyserial port (left open).
    `decoder` defaults to an SDK 3.x `FrameDecoder`; a `PeopleCountingDecoder` works the same. `on_chunk(t, data)`
    sees every chunk as it arrives (a capture writer, say). An exception from a callback ends the thread and is
    kept in `error`, as a disconnect is.
    """

    def __init__(self, port: str | serial.SerialBase, *, label: str = "radar data", baud: int = DATA_BAUD,
                 decoder: StreamDecoder | None = None, on_frame: Callable[[Any], None] | None = None,
                 frames: queue.Queue | None = None, on_chunk: Callable[[float, bytes], None] | None = None,
                 on_disconnect: Callable[[DeviceDisconnected], None] | None = None) -> None:
        self.name = port_label(label, port)
        self._owns_port = isinstance(port, str)
        self.port = open_serial(port, baud, timeout_s=READ_TIMEOUT_S, name=self.name) if isinstance(port, str) else port
        if not self._owns_port:
            self.port.timeout = READ_TIMEOUT_S
        self.decoder = decoder if decoder is not None else FrameDecoder(name=self.name)
        self._on_frame = on_frame
        self._on_chunk = on_chunk
        self._on_disconnect = on_disconnect
        self._own_queue = frames is None and on_frame is None
        self.frames: queue.Queue | None = queue.Queue() if self._own_queue else frames
        self.disconnected = threading.Event()
        self.error: BaseException | None = None
        self.chunks = 0
        self.last_arrival: float | None = None   # monotonic time of the last byte received
        self._stop = threading.Event()
        self._at_frame_end = threading.Event()
        self._ping: threading.Event | None = None
        self._ping_tail = b""
        self._thread = threading.Thread(target=self._run, name=f"reader {self.name}", daemon=True)

    @property
    def counters(self) -> DecoderCounters:
        """The decoder's counters: frames, bytes, bytes skipped, rejections by reason, TLV types."""
        return self.decoder.counters

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def start(self) -> FrameReader:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the thread and close a port this reader opened; idempotent."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            cancel = getattr(self.port, "cancel_read", None)
            if cancel is not None:
                try:
                    cancel()
                except PORT_ERRORS:
                    pass
            self._thread.join(timeout_s)
        if self._owns_port:
            self.port.close()

    def stop_at_frame_end(self, timeout_s: float) -> bool:
        """Stop once no frame is under way (the decoder holds no byte), waiting at most `timeout_s` for the one that
        is, then as `stop`: what `on_chunk` saw then ends on a frame boundary, not inside the frame the port was
        sending. True if it did; False if the stream gave no boundary in time (a frame then stays cut short)."""
        self._at_frame_end.set()
        ended = self.wait(timeout_s)
        self.stop()
        return ended

    def __enter__(self) -> FrameReader:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def get(self, timeout_s: float = 2.0) -> Any:
        """The next frame from the reader's own queue (when neither `frames` nor `on_frame` was given).
        Raises `DeviceDisconnected` once the port is gone and every frame before it was taken, `DeviceTimeout`
        when no frame comes in `timeout_s`."""
        frames = self.frames
        if not self._own_queue or frames is None:
            raise RuntimeError("frames go to the queue or callback given to the reader")
        try:
            item = frames.get(timeout=timeout_s)
        except queue.Empty:
            c = self.counters
            raise DeviceTimeout(f"no frame in {timeout_s:.1f} s ({c.frames} frames, {c.bytes} bytes so far, "
                                f"{c.bytes_skipped} skipped, rejected {c.rejected or 'none'})", where=self.name) from None
        if item is _END:
            frames.put(_END)   # for the next caller too
            if self.error is None:   # `_run` queues _END only once it has set `error`
                raise RuntimeError(f"{self.name}: the reader ended without an error")
            raise self.error
        return item

    def iter_frames(self, timeout_s: float = 2.0) -> Iterator[Any]:
        """Frames as they come, until the port goes away (then the iterator ends) or none comes in `timeout_s`."""
        while True:
            try:
                yield self.get(timeout_s)
            except DeviceDisconnected:
                return

    def set_baud(self, baud: int) -> threading.Event:
        """Switch the host side of the data port to `baud`; returns an event set when the firmware's 16 x 0xFF ack
        ping arrives after the switch (send `configDataPort` after calling this)."""
        ping = threading.Event()
        self._ping_tail = b""
        self._ping = ping
        try:
            self.port.baudrate = baud
        except PORT_ERRORS as err:
            raise DeviceDisconnected(f"cannot change the baud: {err}", where=self.name) from None
        return ping

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until the thread ends (a disconnect, a failed callback, `stop`); True if it has."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def check(self) -> None:
        """Raise what ended the thread, if anything did."""
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        port, decoder = self.port, self.decoder
        try:
            while not self._stop.is_set():
                if self._at_frame_end.is_set() and decoder.pending_bytes == 0:
                    return
                timeout = LINE_IDLE_S if decoder.holding else READ_TIMEOUT_S
                try:
                    if port.timeout != timeout:
                        port.timeout = timeout
                    data = port.read(port.in_waiting or 1)
                except PORT_ERRORS as err:   # SerialException included: the far end went away
                    if self._stop.is_set():
                        return
                    self._disconnect(err)
                    return
                if data:
                    t = time.monotonic()
                    self.last_arrival = t
                    self.chunks += 1
                    if self._on_chunk is not None:
                        self._on_chunk(t, data)
                    ping = self._ping
                    if ping is not None:
                        self._watch_ping(ping, data)
                    frames = decoder.feed(data, t)
                else:
                    frames = decoder.idle()
                for frame in frames:
                    self._deliver(frame)
        except Exception as err:   # a callback failed: end the thread, keep the error for the caller
            self.error = err
        finally:
            if self._own_queue and self.error is not None and self.frames is not None:
                self.frames.put(_END)

    def _deliver(self, frame: Any) -> None:
        if self._on_frame is not None:
            self._on_frame(frame)
        if self.frames is not None:
            self.frames.put(frame)

    def _watch_ping(self, ping: threading.Event, data: bytes) -> None:
        seen = self._ping_tail + data
        if ACK_PING in seen:
            ping.set()
            self._ping = None
        else:
            self._ping_tail = seen[-(len(ACK_PING) - 1):]

    def _disconnect(self, err: BaseException) -> None:
        for frame in self.decoder.finish():
            self._deliver(frame)
        c = self.counters
        self.error = DeviceDisconnected(f"the port went away ({err}) after {c.frames} frames, {c.bytes} bytes",
                                        where=self.name)
        self.disconnected.set()
        if self._on_disconnect is not None:
            self._on_disconnect(self.error)
