"""The running safety path: the radars' data ports and the robot link wired to the supervisor in one thread.

The thread is a reactor. It waits in one `poll()` on every data port handed to `attach_port` (an open pyserial port
with a file descriptor: a tty, a pty), on a wake-up pipe for frames that come from elsewhere (`sink(slot)`, e.g. the
`on_frame` of a `FrameReader` on a port without a descriptor, such as an `rfc2217://` URL), and at most until the
supervisor's next deadline. Bytes are read and decoded on this thread, and each frame is decided the moment its
last byte is read: no reader threads contend with it for the interpreter lock, and no queue lies between a frame
and its decision. On every wake it takes the link's latest robot state (`RobotLink.state()` never blocks), hands the
supervisor what happened, and pushes the decision's commands to the link (whose methods write to its child process
and return at once). Nothing on this thread writes to disk: decisions go to a `DecisionLog`, whose own thread
serialises them.

Instrumented: for every frame, the time from its `arrival_time` (its last byte) to the moment its decision's commands
were handed to the link is kept (`latencies_s()`). T_r does not rest on that figure: a frame handed over later than
the supervisor's deadline is an overrun (`Supervisor.on_overrun`), which stops the arm, and a path that stops
deciding is stopped by the controller's watchdog (see `hil.safety.supervisor`) and, on CAN, by the module's SCT
(each kick's `valid_until` also bounds the demand stream: `SafetyChannel.vouch`). `stall(seconds)` makes the thread
stop deciding for a while, as a starved host does, to show that. `realtime` (a `hil.realtime.ThreadPolicy`) is
applied to the thread when it starts. With `collect_garbage`, the caller has turned the interpreter's automatic
garbage collection off (`gc.disable()`) and the path runs the young generations itself, on its own thread
(`YoungCollector`): a collection runs on whichever thread allocates, and one on a normal-priority thread
that the kernel then preempts holds the interpreter lock all that time (142 ms seen). The path knows nothing of
emulators: the same code runs against the bench.
"""

from __future__ import annotations

import gc
import math
import os
import queue
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hil.errors import ConfigurationError, DeviceDisconnected, HilError
from hil.radar.frames import DecoderCounters, Frame, FrameDecoder
from hil.radar.port import PORT_ERRORS
from hil.radar.reader import LINE_IDLE_S
from hil.realtime import ThreadPolicy
from hil.safety.assessment import RobotStateLike
from hil.safety.commands import CommandKind, Decision
from hil.safety.decisions import DecisionLog
from hil.safety.supervisor import Supervisor

#: With `collect_garbage`: the young generations are collected once this many objects are pending, or this long
#: after the last collection, right after the frame or tick then being decided has been handed over (off that
#: frame's deadline). A pause grows with the objects in the young generations (about 40 ns each).
GC_PENDING_OBJECTS = 2000
GC_INTERVAL_S = 0.2
#: How many of the latest entries the path keeps of its collections, survived errors and mode changes: the path
#: runs for hours, and what it remembers must not grow with that (the decision log holds the whole history).
HISTORY = 1000
_STOP = object()
_STALL = object()
_RESET = object()
_HANGUP = select.POLLHUP | select.POLLERR | select.POLLNVAL


class Link(Protocol):
    """What the path needs of `hil.robot.link.RobotLink`: non-blocking state and commands."""

    def state(self) -> RobotStateLike | None: ...
    def set_speed_fraction(self, fraction: float) -> None: ...
    def protective_stop(self) -> None: ...
    def unlock_protective_stop(self) -> None: ...
    def set_watchdog(self, min_frequency_hz: float) -> None: ...
    def kick_watchdog(self, valid_until: float | None = None) -> None: ...


class SafetyIo(Protocol):
    """What the path needs of `hil.can.host.SafetyChannel`: a demanded state, a reset request and how long the
    demand holds (each watchdog kick's `valid_until`), never blocking."""

    def demand(self, state: str) -> None: ...
    def request_reset(self) -> None: ...
    def vouch(self, valid_until: float | None) -> None: ...


@dataclass
class _Port:
    """A data port the path's thread reads itself."""

    slot: int
    port: Any                          # an open pyserial port with a file descriptor
    decoder: FrameDecoder
    name: str
    last_data: float = 0.0             # monotonic time of its last bytes
    error: DeviceDisconnected | None = None


