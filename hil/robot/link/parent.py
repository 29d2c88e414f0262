"""The parent side of the robot link: `RobotLink`, which the caller drives, and the supervisor that keeps a child
running.

Nothing `RobotLink` offers blocks, except `close()` and the explicit `wait_for_state()`: a state is a read of
shared memory, a command a put on a queue whose feeder thread never waits for the child (see `hil.robot.link`).
A supervisor thread restarts the child when it exits or stops beating for `hang_after_s` (a ur_rtde call that never
returns; a fresh child gets `CHILD_START_S` for its first beat); commands not yet sent move to the new child, except
speedJ and watchdog kicks, which must never be replayed late, and slider writes but the newest. `close()` keeps reading the child's reports while it waits: a child
flushes them before it exits, and would otherwise block on a full pipe.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import queue
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from multiprocessing.process import BaseProcess
from multiprocessing.queues import Queue
from typing import Any

from hil.errors import DeviceTimeout
from hil.realtime import ThreadPolicy
from hil.robot.link.child import run_child
from hil.robot.link.protocol import CLOSE, ChildConfig, Command, LinkEvent, RobotState, Snapshot

DASHBOARD_PORT = 29999
_CTX = mp.get_context("spawn")

#: How long a fresh child may take to beat for the first time: a new interpreter that imports ur_rtde, far longer
#: than a beat on a loaded host (the child's first beat comes before any ur_rtde call that could hang). A short
#: `hang_after_s` alone replaced each new child before it could start, over and over, on a slow host.
CHILD_START_S = 30.0
_NOT_REPLAYED = ("speed_j", "kick_watchdog")     # late, they would vouch for information that has expired


@dataclass
class _Generation:
    """One child process and the channels that belong to it alone."""

    process: BaseProcess
    commands: Queue[Command]
    events: Queue[LinkEvent]
    snapshot: Snapshot
    started_at: float


class RobotLink:
    """ur_rtde in a child process; the caller reads snapshots and sends commands without ever waiting.

    `series` sets the child's polling period (500 Hz e-Series, 125 Hz CB3; ur_rtde itself asks the controller for its
    rate); `state_hz` asks for fewer states (the receive recipe's frequency and the polling both: a safety path
    that allows a state 100 ms of age needs far fewer than 500 a second). `stale_after_s`: `is_stale()`'s limit.
    `remote_control_check`: False sets ur_rtde's FLAG_DISABLE_REMOTE_CONTROL_CHECK, None and True keep ur_rtde's
    check (PolyScope >= 5.6 on a host other than localhost). `max_speed_fraction`: the slider's cap (the rig's bench
    safety limit). `reconnect_after_s`: no new state for this long and the child reconnects. `hang_after_s`: a child
    silent for this long is replaced.
    `realtime`: the child's scheduling (`hil.realtime`: normal, nice:N, fifo:N; a FIFO priority also goes to
    ur_rtde's own threads, its `rt_priority`). ur_rtde's own prints in the child are counted (`ur_rtde_output()`)
    and, with `verbose_output`, also passed on to this process's stdout and stderr as they come.
    """

    def __init__(self, host: str, *, series: str = "e", stale_after_s: float = 0.1,
                 remote_control_check: bool | None = None, max_speed_fraction: float = 1.0,
                 dashboard_port: int = DASHBOARD_PORT, reconnect_after_s: float = 1.0,
                 hang_after_s: float = 8.0, state_hz: float | None = None, realtime: str = "normal",
                 verbose_output: bool = False) -> None:
        if not 0.0 < max_speed_fraction <= 1.0:
            raise ValueError(f"max_speed_fraction must be in (0, 1], got {max_speed_fraction}")
        self.host = host
        self.series = series
        self.stale_after_s = stale_after_s
        self.max_speed_fraction = max_speed_fraction
        self._config = ChildConfig(host=host, series=series, remote_control_check=remote_control_check,
                                   dashboard_port=dashboard_port, reconnect_after_s=reconnect_after_s,
                                   state_hz=state_hz, realtime=str(ThreadPolicy.parse(realtime)),
                                   verbose_output=verbose_output)
        self._output: dict[int, dict[str, int]] = {}    # child pid -> what ur_rtde printed there, by line
        self.hang_after_s = hang_after_s
        self._generation: _Generation | None = None
        self._events: deque[LinkEvent] = deque(maxlen=10000)
        self._unsent: dict[int, Command] = {}
        self._last_slider = 0                         # the newest slider write's id: the only one worth replaying
        self._ids = 0
        self._last: RobotState | None = None
        self._vouched_until: float | None = None     # the last kick's valid_until: motion is sent only until then
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._supervisor: threading.Thread | None = None

    # ---- life cycle ------------------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the child (it connects in the background) and the supervisor; returns at once."""
        if self._generation is not None:
            return
        self._closing.clear()
        self._spawn()
        self._supervisor = threading.Thread(target=self._supervise, name="robot-link-supervisor", daemon=True)
        self._supervisor.start()

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the child (it disconnects cleanly) and the supervisor."""
        self._closing.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout=timeout_s)
            self._supervisor = None
        with self._lock:
            generation, self._generation = self._generation, None
        detail: dict[str, Any] = {}
        if generation is not None:
            generation.commands.put(Command(CLOSE, 0, (), time.monotonic()))
            process, deadline = generation.process, time.monotonic() + timeout_s
            while process.is_alive() and time.monotonic() < deadline:
                self._drain(generation)          # the child flushes its reports before it exits: keep reading
                process.join(0.02)
            if process.is_alive():
                process.kill()
                process.join(timeout_s)
            self._drain(generation)
            _release(generation)
            detail["exitcode"] = process.exitcode    # 0: it disconnected cleanly; negative: it had to be killed
        self._events.append(LinkEvent(time.monotonic(), "closed", detail))

    @property
    def child_pid(self) -> int | None:
        """The current child's process id (diagnostics; None for the moment a new one is starting)."""
        generation = self._generation
        return generation.process.pid if generation is not None else None

    def __enter__(self) -> RobotLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _spawn(self) -> _Generation:
        """A new generation, made current, with every unsent command already on its queue, then started.

        The swap and the replay happen under the lock `_send` takes: a command is either replayed here or put on the
        queue of the generation it finds current afterwards, never lost between the two."""
        snapshot = Snapshot(_CTX)
        commands: Queue[Command] = _CTX.Queue()
        events: Queue[LinkEvent] = _CTX.Queue()
        process = _CTX.Process(target=run_child, args=(self._config, commands, events, snapshot),
                               name=f"robot-link-{self.host}", daemon=True)
        generation = _Generation(process, commands, events, snapshot, time.monotonic())
        with self._lock:
            for ident in sorted(self._unsent):
                commands.put(self._unsent[ident])
            self._generation = generation
        try:
            process.start()
        except BaseException:
            with self._lock:
                if self._generation is generation:
                    self._generation = None
            _release(generation)
            raise
        return generation

    def _supervise(self) -> None:
        while not self._closing.wait(0.05):
            with self._lock:
                generation = self._generation
            if generation is None:
                return
            self._drain(generation)
            process = generation.process
            reason = replacement_reason(None if process.is_alive() else process.exitcode, generation.started_at,
                                        generation.snapshot.heartbeat, time.monotonic(), self.hang_after_s)
            if reason is None:
                continue
            if generation.process.is_alive():
                generation.process.kill()
                generation.process.join(2.0)
            self._drain(generation)
            with self._lock:
                for ident in [i for i, command in self._unsent.items() if command.name in _NOT_REPLAYED]:
                    del self._unsent[ident]
            # reported before the new child exists: whoever sees its pid also sees why it came
            self._events.append(LinkEvent(time.monotonic(), "child_restarted",
                                          {"reason": reason, "pid": generation.process.pid}))
            self._spawn()
            _release(generation)

    def _drain(self, generation: _Generation) -> None:
        while True:
            try:
                event = generation.events.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):
                return
            if event.kind == "command":
                with self._lock:
                    self._unsent.pop(event.detail.get("id", -1), None)
            elif event.kind == "ur_rtde_output":
                self._output[generation.process.pid or 0] = event.detail["counts"]
                continue                                 # counts, not news: kept apart from the event record
            self._events.append(event)

    # ---- state -----------------------------------------------------------------------------------------------

    def state(self) -> RobotState | None:
        """The newest snapshot (None before the first); never blocks."""
        generation = self._generation
        if generation is None:
            return self._last
        state = generation.snapshot.read()
        if state is not None:
            self._last = state          # a read that met a write each time keeps the last good snapshot
        return self._last

    def is_stale(self, now: float | None = None) -> bool:
        """No snapshot yet, or the newest is older than `stale_after_s`."""
        state = self.state()
        now = time.monotonic() if now is None else now
        return state is None or now - state.received_at > self.stale_after_s

    def wait_for_state(self, timeout_s: float = 30.0, fresh: bool = True) -> RobotState:
        """Block until there is a (fresh) snapshot: for start-up and tests, never for a control loop. The first
        comes once the child has started, imported ur_rtde and connected: more than 15 s on a host at load 9."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            state = self.state()
            if state is not None and not (fresh and self.is_stale()):
                return state
            time.sleep(0.005)
        raise DeviceTimeout(f"no robot state within {timeout_s} s", where=f"robot {self.host}")

    def events(self) -> list[LinkEvent]:
        """Everything the child (and the supervisor) reported so far, oldest first."""
        generation = self._generation
        if generation is not None:
            self._drain(generation)
        return list(self._events)

    def ur_rtde_output(self) -> dict[str, int]:
        """How often ur_rtde printed each of its lines, over every child so far (`hil.robot.link.output`)."""
        generation = self._generation
        if generation is not None:
            self._drain(generation)
        total: dict[str, int] = {}
        for counts in list(self._output.values()):
            for text, n in counts.items():
                total[text] = total.get(text, 0) + n
        return total

    # ---- commands --------------------------------------------------------------------------------------------

    def _send(self, name: str, *args: Any) -> int:
        enqueued = time.monotonic()
        with self._lock:
            generation = self._generation
            if generation is None:
                raise RuntimeError("the robot link is not started")
            self._ids += 1
            ident = self._ids
            command = Command(name, ident, args, enqueued)
            self._unsent[ident] = command
            if name == "set_speed_fraction":
                self._unsent.pop(self._last_slider, None)
                self._last_slider = ident
        try:
            generation.commands.put(command)
        except ValueError:
            pass                        # replaced meanwhile: the new generation got it from `_unsent` (`_spawn`)
        return ident

    def set_speed_fraction(self, fraction: float) -> None:
        """The speed slider, clamped to [0, max_speed_fraction]."""
        if not math.isfinite(fraction):
            raise ValueError(f"speed fraction must be finite, got {fraction}")
        self._send("set_speed_fraction", min(self.max_speed_fraction, max(0.0, float(fraction))))

    def protective_stop(self) -> None:
        self._send("protective_stop")

    def stop(self, deceleration_rad_s2: float = 2.0) -> None:
        """stopJ (asynchronous on the controller: the child does not wait for standstill)."""
        self._send("stop", float(deceleration_rad_s2))

    def speed_j(self, qd: Sequence[float], acceleration: float, time_s: float = 0.0) -> None:
        """speedJ, sent only while the last kick's `valid_until` holds: every command feeds the controller's
        watchdog, so motion sent after the kicks' information expired would keep the arm moving for a safety path
        that has stopped vouching for it (a stalled path must be stopped by the watchdog)."""
        qd = [float(v) for v in qd]
        if len(qd) != 6 or not all(math.isfinite(v) for v in qd):
            raise ValueError(f"speed_j needs 6 finite joint speeds, got {qd}")
        self._send("speed_j", qd, float(acceleration), float(time_s), self._vouched_until)

    def set_watchdog(self, min_frequency_hz: float) -> None:
        """Arm the controller's RTDE watchdog: the script stops if no command comes for 1/min_frequency_hz. Every
        child after this one arms it too, whenever it connects the control interface."""
        self._config = replace(self._config, watchdog_hz=float(min_frequency_hz))
        self._send("set_watchdog", float(min_frequency_hz))

    def kick_watchdog(self, valid_until: float | None = None) -> None:
        """Kick the RTDE watchdog; with `valid_until` (a `time.monotonic()` value) the child sends the kick only
        if it can before then, and drops it otherwise (a late kick would vouch for information older than the caller
        allowed: the watchdog must stop the arm instead). speedJ commands are held to the same `valid_until`."""
        self._vouched_until = valid_until
        self._send("kick_watchdog", valid_until)

    def unlock_protective_stop(self) -> None:
        """Dashboard `unlock protective stop` (refused by the controller within 5 s of the stop: see events())."""
        self._send("unlock_protective_stop")


def replacement_reason(exitcode: int | None, started_at: float, beat: float, now: float,
                       hang_after_s: float) -> str | None:
    """Why a child must be replaced (None: it need not): it exited (`exitcode` not None), it beat once and then
    not for `hang_after_s`, or it has not beaten once within `CHILD_START_S` of its start."""
    if exitcode is not None:
        return f"the child exited (code {exitcode})"
    if beat and now - beat > hang_after_s:
        return f"the child stopped beating for {now - beat:.1f} s"
    if not beat and now - started_at > max(hang_after_s, CHILD_START_S):
        return f"the child did not start within {now - started_at:.1f} s"
    return None


def _release(generation: _Generation) -> None:
    for q in (generation.commands, generation.events):
        q.cancel_join_thread()
        q.close()

