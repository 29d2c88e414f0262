"""The link to the UR controller: ur_rtde's receive, IO and control interfaces in a child process.

ur_rtde keeps the Python GIL during its blocking calls (a constructor waiting 5 s for the control script, a reconnect
waiting for data), so it never runs in the caller's process. The parent side (`RobotLink`) only reads shared memory
and puts commands on a queue: nothing it offers blocks, except `close()` and the explicit `wait_for_state()`. (A
non-blocking pipe written from the caller's thread was tried and given up: a child blocked for seconds in a ur_rtde
reconnect let it fill, and the slider write it dropped was never sent again.)

The child reads the state at the controller rate and publishes each new snapshot to shared memory (a sequence
counter makes a torn read detectable; the parent retries, then keeps its last good snapshot). It takes commands
from the queue as they come (waiting on the queue between state polls, so a command is sent at once), newest first
where only the newest matters: speedJ and slider writes collapse to the last one, and a stop or protective stop
drops the speedJ commands queued before it. A speedJ carries the last watchdog kick's `valid_until` and is dropped
after it: every command feeds the controller's watchdog, and motion must not keep it fed for a safety path that
stopped kicking. Each command is reported back with the times it was enqueued, sent and answered. The child
connects the control interface only when the robot can run its script (normal safety mode, running), uploads the
script again when a command needs it (after a protective stop and its unlock, a watchdog stop, a reconnect) and
re-arms the watchdog it was given (a child that replaces a dead one arms it too).

Dead links: when no new state has come for `reconnect_after_s`, or ur_rtde's receive thread died (it does after
2.5 s without data), the child reconnects. If a control interface it dropped comes back by itself and keeps the
RTDE input registers (the controller then refuses a new one), the child exits so that they are freed. The IO
interface is connected afresh after a dead link (its writes into a dead socket report success), and slider writes
wait for it. A supervisor thread in the parent restarts the child when it exits or stops beating for
`hang_after_s` (a ur_rtde call that never returns); commands not yet sent move to the new child, except speedJ and
watchdog kicks, which must never be replayed late, and slider writes but the newest. `close()` keeps reading the
child's reports while it waits: a child flushes them before it exits, and would otherwise block on a full pipe.
"""

from __future__ import annotations

import faulthandler
import math
import multiprocessing as mp
import os
import queue
import threading
import time
import traceback
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.errors import DeviceTimeout, HilError
from hil.realtime import ThreadPolicy
from hil.robot.modes import RobotMode, RobotStatusBits, RuntimeState, SafetyMode
from hil.robot.subscriber import RtdeSubscriber

DASHBOARD_PORT = 29999
_CTX = mp.get_context("spawn")

# Shared snapshot layout (doubles).
_SEQ, _HEARTBEAT, _TIMESTAMP, _RECEIVED = 0, 1, 2, 3
_Q, _QD, _TCP, _TCP_SPEED = 4, 10, 16, 22
_SAFETY, _ROBOT, _RUNTIME, _FRACTION, _SCALING, _PROGRAM = 28, 29, 30, 31, 32, 33
_SLOTS = 34

_MOTION = ("speed_j",)
_STOPS = ("protective_stop", "stop")
_NOT_REPLAYED = ("speed_j", "kick_watchdog")
Command = tuple[str, int, tuple, float]       # name, id, args, enqueued at


@dataclass(frozen=True)
class RobotState:
    timestamp: float                    # controller time (s)
    received_at: float                  # host time.monotonic() when the child got this snapshot
    q: tuple[float, ...]
    qd: tuple[float, ...]
    tcp_pose: tuple[float, ...]
    tcp_speed: tuple[float, ...]
    safety_mode: int
    robot_mode: int
    runtime_state: int
    speed_fraction: float               # target_speed_fraction (the slider)
    speed_scaling: float
    program_running: bool


@dataclass(frozen=True)
class LinkEvent:
    """What the child reported: `kind` is started, connected, connect_failed, disconnected, reconnected,
    script_restarted, command, error, child_restarted or closed (its `exitcode`: negative when the child had to be
    killed); `detail` says the rest."""

    t: float                            # host time.monotonic()
    kind: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Generation:
    """One child process and the channels that belong to it alone."""

    process: Any
    commands: Any
    events: Any
    shared: Any
    started_at: float


