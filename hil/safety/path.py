"""The running safety path: radar readers and the robot link wired to the supervisor in one thread.

Frames reach the thread through its event queue (each `FrameReader` gets `sink(slot)` as its `on_frame`); the
thread waits only on that queue, with a timeout equal to the supervisor's next deadline, and on every wake takes the
link's latest robot state (`RobotLink.state()` never blocks), hands the supervisor what happened, and pushes the
decision's commands to the link (whose methods enqueue to its child process and return at once). Nothing on this
thread writes to disk: decisions go to a `DecisionLog`, whose own thread serialises them.

Instrumented: for every frame, the time from its `arrival_time` (its last byte) to the moment its decision's commands
were handed to the link is kept (`latencies_s()`). T_r does not rest on that figure: a frame handed over later than
the supervisor's deadline is an overrun (`Supervisor.on_overrun`), which stops the arm, and a path that stops
deciding is stopped by the controller's watchdog (see `hil.safety.supervisor`). `stall(seconds)` makes the thread
stop deciding for a while, as a starved host does, to show that. The path knows nothing of emulators: the same
code runs against the bench.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from hil.errors import HilError
from hil.radar.frames import DecoderCounters, Frame
from hil.safety.decisions import DecisionLog
from hil.safety.supervisor import Decision, RobotStateLike, Supervisor

_STOP = object()
_STALL = object()


class Link(Protocol):
    """What the path needs of `hil.robot.link.RobotLink`: non-blocking state and commands."""

    def state(self) -> RobotStateLike | None: ...
    def set_speed_fraction(self, fraction: float) -> None: ...
    def protective_stop(self) -> None: ...
    def unlock_protective_stop(self) -> None: ...
    def set_watchdog(self, min_frequency_hz: float) -> None: ...
    def kick_watchdog(self, valid_until: float | None = None) -> None: ...


class SafetyPath:
    """Runs `supervisor` on a thread of its own; `start()`, then feed it frames through `sink(slot)`."""

    def __init__(self, supervisor: Supervisor, link: Link, *, log: DecisionLog | None = None,
                 max_latencies: int = 1 << 16) -> None:
        self.supervisor = supervisor
        self.link = link
        self.log = log
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._counters: dict[int, Callable[[], DecoderCounters]] = {}
        self._rejected_seen: dict[int, int] = {}
        self._latency = np.zeros(max_latencies)
        self._latency_count = 0
        self.decisions = 0
        self.errors: list[BaseException] = []            # link errors the thread survived
        self.error: BaseException | None = None           # what ended the thread, if anything did
        self.mode_changes: list[tuple[float, str, str]] = []      # (t, mode, reason)
        self._last_state_at: float | None = None
        self._thread = threading.Thread(target=self._run, name="safety path", daemon=True)

    # wiring ------------------------------------------------------------------------------------------------------

    def sink(self, slot: int) -> Callable[[Frame], None]:
        """The `on_frame` callback for slot `slot`'s reader: enqueues the frame and returns at once."""
        put = self._events.put
        return lambda frame: put((slot, frame))

    def watch_counters(self, slot: int, counters: Callable[[], DecoderCounters]) -> None:
        """Let the path read slot `slot`'s decoder counters (rejections) on every wake."""
        self._counters[slot] = counters

    def attach_reader(self, slot: int, reader: Any) -> None:
        """Watch a `FrameReader`'s decoder counters (build the reader with `on_frame=path.sink(slot)`)."""
        self.watch_counters(slot, lambda: reader.counters)

    def stall(self, seconds: float) -> None:
        """Make the thread stop deciding for `seconds` (frames queue meanwhile), as a starved host does."""
        self._events.put((_STALL, float(seconds)))

    # running -----------------------------------------------------------------------------------------------------

    def start(self) -> "SafetyPath":
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread (the watchdog then stops the arm unless someone else kicks it) and close the log."""
        if self._thread.is_alive():
            self._events.put(_STOP)
            self._thread.join(timeout_s)
        if self.log is not None:
            self.log.close()

    def __enter__(self) -> "SafetyPath":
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
        try:
            self._loop()
        except BaseException as err:      # kept for the caller; with no more kicks the watchdog stops the arm
            self.error = err
            raise

    def _loop(self) -> None:
        sup = self.supervisor
        self._dispatch(sup.start(time.monotonic()), None)
        events = self._events
        while True:
            deadline = sup.next_deadline(time.monotonic())
            timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                item = events.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is not None and item[0] is _STALL:
                time.sleep(item[1])
                continue
            now = time.monotonic()
            self._take_robot_state(now)
            if item is not None:
                slot, frame = item
                rejected = self._rejections(slot)
                latency = self._dispatch(sup.on_frame(slot, frame, now, rejected_total=rejected), frame.arrival_time)
                if latency is not None and latency > sup.deadline_s:
                    self._dispatch(sup.on_overrun(f"slot {slot}'s frame {frame.frame_number}", latency,
                                                  time.monotonic()), None)
            self._poll_rejections(now, skip=item[0] if item is not None else None)
            if item is None or (deadline is not None and deadline <= now):
                self._dispatch(sup.on_tick(now, deadline), None)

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
        total = counters().rejected_total
        self._rejected_seen[slot] = total
        return total

    def _poll_rejections(self, now: float, skip: int | None) -> None:
        for slot, counters in self._counters.items():
            if slot == skip:
                continue
            total = counters().rejected_total
            if total != self._rejected_seen.get(slot):
                self._rejected_seen[slot] = total
                self._dispatch(self.supervisor.on_rejections(slot, total, now), None)

    def _dispatch(self, decision: Decision, arrival_time: float | None) -> float | None:
        """Hand the decision's commands to the link and log it; the latency from `arrival_time`, if given."""
        link = self.link
        for command in decision.commands:
            method = getattr(link, command.kind.value)
            try:
                method() if command.value is None else method(command.value)
            except HilError as err:
                self.errors.append(err)
        handed_at = time.monotonic()
        extra: dict[str, float] = {"handed_at": handed_at}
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