class YoungCollector:
    """Collects the young generations (0 and 1) when `GC_PENDING_OBJECTS` are pending or `GC_INTERVAL_S` has passed,
    with the interpreter's automatic collection off; survivors go to the oldest generation, which it never collects.

    The time matters as much as the count: the count is allocations less deallocations, so a ring that replaces its
    oldest entries (frozen or old) by new ones keeps it near 0 while every new entry stays young. Collected by count
    alone, a ring-filled process let its young generations grow to all the rings held and paid for them in one
    pause (10.5 ms of CPU in a soak); collected every 0.2 s, a pause covers what 0.2 s allocated."""

    def __init__(self, pending: int = GC_PENDING_OBJECTS, interval_s: float = GC_INTERVAL_S) -> None:
        self.pending = pending
        self.interval_s = interval_s
        self._due_at = -math.inf
        self.pauses_s: deque[float] = deque(maxlen=HISTORY)   # the collections run, how long each took

    def collect_if_due(self, now: float) -> bool:
        """Collect if due at monotonic time `now`; True if it did."""
        if gc.get_count()[0] < self.pending and now < self._due_at:
            return False
        started = time.perf_counter()
        gc.collect(1)
        self.pauses_s.append(time.perf_counter() - started)
        self._due_at = now + self.interval_s
        return True