class RobotLink:
    """ur_rtde in a child process; the caller reads snapshots and sends commands without ever waiting.

    `series` sets the child's polling period (500 Hz e-Series, 125 Hz CB3; ur_rtde itself asks the controller for its
    rate); `state_hz` asks for fewer states (the receive recipe's frequency and the polling both: a safety path
    that allows a state 100 ms of age needs far fewer than 500 a second). `stale_after_s`: `is_stale()`'s limit. `remote_control_check`: False sets ur_rtde's
    FLAG_DISABLE_REMOTE_CONTROL_CHECK, None and True keep ur_rtde's check (PolyScope >= 5.6 on a host other than
    localhost). `max_speed_fraction`: the slider's cap (the rig's bench safety limit). `reconnect_after_s`: no new
    state for this long and the child reconnects. `hang_after_s`: a child silent for this long is replaced.
    `realtime`: the child's scheduling (`hil.realtime`: normal, nice:N, fifo:N; a FIFO priority also goes to
    ur_rtde's own threads, its `rt_priority`).
    """

    def __init__(self, host: str, *, series: str = "e", stale_after_s: float = 0.1,
                 remote_control_check: bool | None = None, max_speed_fraction: float = 1.0,
                 dashboard_port: int = DASHBOARD_PORT, reconnect_after_s: float = 1.0,
                 hang_after_s: float = 8.0, state_hz: float | None = None, realtime: str = "normal") -> None:
        if not 0.0 < max_speed_fraction <= 1.0:
            raise ValueError(f"max_speed_fraction must be in (0, 1], got {max_speed_fraction}")
        self.host = host
        self.series = series
        self.stale_after_s = stale_after_s
        self.max_speed_fraction = max_speed_fraction
        self._config = {"host": host, "series": series, "remote_control_check": remote_control_check,
                        "dashboard_port": dashboard_port, "reconnect_after_s": reconnect_after_s,
                        "state_hz": state_hz, "realtime": str(ThreadPolicy.parse(realtime)), "watchdog_hz": None}
        self.hang_after_s = hang_after_s
        self._generation: _Generation | None = None
        self._events: deque[LinkEvent] = deque(maxlen=10000)
        self._unsent: dict[int, tuple[str, tuple, float]] = {}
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
            generation.commands.put(("close", 0, (), time.monotonic()))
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
        shared = _CTX.RawArray("d", _SLOTS)
        commands, events = _CTX.Queue(), _CTX.Queue()
        process = _CTX.Process(target=_child_main, args=(self._config, commands, events, shared),
                               name=f"robot-link-{self.host}", daemon=True)
        generation = _Generation(process, commands, events, shared, time.monotonic())
        with self._lock:
            for ident, (name, args, enqueued) in sorted(self._unsent.items()):
                commands.put((name, ident, args, enqueued))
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
            beat = generation.shared[_HEARTBEAT]
            now = time.monotonic()
            since = max(generation.started_at, beat)
            reason = None
            if not generation.process.is_alive():
                reason = f"the child exited (code {generation.process.exitcode})"
            elif now - since > self.hang_after_s:
                reason = f"the child stopped beating for {now - since:.1f} s"
            if reason is None:
                continue
            if generation.process.is_alive():
                generation.process.kill()
                generation.process.join(2.0)
            self._drain(generation)
            with self._lock:
                for ident in [i for i, (name, _, _) in self._unsent.items() if name in _NOT_REPLAYED]:
                    del self._unsent[ident]
            # reported before the new child exists: whoever sees its pid also sees why it came
            self._events.append(LinkEvent(time.monotonic(), "child_restarted", {"reason": reason}))
            self._spawn()
            _release(generation)

    def _drain(self, generation: _Generation) -> None:
        while True:
            try:
                t, kind, detail = generation.events.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):
                return
            if kind == "command":
                with self._lock:
                    self._unsent.pop(detail.get("id", -1), None)
            self._events.append(LinkEvent(t, kind, detail))

    # ---- state -----------------------------------------------------------------------------------------------

    def state(self) -> RobotState | None:
        """The newest snapshot (None before the first); never blocks."""
        generation = self._generation
        if generation is None:
            return self._last
        shared = generation.shared
        for _ in range(4):
            before = shared[_SEQ]
            if before == 0 or int(before) % 2:
                continue
            copy = shared[:]
            if shared[_SEQ] == before:
                self._last = _to_state(copy)
                break
        return self._last

    def is_stale(self, now: float | None = None) -> bool:
        """No snapshot yet, or the newest is older than `stale_after_s`."""
        state = self.state()
        now = time.monotonic() if now is None else now
        return state is None or now - state.received_at > self.stale_after_s

    def wait_for_state(self, timeout_s: float = 15.0, fresh: bool = True) -> RobotState:
        """Block until there is a (fresh) snapshot: for start-up and tests, never for a control loop."""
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

    # ---- commands --------------------------------------------------------------------------------------------

    def _send(self, name: str, *args: Any) -> int:
        enqueued = time.monotonic()
        with self._lock:
            generation = self._generation
            if generation is None:
                raise RuntimeError("the robot link is not started")
            self._ids += 1
            ident = self._ids
            self._unsent[ident] = (name, args, enqueued)
            if name == "set_speed_fraction":
                self._unsent.pop(self._last_slider, None)
                self._last_slider = ident
        try:
            generation.commands.put((name, ident, args, enqueued))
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
        self._config["watchdog_hz"] = float(min_frequency_hz)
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


