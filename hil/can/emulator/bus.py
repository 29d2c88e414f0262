"""An emulated CAN bus: frames on the wire at the configured bit rate, arbitration by id, error frames, bus-off.

Nodes attach as `BusPort`s, which are python-can buses (`can.BusABC`): canopen's `Network`, a `can.Notifier` or a
test use them as they would use a `socketcan` channel. One thread plays the wire: while frames wait, the one with
the lowest identifier wins arbitration (a standard id before an extended one with the same base), holds the bus for
its length in bits (stuff bits counted from the frame's real bit stream, CRC-15 included) at the bit rate, then
reaches every other port with the time its last bit left the wire.

Fault taps (`add_tap`) see every frame that wins arbitration and decide its fate: pass it, corrupt it so every
receiver flags a bit error (an error frame, the transmitter's error counter +8, the receivers' +1, and the frame
sent again), drop it, change it (a corruption the CRC misses), deliver others in its place, or deliver it later.
A transmitter whose error counter passes 255 goes bus-off: its queue is dropped and `send` refuses until
`recover()` (a re-initialised controller). Each successful frame takes 1 off its transmitter's counter.
"""

from __future__ import annotations

import heapq
import itertools
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can

BUS_OFF_TEC = 256
ERROR_FRAME_BITS = 20            # 6 flag + up to 6 echoed + 8 delimiter
INTERFRAME_BITS = 3


def _crc15(bits: list[int]) -> int:
    crc = 0
    for bit in bits:
        nxt = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(msg: can.Message) -> int:
    """The frame's length on the wire in bits, stuff bits and interframe space included (classic CAN)."""
    n = 0 if msg.is_remote_frame else len(msg.data)
    dlc = msg.dlc if msg.is_remote_frame else n
    rtr = 1 if msg.is_remote_frame else 0
    if msg.is_extended_id:
        ident = msg.arbitration_id
        head = [0] + _bits(ident >> 18, 11) + [1, 1] + _bits(ident & 0x3FFFF, 18) + [rtr, 0, 0]
    else:
        head = [0] + _bits(msg.arbitration_id, 11) + [rtr, 0, 0]
    stream = head + _bits(dlc, 4)
    for byte in (b"" if msg.is_remote_frame else bytes(msg.data)):
        stream += _bits(byte, 8)
    stream += _bits(_crc15(stream), 15)
    stuffed, run, last = 0, 0, None
    for bit in stream:
        if bit == last:
            run += 1
            if run == 5:
                stuffed += 1
                last, run = 1 - bit, 1
                continue
        else:
            last, run = bit, 1
    return len(stream) + stuffed + 1 + 2 + 7 + INTERFRAME_BITS   # CRC delimiter, ACK slot + delimiter, EOF


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - k)) & 1 for k in range(width)]


@dataclass
class Verdict:
    """What a tap decides for one frame: `error` (a detected bit error: error frame and resend), or the frames to
    deliver in its place (`deliver`; None = the frame itself; [] = lost) after `delay_s`."""

    error: bool = False
    deliver: list[can.Message] | None = None
    delay_s: float = 0.0


Tap = Callable[[can.Message, str], Verdict | None]      # None: pass the frame unchanged


@dataclass
class PortCounters:
    tec: int = 0
    rec: int = 0
    bus_off: bool = False
    sent: int = 0
    errors: int = 0