class SafetyPath:
    """Runs `supervisor` on a thread of its own; `attach_port` the data ports (or feed frames through `sink`),
    then `start()`."""

    def __init__(self, supervisor: Supervisor, link: Link, *, safety_io: SafetyIo | None = None,
                 log: DecisionLog | None = None, max_latencies: int = 1 << 16, realtime: ThreadPolicy | None = None,
                 collect_garbage: bool = False) -> None:
        if supervisor.config.stop.can and safety_io is None:
            raise ConfigurationError(f"[stop] channel = {supervisor.config.stop.channel!r} needs the CAN safety "
                                     "channel (the rig's [can] section), and the path was given none")
        self.supervisor = supervisor
        self.link = link
        self.safety_io = safety_io
        self.log = log
        self.realtime = realtime
        self.realtime_applied: str | None = None          # what the thread got, once it runs
        self.collector = YoungCollector() if collect_garbage else None
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._ports: dict[int, _Port] = {}
        self._counters: dict[int, Callable[[], DecoderCounters]] = {}
        self._rejected_seen: dict[int, int] = {}
        self._latency = np.zeros(max_latencies)
        self._latency_count = 0
        self.decisions = 0
        self.errors: deque[BaseException] = deque(maxlen=HISTORY)   # link errors and lost ports it survived
        self.error: BaseException | None = None           # what ended the thread, if anything did
        self.mode_changes: deque[tuple[float, str, str]] = deque(maxlen=HISTORY)      # (t, mode, reason)
        self._last_state_at: float | None = None
        self._thread = threading.Thread(target=self._run, name="safety path", daemon=True)

    # wiring ------------------------------------------------------------------------------------------------------

    def attach_port(self, slot: int, port: Any, *, decoder: FrameDecoder | None = None,
                    label: str | None = None) -> FrameDecoder:
        """Read slot `slot`'s open data port on the path's thread (before `start`); returns its decoder, whose
        counters are the port's (give the previous path's `decoder` to keep them across a restart)."""
        if self._thread.is_alive():
            raise RuntimeError("attach the data ports before the path starts")
        port.fileno()                                      # a port without a descriptor needs a FrameReader
        port.timeout = 0                                   # read what is there, never wait on this thread
        name = label or f"slot {slot} data"
        decoder = decoder if decoder is not None else FrameDecoder(name=name)
        self._ports[slot] = _Port(slot, port, decoder, name)
        self.watch_counters(slot, lambda: decoder.counters)
        return decoder

    def sink(self, slot: int) -> Callable[[Frame], None]:
        """The `on_frame` callback for slot `slot`'s reader: enqueues the frame, wakes the path, returns at once."""
        put, wake = self._events.put, self._wake

        def deliver(frame: Frame) -> None:
            put((slot, frame))
            wake()
        return deliver

    def watch_counters(self, slot: int, counters: Callable[[], DecoderCounters]) -> None:
        """Let the path read slot `slot`'s decoder counters (rejections) on every wake. Callable while the path
        runs: the table is replaced, never changed in place, so the path's thread iterates a whole one."""
        self._counters = {**self._counters, slot: counters}

    def attach_reader(self, slot: int, reader: Any) -> None:
        """Watch a `FrameReader`'s decoder counters (build the reader with `on_frame=path.sink(slot)`)."""
        self.watch_counters(slot, lambda: reader.counters)

    def counters(self, slot: int) -> DecoderCounters:
        """Slot `slot`'s decoder counters (an attached port's, or a watched reader's)."""
        return self._counters[slot]()

    def stall(self, seconds: float) -> None:
        """Make the thread stop deciding for `seconds` (bytes and frames wait meanwhile), as a starved host does."""
        self._events.put((_STALL, float(seconds)))
        self._wake()

    def request_reset(self, source: str = "reset") -> None:
        """An operator's reset action (the rig's reset input, a command), decided on the path's thread: the restart
        interlock clears the persons it holds (`Supervisor.on_reset`)."""
        self._events.put((_RESET, source))
        self._wake()

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"\0")
        except BlockingIOError:                            # the pipe is full of wake-ups already
            pass

    # running -----------------------------------------------------------------------------------------------------

    def start(self) -> SafetyPath:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread (the watchdog then stops the arm unless someone else kicks it) and close the log; the
        attached ports stay open (they are the caller's)."""
        if self._thread.is_alive():
            self._events.put(_STOP)
            self._wake()
            self._thread.join(timeout_s)
        if self.log is not None:
            self.log.close()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> SafetyPath:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def latencies_s(self) -> np.ndarray:
        """Per frame: arrival of its last byte -> its commands handed to the link (s), oldest first (the most
        recent `max_latencies` frames)."""
        size = len(self._latency)
        if self._latency_count <= size:
            return self._latency[:self._latency_count].copy()
        return np.roll(self._latency, -(self._latency_count % size))

    def latency_summary_ms(self) -> dict[str, float]:
        lat = self.latencies_s() * 1000.0
        if not len(lat):
            return {"frames": 0}
        p50, p99 = np.percentile(lat, [50, 99])
        return {"frames": int(len(lat)), "p50": float(p50), "p99": float(p99), "max": float(lat.max())}

    def _run(self) -> None:
        if self.realtime is not None:
            self.realtime_applied = self.realtime.apply("the safety path's thread")
        try:
            self._loop()
        except BaseException as err:      # kept for the caller; with no more kicks the watchdog stops the arm
            self.error = err
            raise

    def _loop(self) -> None:
        sup = self.supervisor
        self._dispatch(sup.start(time.monotonic()), None)
        poller = select.poll()
        poller.register(self._wake_r, select.POLLIN)
        by_fd: dict[int, _Port] = {}
        for p in self._ports.values():
            by_fd[p.port.fileno()] = p
            poller.register(p.port.fileno(), select.POLLIN)
        ticked: float | None = None
        while True:
            now = time.monotonic()
            deadline = sup.next_deadline(now)
            wait = math.inf if deadline is None else deadline - now
            held = [p.last_data + LINE_IDLE_S for p in by_fd.values() if p.decoder.holding]
            if held:
                wait = min(wait, min(held) - now)
            # a real-time thread must never spin: a deadline that did not move on after its tick waits a millisecond
            floor_ms = 1 if deadline is not None and ticked is not None and deadline <= ticked else 0
            ready = poller.poll(None if wait == math.inf else max(floor_ms, math.ceil(wait * 1000.0)))
            now = time.monotonic()
            self._take_robot_state(now)
            for fd, flags in ready:
                if fd == self._wake_r:
                    if not self._take_events():
                        return
                    now = time.monotonic()
                else:
                    p = by_fd[fd]
                    if not self._read(p, flags):
                        poller.unregister(fd)
                        del by_fd[fd]
            for p in by_fd.values():
                if p.decoder.holding and now - p.last_data >= LINE_IDLE_S:
                    for frame in p.decoder.idle():
                        self._decide_frame(p.slot, frame, p.decoder.counters.rejected_total)
            self._poll_rejections(now)
            if deadline is not None and deadline <= now:
                self._dispatch(sup.on_tick(now, deadline), None)
                ticked = deadline
            if self.collector is not None:
                self.collector.collect_if_due(now)

    def _take_events(self) -> bool:
        """Frames from sinks, stalls; False when asked to stop."""
        try:
            while os.read(self._wake_r, 4096):
                pass
        except BlockingIOError:
            pass
        while True:
            try:
                item = self._events.get_nowait()
            except queue.Empty:
                return True
            if item is _STOP:
                return False
            if item[0] is _STALL:
                time.sleep(item[1])
                continue
            if item[0] is _RESET:
                self._take_robot_state(time.monotonic())
                self._dispatch(self.supervisor.on_reset(time.monotonic(), item[1]), None)
                continue
            slot, frame = item
            self._take_robot_state(time.monotonic())
            self._decide_frame(slot, frame, self._rejections(slot))

    def _read(self, p: _Port, flags: int) -> bool:
        """Read what the port has and decide each frame it completes; False once the port is gone."""
        try:
            data = p.port.read(p.port.in_waiting or 1)
        except PORT_ERRORS as err:                         # the far end went away
            return self._lost(p, err)
        if not data:
            return self._lost(p, "hang-up") if flags & _HANGUP else True
        p.last_data = t = time.monotonic()
        before = p.decoder.counters.rejected_total
        frames = p.decoder.feed(data, t)
        total = p.decoder.counters.rejected_total
        for frame in frames:
            self._decide_frame(p.slot, frame, total)
        if not frames and total != before:
            self._rejected_seen[p.slot] = total
            self._dispatch(self.supervisor.on_rejections(p.slot, total, time.monotonic()), None)
        return True

    def _lost(self, p: _Port, err: object) -> bool:
        for frame in p.decoder.finish():
            self._decide_frame(p.slot, frame, p.decoder.counters.rejected_total)
        c = p.decoder.counters
        p.error = DeviceDisconnected(f"the port went away ({err}) after {c.frames} frames, {c.bytes} bytes",
                                     where=p.name)
        self.errors.append(p.error)                       # the supervisor sees the radar go stale
        return False

    def _decide_frame(self, slot: int, frame: Frame, rejected: int | None) -> None:
        sup = self.supervisor
        if rejected is not None:
            self._rejected_seen[slot] = rejected
        decision = sup.on_frame(slot, frame, time.monotonic(), rejected_total=rejected)
        latency = self._dispatch(decision, frame.arrival_time, time.monotonic())
        if latency is not None and latency > sup.deadline_s:
            self._dispatch(sup.on_overrun(f"slot {slot}'s frame {frame.frame_number}", latency, time.monotonic()),
                           None)

    def _take_robot_state(self, now: float) -> None:
        try:
            state = self.link.state()
        except HilError as err:
            self.errors.append(err)
            return
        if state is not None and state.received_at != self._last_state_at:
            self._last_state_at = state.received_at
            decision = self.supervisor.on_robot_state(state, now)
            if decision is not None:
                self._dispatch(decision, None)

    def _rejections(self, slot: int) -> int | None:
        counters = self._counters.get(slot)
        if counters is None:
            return None
        return counters().rejected_total

    def _poll_rejections(self, now: float) -> None:
        for slot, counters in self._counters.items():
            if slot in self._ports:
                continue                                   # seen as its bytes are decoded
            total = counters().rejected_total
            if total != self._rejected_seen.get(slot):
                self._rejected_seen[slot] = total
                self._dispatch(self.supervisor.on_rejections(slot, total, now), None)

    def _dispatch(self, decision: Decision, arrival_time: float | None,
                  decided_at: float | None = None) -> float | None:
        """Hand the decision's commands to the link and log it (with when it was `decided_at`, for the breakdown
        of a frame's latency); the latency from `arrival_time`, if given."""
        for command in decision.commands:
            method = getattr(self.safety_io if command.kind.on_can else self.link, command.kind.value)
            try:
                method() if command.value is None else method(command.value)
            except HilError as err:
                self.errors.append(err)
            if command.kind is CommandKind.KICK_WATCHDOG and self.safety_io is not None:
                valid_until = command.value                  # a kick carries its deadline (monotonic s)
                assert not isinstance(valid_until, str)
                self.safety_io.vouch(valid_until)            # a kick vouches for the CAN demand too
        handed_at = time.monotonic()
        extra: dict[str, float] = {"handed_at": handed_at}
        if decided_at is not None:
            extra["decided_at"] = decided_at
        latency = None
        if arrival_time is not None:
            latency = handed_at - arrival_time
            self._latency[self._latency_count % len(self._latency)] = latency
            self._latency_count += 1
            extra["latency_s"] = latency
        self.decisions += 1
        if not self.mode_changes or self.mode_changes[-1][1] != decision.mode.value:
            self.mode_changes.append((decision.t, decision.mode.value, decision.reason))
        if self.log is not None:
            self.log.write(decision, **extra)
        return latency