def _release(generation: _Generation) -> None:
    for q in (generation.commands, generation.events):
        q.cancel_join_thread()
        q.close()


def _to_state(v: Sequence[float]) -> RobotState:
    return RobotState(
        timestamp=v[_TIMESTAMP], received_at=v[_RECEIVED], q=tuple(v[_Q:_Q + 6]), qd=tuple(v[_QD:_QD + 6]),
        tcp_pose=tuple(v[_TCP:_TCP + 6]), tcp_speed=tuple(v[_TCP_SPEED:_TCP_SPEED + 6]),
        safety_mode=int(v[_SAFETY]), robot_mode=int(v[_ROBOT]), runtime_state=int(v[_RUNTIME]),
        speed_fraction=v[_FRACTION], speed_scaling=v[_SCALING], program_running=bool(v[_PROGRAM]))


# ---- the child ------------------------------------------------------------------------------------------------

def _child_main(config: dict[str, Any], commands: Any, events: Any, shared: Any) -> None:
    faulthandler.enable()                   # a crash inside ur_rtde leaves the Python stack on stderr
    _Child(config, commands, events, shared).run()


class _Child:
    """Runs in the child process: owns the ur_rtde objects."""

    def __init__(self, config: dict[str, Any], commands: Any, events: Any, shared: Any) -> None:
        self.host = config["host"]
        self.dashboard_port = config["dashboard_port"]
        self.reconnect_after_s = config["reconnect_after_s"]
        controller_hz = 125.0 if config["series"] == "cb3" else 500.0
        self.state_hz = min(config["state_hz"] or controller_hz, controller_hz)
        self.period_s = 1.0 / self.state_hz
        self.policy = ThreadPolicy.parse(config["realtime"])
        self.rt_priority = self.policy.fifo_priority
        self.remote_control_check = config["remote_control_check"]
        self.commands, self.events, self.shared = commands, events, shared
        self.receive: Any = None
        self.io: Any = None
        self.control: Any = None
        self.dashboard: Any = None
        self.watchdog_hz: float | None = config["watchdog_hz"]     # a replaced child arms what its parent was told
        self.pending: list[Command] = []
        self.restarting_since: float | None = None
        self.last_timestamp = -1.0
        self.last_new_state = time.monotonic()
        self.retry_at: dict[str, float] = {}
        self.state: dict[str, Any] | None = None
        self.link_down = False
        self.retired: list[Any] = []

    def report(self, kind: str, **detail: Any) -> None:
        self.events.put((time.monotonic(), kind, detail))

    def beat(self) -> None:
        self.shared[_HEARTBEAT] = time.monotonic()

    def run(self) -> None:
        policy = self.policy.apply("the robot link's child")     # before ur_rtde's threads: they inherit it
        import dashboard_client
        import rtde_control
        import rtde_io
        import rtde_receive
        self.lib = (rtde_receive, rtde_io, rtde_control, dashboard_client)
        self.report("started", pid=os.getpid(), realtime=policy)
        code = 0
        try:
            while True:
                self.beat()
                now = time.monotonic()
                if self.receive is None:
                    self._connect_receive(now)
                else:
                    self._poll_state(now)
                self._connect_others(now)
                if not self._take_commands():
                    break
                self._run_pending(time.monotonic())
        except Exception as err:  # reported, then the supervisor starts a fresh child
            code = 1
            self.report("error", where="child", message=repr(err), trace=traceback.format_exc())
        finally:
            self._disconnect()
            # ur_rtde's destructors wait half a second each, one after the other: flush the reports and leave
            self.events.close()
            self.events.join_thread()
            os._exit(code)

    # ---- connections ---------------------------------------------------------------------------------------

    def _due(self, name: str, now: float) -> bool:
        return now >= self.retry_at.get(name, 0.0)

    def _failed(self, name: str, now: float, err: Exception) -> None:
        self.retry_at[name] = now + 0.5
        self.report("connect_failed", interface=name, error=str(err))

    def _connect_receive(self, now: float) -> None:
        if not self._due("receive", now):
            time.sleep(0.01)
            return
        rtde_receive = self.lib[0]
        try:
            self.receive = rtde_receive.RTDEReceiveInterface(self.host, self.state_hz, rt_priority=self.rt_priority)
        except RuntimeError as err:
            self._failed("receive", now, err)
            return
        self.last_new_state = time.monotonic()
        self.report("connected", interface="receive")

    def _robot_ready(self) -> bool:
        s = self.state
        return (s is not None and s["robot_mode"] == RobotMode.RUNNING
                and s["safety_mode"] in (SafetyMode.NORMAL, SafetyMode.REDUCED))

    def _connect_others(self, now: float) -> None:
        _, rtde_io, rtde_control, dashboard_client = self.lib
        if self.receive is None:
            return
        if self.dashboard is None and self._due("dashboard", now):
            try:
                client = dashboard_client.DashboardClient(self.host, self.dashboard_port)
                client.connect()
                self.dashboard = client
                self.report("connected", interface="dashboard")
            except RuntimeError as err:
                self._failed("dashboard", now, err)
        if self.io is None and not self.link_down and self._due("io", now):
            try:
                self.io = rtde_io.RTDEIOInterface(self.host)
                self.report("connected", interface="io")
            except RuntimeError as err:
                self._failed("io", now, err)
        if self.control is None and not self.link_down and self._robot_ready() and self._due("control", now):
            flags = rtde_control.RTDEControlInterface.Flags
            value = int(flags.FLAG_UPLOAD_SCRIPT)
            if self.remote_control_check is False:
                value |= int(flags.FLAG_DISABLE_REMOTE_CONTROL_CHECK)
            try:
                self.control = rtde_control.RTDEControlInterface(self.host, -1.0, value,
                                                                 rt_priority=self.rt_priority)
                self.report("connected", interface="control")
                if self.watchdog_hz:
                    self.control.setWatchdog(self.watchdog_hz)
            except RuntimeError as err:
                self._failed("control", now, err)
                if self.retired and "already in use" in str(err):
                    # ur_rtde reconnected a retired control interface by itself and it holds the RTDE input
                    # registers: only the end of this process frees them, so the supervisor starts a fresh child
                    raise RuntimeError("a retired control interface holds the RTDE input registers") from err

    def _disconnect(self) -> None:
        """Disconnect every client; side by side, as each ur_rtde disconnect waits half a second without the GIL."""
        clients = [c for c in (self.control, self.io, self.receive, self.dashboard) if c is not None]
        threads = [threading.Thread(target=_quietly_disconnect, args=(c,), daemon=True) for c in clients]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(5.0)

    # ---- state ---------------------------------------------------------------------------------------------

    def _poll_state(self, now: float) -> None:
        r = self.receive
        connected = r.isConnected()
        if connected and now - self.last_new_state <= self.reconnect_after_s:
            self._publish(r)
            return
        if not self.link_down:
            self.link_down = True
            self.report("disconnected", interface="receive",
                        reason="receive thread ended" if not connected else
                        f"no new state for {now - self.last_new_state:.2f} s")
            self._drop_control()
            self._drop_io()
        # ur_rtde's getters and reconnect() are touched again only once a pure-Python probe sees the stream: its
        # reconnect() waits for data without a deadline, and reading a receive thread that is tearing down is unsafe
        if not self._due("probe", now) or not _stream_alive(self.host):
            self.retry_at["probe"] = now + 0.2
            return
        if connected:
            # ur_rtde's receive thread outlived the gap (< 2.5 s): it is getting data again by itself
            self._publish(r)
            if time.monotonic() - self.last_new_state <= self.reconnect_after_s:
                self.link_down = False
                self.report("reconnected", interface="receive", how="stream resumed")
            return
        self.beat()
        try:
            r.reconnect()
        except RuntimeError as err:
            self._failed("receive", now, err)
            return
        self.last_new_state = time.monotonic()
        self.link_down = False
        self.report("reconnected", interface="receive", how="reconnect")

    def _drop_control(self) -> None:
        """The state stream is gone: disconnect the control interface before ur_rtde's own reconnect starts (that
        path has crashed the process), which also stops the script, so the arm halts. It is connected again, and
        the script uploaded, once the link is back and a command needs it."""
        control, self.control = self.control, None
        if control is None:
            return
        self.beat()
        _quietly_disconnect(control)             # up to 2.5 s while the stream is stalled
        self.retired.append(control)             # ur_rtde's destructor is slow: left for the process's exit
        self.restarting_since = None
        self.report("disconnected", interface="control", reason="the state stream is down")

    def _drop_io(self) -> None:
        """The state stream is gone: the IO interface's connection to the same controller is presumed gone too.
        ur_rtde's IO writes into a dead socket report success (printing "write: Broken pipe"), so slider writes
        would be lost without a word; it is connected afresh once the link is back, and slider writes wait for it."""
        io, self.io = self.io, None
        if io is None:
            return
        threading.Thread(target=_quietly_disconnect, args=(io,), daemon=True).start()
        self.retired.append(io)
        self.report("disconnected", interface="io", reason="the state stream is down")

    def _publish(self, r: Any) -> None:
        timestamp = r.getTimestamp()
        if timestamp == self.last_timestamp:
            return
        received = time.monotonic()
        status = r.getRobotStatus()
        state = {"timestamp": timestamp, "q": r.getActualQ(), "qd": r.getActualQd(), "tcp": r.getActualTCPPose(),
                 "tcp_speed": r.getActualTCPSpeed(), "safety_mode": r.getSafetyMode(),
                 "robot_mode": r.getRobotMode(), "runtime_state": r.getRuntimeState(),
                 "fraction": r.getTargetSpeedFraction(), "scaling": r.getSpeedScaling(),
                 "program": bool(int(status) & RobotStatusBits.PROGRAM_RUNNING)}
        self.last_timestamp = timestamp
        self.last_new_state = received
        self.state = state
        v = self.shared
        v[_SEQ] += 1
        v[_TIMESTAMP], v[_RECEIVED] = timestamp, received
        v[_Q:_Q + 6], v[_QD:_QD + 6] = state["q"], state["qd"]
        v[_TCP:_TCP + 6], v[_TCP_SPEED:_TCP_SPEED + 6] = state["tcp"], state["tcp_speed"]
        v[_SAFETY], v[_ROBOT], v[_RUNTIME] = state["safety_mode"], state["robot_mode"], state["runtime_state"]
        v[_FRACTION], v[_SCALING], v[_PROGRAM] = state["fraction"], state["scaling"], float(state["program"])
        v[_SEQ] += 1

    # ---- commands ------------------------------------------------------------------------------------------

    def _take_commands(self) -> bool:
        """Wait for commands until the next state poll; False when the parent asked to close."""
        try:
            batch = [self.commands.get(timeout=self.period_s)]
        except queue.Empty:
            return True
        while True:
            try:
                batch.append(self.commands.get_nowait())
            except queue.Empty:
                break
        if any(c[0] == "close" for c in batch):
            return False
        self.pending, dropped = _collapse(self.pending + batch)
        for name, ident, args, enqueued in dropped:
            self.report("command", id=ident, name=name, args=list(args), t_enqueued=enqueued, t_sent=None,
                        t_done=time.monotonic(), ok=False, note="superseded")
        return True

    def _run_pending(self, now: float) -> None:
        waiting: list[Command] = []
        for command in self.pending:
            if not self._execute(command, now):
                waiting.append(command)
        self.pending = waiting

    def _execute(self, command: Command, now: float) -> bool:
        """Run one command; False if it must wait (the control script is restarting)."""
        name, ident, args, enqueued = command
        sent = time.monotonic()
        valid_until = args[0] if name == "kick_watchdog" else args[3] if name == "speed_j" else None
        if valid_until is not None and sent > valid_until:
            self.report("command", id=ident, name=name, args=list(args), t_enqueued=enqueued, t_sent=None,
                        t_done=sent, ok=False, note="expired" if name == "kick_watchdog" else "no valid kick")
            return True
        try:
            if name == "set_speed_fraction":
                if self.io is None and now - enqueued < 10.0:
                    return False                  # kept: sent once the IO interface is (back) up
                ok = self._io().setSpeedSlider(args[0])
            elif name == "unlock_protective_stop":
                self._dashboard().unlockProtectiveStop()
                ok = True
            else:
                if name == "set_watchdog":
                    self.watchdog_hz = args[0]    # armed again whenever the script (re)starts
                running = self.control is not None and self.control.isProgramRunning()
                if not running and name in _STOPS and not self._robot_moving():
                    # nothing to stop: the script (and so the arm) already stopped; do not start it for this
                    self.report("command", id=ident, name=name, args=list(args), t_enqueued=enqueued,
                                t_sent=None, t_done=time.monotonic(), ok=True, note="arm at standstill")
                    return True
                if name == "kick_watchdog" and self.control is not None and self._paused():
                    control = self.control    # a paused script (a Safeguard Stop) keeps its watchdog: feed it
                else:
                    control = self._control_ready(now)
                if control is None:
                    restarting = self.restarting_since is not None and now - self.restarting_since < 5.0
                    connecting = (self.control is None and not self.link_down and self._robot_ready()
                                  and now - enqueued < 10.0)
                    if restarting or connecting:
                        return False              # kept: sent once the script runs
                    raise RuntimeError("the control script is not running and cannot be started now")
                if name == "protective_stop":
                    ok = control.triggerProtectiveStop()
                elif name == "stop":
                    control.stopJ(args[0], True)
                    ok = True
                elif name == "speed_j":
                    ok = control.speedJ(*args[:3])
                elif name == "set_watchdog":
                    ok = control.setWatchdog(args[0])
                elif name == "kick_watchdog":
                    ok = control.kickWatchdog()
                else:
                    raise RuntimeError(f"unknown command {name!r}")
        except RuntimeError as err:
            self.report("command", id=ident, name=name, args=list(args), t_enqueued=enqueued, t_sent=sent,
                        t_done=time.monotonic(), ok=False, error=str(err))
            return True
        self.report("command", id=ident, name=name, args=list(args), t_enqueued=enqueued, t_sent=sent,
                    t_done=time.monotonic(), ok=bool(ok))
        return True

    def _paused(self) -> bool:
        s = self.state
        return s is not None and s["runtime_state"] in (RuntimeState.PAUSING, RuntimeState.PAUSED)

    def _robot_moving(self) -> bool:
        s = self.state
        return s is not None and max(abs(v) for v in s["qd"]) > 1e-4

    def _io(self) -> Any:
        if self.io is None:
            raise RuntimeError("the IO interface is not connected")
        return self.io

    def _dashboard(self) -> Any:
        if self.dashboard is None:
            raise RuntimeError("the dashboard is not connected")
        return self.dashboard

    def _control_ready(self, now: float) -> Any:
        """The control interface with its script running; starts the script if it is not (None meanwhile)."""
        control = self.control
        if control is None:
            return None
        if control.isProgramRunning():
            if self.restarting_since is not None:
                self.restarting_since = None
                if self.watchdog_hz:
                    control.setWatchdog(self.watchdog_hz)
                self.report("script_restarted")
            return control
        if not self._robot_ready() or self.state["runtime_state"] != RuntimeState.STOPPED:
            # ur_rtde sees a pause before the state polled here does: a paused script resumes by itself, and a new
            # upload would end it, so only a script that the polled state shows stopped is uploaded again
            return None
        if self.restarting_since is None or now - self.restarting_since >= 5.0:
            self.restarting_since = now
            control.reuploadScript()
        return None


def _collapse(commands: list[Command]) -> tuple[list[Command], list[Command]]:
    """(kept, superseded): the last speedJ, the last slider write, one kick; no speedJ before a stop."""
    last_stop = max((i for i, c in enumerate(commands) if c[0] in _STOPS), default=-1)
    latest = {name: max((i for i, c in enumerate(commands) if c[0] == name), default=-1)
              for name in ("speed_j", "set_speed_fraction", "kick_watchdog")}
    keep: list[Command] = []
    dropped: list[Command] = []
    for i, c in enumerate(commands):
        superseded = (c[0] in latest and i != latest[c[0]]) or (c[0] in _MOTION and i < last_stop)
        (dropped if superseded else keep).append(c)
    return keep, dropped


def _quietly_disconnect(client: Any) -> None:
    try:
        client.disconnect()
    except RuntimeError:
        pass


def _stream_alive(host: str) -> bool:
    """True if the controller at `host` streams RTDE data right now (a short pure-Python probe)."""
    probe = RtdeSubscriber(host, fields=("timestamp",), timeout_s=0.3)
    try:
        probe.start()
        probe.wait_for_sample(0.3)
        return True
    except HilError:
        return False
    finally:
        probe.close()