class BusPort(can.BusABC):
    """One node's connection to an `EmulatedBus`, as a python-can bus."""

    def __init__(self, bus: EmulatedBus, name: str, receive_own_messages: bool = False,
                 receives: bool = True) -> None:
        self._wire = bus
        self.name = name
        self.receives = receives           # False: a node that only sends (nothing piles up unread in its queue)
        self.channel_info = f"emulated CAN {bus.name} port {name}"
        self.receive_own_messages = receive_own_messages
        self._rx: queue.Queue[can.Message] = queue.Queue()
        self._tx: deque[can.Message] = deque()
        self.counters = PortCounters()
        self.error_frames = False          # a recorder's port: error frames arrive as python-can error messages
        self._closed = False
        super().__init__(channel=f"{bus.name}:{name}")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._closed:
            raise can.CanOperationError(f"{self.channel_info}: port closed")
        if self.counters.bus_off:
            raise can.CanOperationError(f"{self.channel_info}: bus-off (transmit error counter passed 255)")
        self._wire._queue(self, msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            return self._rx.get(timeout=timeout) if timeout != 0 else self._rx.get_nowait(), False
        except queue.Empty:
            return None, False

    def recover(self) -> None:
        """Re-initialise the controller after bus-off (error counters cleared)."""
        with self._wire._cond:
            self.counters.tec = self.counters.rec = 0
            self.counters.bus_off = False

    @property
    def state(self) -> can.BusState:
        return can.BusState.ERROR if self.counters.bus_off else can.BusState.ACTIVE

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        raise NotImplementedError("the emulated controller's state follows its error counters; it cannot be set")

    def shutdown(self) -> None:
        if not self._closed:
            self._closed = True
            self._wire._detach(self)
        super().shutdown()


class EmulatedBus:
    """The wire between the emulated nodes."""

    def __init__(self, bitrate: int = 500_000, name: str = "emulated") -> None:
        self.bitrate = bitrate
        self.name = name
        self._ports: list[BusPort] = []
        self._taps: list[Tap] = []
        self._cond = threading.Condition()
        self._late: list[tuple[float, int, can.Message, BusPort]] = []
        self._seq = itertools.count()
        self._order = itertools.count()
        self._arrival: dict[int, int] = {}
        self._stop = False
        self.busy_s = 0.0              # time the wire carried frames (bus load = busy / elapsed)
        self.started_s = time.monotonic()
        self.frames = 0
        self.error_frames = 0
        self.on_wire: can.Message | None = None   # the frame being sent right now (None: the bus is idle)
        self._thread = threading.Thread(target=self._run, name=f"can-bus-{name}", daemon=True)
        self._thread.start()

    def attach(self, name: str, receive_own_messages: bool = False, *, receives: bool = True) -> BusPort:
        """A node's port; with `receives=False` one that only sends (frames on the wire are not queued for it)."""
        port = BusPort(self, name, receive_own_messages, receives)
        with self._cond:
            self._ports.append(port)
        return port

    def add_tap(self, tap: Tap) -> Tap:
        with self._cond:
            self._taps.append(tap)
        return tap

    @property
    def taps(self) -> tuple[Tap, ...]:
        with self._cond:
            return tuple(self._taps)

    def remove_tap(self, tap: Tap) -> None:
        with self._cond:
            if tap in self._taps:
                self._taps.remove(tap)

    def load(self) -> float:
        """Fraction of the time since the bus started that the wire was busy."""
        return self.busy_s / max(1e-9, time.monotonic() - self.started_s)

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)

    def _queue(self, port: BusPort, msg: can.Message) -> None:
        with self._cond:
            self._arrival[id(msg)] = next(self._order)
            port._tx.append(msg)
            self._cond.notify_all()

    def _detach(self, port: BusPort) -> None:
        with self._cond:
            if port in self._ports:
                self._ports.remove(port)
            port._tx.clear()

    # ---- the wire ------------------------------------------------------------------------------------------------

    def _run(self) -> None:
        wire_time = time.monotonic()
        while True:
            with self._cond:
                while not self._stop:
                    now = time.monotonic()
                    if self._late and self._late[0][0] <= now:
                        break
                    if any(p._tx for p in self._ports if not p.counters.bus_off):
                        break
                    wait = (self._late[0][0] - now) if self._late else None
                    self._cond.wait(wait)
                if self._stop:
                    return
                now = time.monotonic()
                while self._late and self._late[0][0] <= now:
                    _, _, msg, source = heapq.heappop(self._late)
                    self._deliver(msg, source, now)
                ready = [p for p in self._ports if p._tx and not p.counters.bus_off]
                if not ready:
                    continue
                port = min(ready, key=lambda p: (_priority(p._tx[0]), self._arrival.get(id(p._tx[0]), 0)))
                msg = port._tx[0]
                taps = list(self._taps)
                self.on_wire = msg
            bits = frame_bits(msg)
            wire_time = max(wire_time, time.monotonic()) + bits / self.bitrate
            self._sleep_until(wire_time)
            verdict = None
            for tap in taps:
                verdict = tap(msg, port.name)
                if verdict is not None:
                    break
            with self._cond:
                self.on_wire = None
                self.busy_s += bits / self.bitrate
                if verdict is not None and verdict.error:
                    self._error_frame(port)
                    wire_time += ERROR_FRAME_BITS / self.bitrate
                    self.busy_s += ERROR_FRAME_BITS / self.bitrate
                    continue
                if port._tx and port._tx[0] is msg:
                    port._tx.popleft()
                self._arrival.pop(id(msg), None)
                port.counters.tec = max(0, port.counters.tec - 1)
                port.counters.sent += 1
                self.frames += 1
                end = time.monotonic()
                out = [msg] if verdict is None or verdict.deliver is None else verdict.deliver
                delay = 0.0 if verdict is None else verdict.delay_s
                for m in out:
                    if delay > 0:
                        heapq.heappush(self._late, (end + delay, next(self._seq), m, port))
                    else:
                        self._deliver(m, port, end)
                self._cond.notify_all()

    def _error_frame(self, port: BusPort) -> None:
        self.error_frames += 1
        port.counters.errors += 1
        port.counters.tec += 8
        for other in self._ports:
            if other is not port:
                other.counters.rec = min(255, other.counters.rec + 1)
                if other.error_frames and other.receives:
                    other._rx.put(can.Message(timestamp=time.monotonic(), is_error_frame=True, arbitration_id=0,
                                              is_extended_id=False, channel=self.name, data=bytes(8)))
        if port.counters.tec >= BUS_OFF_TEC:
            port.counters.bus_off = True
            for m in port._tx:
                self._arrival.pop(id(m), None)
            port._tx.clear()

    def _deliver(self, msg: can.Message, source: BusPort, at_s: float) -> None:
        stamped = can.Message(timestamp=at_s, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                              is_remote_frame=msg.is_remote_frame, dlc=msg.dlc, data=bytes(msg.data),
                              channel=self.name)
        for p in self._ports:
            if p.receives and (p is not source or p.receive_own_messages):
                p._rx.put(stamped)

    @staticmethod
    def _sleep_until(t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def _priority(msg: can.Message) -> tuple[int, int]:
    if msg.is_extended_id:
        return (msg.arbitration_id >> 18, 1 + (msg.arbitration_id & 0x3FFFF))
    return (msg.arbitration_id, 0)
