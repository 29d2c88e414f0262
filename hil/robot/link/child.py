"""The child side of the robot link: the process that owns ur_rtde's receive, IO, control and dashboard clients.

The child reads the state at the controller rate and publishes each new snapshot to shared memory (the parent
retries a torn read, then keeps its last good snapshot). It takes commands from the queue as they come (waiting on
the queue between state polls, so a command is sent at once), newest first where only the newest matters: speedJ
and slider writes collapse to the last one, and a stop or protective stop drops the speedJ commands queued before
it. A speedJ carries the last watchdog kick's `valid_until` and is dropped after it: every command feeds the
controller's watchdog, and motion must not keep it fed for a safety path that stopped kicking. Each command is
reported back with the times it was enqueued, sent and answered. The child connects the control interface only
when the robot can run its script (normal safety mode, running), uploads the script again when a command needs it
(after a protective stop and its unlock, a watchdog stop, a reconnect) and re-arms the watchdog it was given (a
child that replaces a dead one arms it too).

Dead links: when no new state has come for `reconnect_after_s`, or ur_rtde's receive thread died (it does after
2.5 s without data), the child reconnects. If a control interface it dropped comes back by itself and keeps the
RTDE input registers (the controller then refuses a new one), the child exits so that they are freed. The IO
interface is connected afresh after a dead link (its writes into a dead socket report success), slider writes wait
for it, and the last slider write sent before the link was seen dead is sent again on it: it may have gone into the
dead socket between the drop and its discovery. The parent's supervisor replaces a child that exits or stops beating.
"""

from __future__ import annotations

import faulthandler
import importlib
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable
from multiprocessing.queues import Queue
from types import ModuleType
from typing import Any

from hil.errors import HilError
from hil.realtime import ThreadPolicy
from hil.robot.link.output import OutputCapture
from hil.robot.link.protocol import CLOSE, ChildConfig, Command, LinkEvent, RobotState, Snapshot
from hil.robot.modes import RobotMode, RobotStatusBits, RuntimeState, SafetyMode
from hil.robot.subscriber import RtdeSubscriber

_MOTION = ("speed_j",)
_STOPS = ("protective_stop", "stop")


def run_child(config: ChildConfig, commands: Queue[Command], events: Queue[LinkEvent], snapshot: Snapshot) -> None:
    """The child process's entry point (the parent starts it with the spawn method); ends the process."""
    child = LinkChild(config, commands, events, snapshot)
    # ur_rtde's prints (fd 1 and 2, from its own threads) are counted and reported, the rest passes on (`output`)
    child.output = OutputCapture((1, 2), verbose=config.verbose_output).start()
    # a crash inside ur_rtde leaves the Python stack on the real stderr, whatever became of the filter
    faulthandler.enable(file=child.output.original_fds[1])
    child.run()


class LinkChild:
    """Runs in the child process: owns the ur_rtde objects."""

    def __init__(self, config: ChildConfig, commands: Queue[Command], events: Queue[LinkEvent],
                 snapshot: Snapshot) -> None:
        self.host = config.host
        self.dashboard_port = config.dashboard_port
        self.reconnect_after_s = config.reconnect_after_s
        controller_hz = 125.0 if config.series == "cb3" else 500.0
        self.state_hz = min(config.state_hz or controller_hz, controller_hz)
        self.period_s = 1.0 / self.state_hz
        self.policy = ThreadPolicy.parse(config.realtime)
        self.rt_priority = self.policy.fifo_priority
        self.remote_control_check = config.remote_control_check
        self.commands, self.events, self.snapshot = commands, events, snapshot
        self.lib: tuple[ModuleType, ...] = ()
        self.receive: Any = None
        self.io: Any = None
        self.control: Any = None
        self.dashboard: Any = None
        self.watchdog_hz: float | None = config.watchdog_hz     # a replaced child arms what its parent was told
        self.pending: list[Command] = []
        self.slider: Command | None = None                       # the last slider write the IO interface took
        self.resent: set[int] = set()
        self.restarting_since: float | None = None
        self.last_timestamp = -1.0
        self.last_new_state = time.monotonic()
        self.retry_at: dict[str, float] = {}
        self.state: RobotState | None = None
        self.link_down = False
        self.retired: list[Any] = []
        self.output: OutputCapture | None = None

    def report(self, kind: str, **detail: Any) -> None:
        self.events.put(LinkEvent(time.monotonic(), kind, detail))

    def beat(self) -> None:
        self.snapshot.beat(time.monotonic())

    def run(self) -> None:
        policy = self.policy.apply("the robot link's child")     # before ur_rtde's threads: they inherit it
        # ur_rtde's extension modules, untyped, loaded in the child alone: they hold the GIL in blocking calls
        self.lib = tuple(importlib.import_module(name)
                         for name in ("rtde_receive", "rtde_io", "rtde_control", "dashboard_client"))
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
            if self.output is not None:         # its last lines read, and how often ur_rtde said what
                self.report("ur_rtde_output", counts=self.output.stop())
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
        return (s is not None and s.robot_mode == RobotMode.RUNNING
                and s.safety_mode in (SafetyMode.NORMAL, SafetyMode.REDUCED))

    def _connect_others(self, now: float) -> None:
        """The dashboard, IO and control clients, each once it is due; only beside a receive interface."""
        if self.receive is None:
            return
        if self.dashboard is None and self._due("dashboard", now):
            self._connect_dashboard(now)
        if self.io is None and not self.link_down and self._due("io", now):
            self._connect_io(now)
        if self.control is None and not self.link_down and self._robot_ready() and self._due("control", now):
            self._connect_control(now)

    def _connect_dashboard(self, now: float) -> None:
        dashboard_client = self.lib[3]
        try:
            client = dashboard_client.DashboardClient(self.host, self.dashboard_port)
            client.connect()
            self.dashboard = client
            self.report("connected", interface="dashboard")
        except RuntimeError as err:
            self._failed("dashboard", now, err)

    def _connect_io(self, now: float) -> None:
        rtde_io = self.lib[1]
        try:
            self.io = rtde_io.RTDEIOInterface(self.host)
            self.report("connected", interface="io")
        except RuntimeError as err:
            self._failed("io", now, err)

    def _connect_control(self, now: float) -> None:
        rtde_control = self.lib[2]
        flags = rtde_control.RTDEControlInterface.Flags
        value = int(flags.FLAG_UPLOAD_SCRIPT)
        if self.remote_control_check is False:
            value |= int(flags.FLAG_DISABLE_REMOTE_CONTROL_CHECK)
        try:
            self.control = rtde_control.RTDEControlInterface(self.host, -1.0, value, rt_priority=self.rt_priority)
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
        if self.slider is not None and not any(c.name == "set_speed_fraction" for c in self.pending):
            # a write sent after the drop and before its discovery reported success and went nowhere
            self.pending.append(self.slider._replace(enqueued=time.monotonic()))
            self.resent.add(self.slider.ident)

    def _publish(self, r: Any) -> None:
        timestamp = r.getTimestamp()
        if timestamp == self.last_timestamp:
            return
        received = time.monotonic()
        status = r.getRobotStatus()
        state = RobotState(
            timestamp=timestamp, received_at=received, q=tuple(r.getActualQ()), qd=tuple(r.getActualQd()),
            tcp_pose=tuple(r.getActualTCPPose()), tcp_speed=tuple(r.getActualTCPSpeed()),
            safety_mode=r.getSafetyMode(), robot_mode=r.getRobotMode(), runtime_state=r.getRuntimeState(),
            speed_fraction=r.getTargetSpeedFraction(), speed_scaling=r.getSpeedScaling(),
            program_running=bool(int(status) & RobotStatusBits.PROGRAM_RUNNING))
        self.last_timestamp = timestamp
        self.last_new_state = received
        self.state = state
        self.snapshot.publish(state)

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
        if any(c.name == CLOSE for c in batch):
            return False
        self.pending, dropped = collapse(self.pending + batch)
        for command in dropped:
            self.resent.discard(command.ident)
            self._report_command(command, None, False, note="superseded")
        return True

    def _report_command(self, command: Command, t_sent: float | None, ok: bool, t_done: float | None = None,
                        **outcome: Any) -> None:
        """A command's `command` event: when it was enqueued, sent (None: never) and answered, and how."""
        self.report("command", id=command.ident, name=command.name, args=list(command.args),
                    t_enqueued=command.enqueued, t_sent=t_sent,
                    t_done=time.monotonic() if t_done is None else t_done, ok=ok, **outcome)

    def _run_pending(self, now: float) -> None:
        waiting: list[Command] = []
        for command in self.pending:
            if not self._execute(command, now):
                waiting.append(command)
        self.pending = waiting

    def _execute(self, command: Command, now: float) -> bool:
        """Run one command; False if it must wait (an interface is connecting, the control script restarting)."""
        name, args = command.name, command.args
        sent = time.monotonic()
        valid_until = args[0] if name == "kick_watchdog" else args[3] if name == "speed_j" else None
        if valid_until is not None and sent > valid_until:
            self._report_command(command, None, False, t_done=sent,
                                 note="expired" if name == "kick_watchdog" else "no valid kick")
            return True
        try:
            if name == "set_speed_fraction":
                if self.io is None and now - command.enqueued < 10.0:
                    return False                  # kept: sent once the IO interface is (back) up
                ok = self._io().setSpeedSlider(args[0])
                self.slider = command
            elif name == "unlock_protective_stop":
                self._dashboard().unlockProtectiveStop()
                ok = True
            else:
                return self._execute_on_control(command, now, sent)
        except RuntimeError as err:
            self._report_command(command, sent, False, error=str(err), **self._again(command))
            return True
        self._report_command(command, sent, bool(ok), **self._again(command))
        return True

    def _again(self, command: Command) -> dict[str, Any]:
        """The note on a command sent a second time (the slider after a dead link), once."""
        if command.ident not in self.resent:
            return {}
        self.resent.discard(command.ident)
        return {"note": "sent again on the reconnected IO interface"}

    def _execute_on_control(self, command: Command, now: float, sent: float) -> bool:
        """A command the control script carries out; False if it must wait for the script. ur_rtde's
        RuntimeError goes to the caller, which reports it."""
        name, args = command.name, command.args
        if name == "set_watchdog":
            self.watchdog_hz = args[0]    # armed again whenever the script (re)starts
        running = self.control is not None and self.control.isProgramRunning()
        if not running and name in _STOPS and not self._robot_moving():
            # nothing to stop: the script (and so the arm) already stopped; do not start it for this
            self._report_command(command, None, True, note="arm at standstill")
            return True
        if name == "kick_watchdog" and self.control is not None and self._paused():
            control = self.control    # a paused script (a Safeguard Stop) keeps its watchdog: feed it
        else:
            control = self._control_ready(now)
        if control is None:
            restarting = self.restarting_since is not None and now - self.restarting_since < 5.0
            connecting = (self.control is None and not self.link_down and self._robot_ready()
                          and now - command.enqueued < 10.0)
            if restarting or connecting:
                return False              # kept: sent once the script runs
            raise RuntimeError("the control script is not running and cannot be started now")
        call = _CONTROL_CALLS.get(name)
        if call is None:
            raise RuntimeError(f"unknown command {name!r}")
        ok = bool(call(control, args))
        if not ok and name in _STOPS and not control.isProgramRunning():
            # ur_rtde gives up on a command whose script ended before carrying it out (a watchdog stop): the
            # program's end brakes the arm, and no stop is left to send
            self._report_command(command, sent, ok, note="script stopped meanwhile")
        else:
            self._report_command(command, sent, ok)
        return True

    def _paused(self) -> bool:
        s = self.state
        return s is not None and s.runtime_state in (RuntimeState.PAUSING, RuntimeState.PAUSED)

    def _robot_moving(self) -> bool:
        s = self.state
        return s is not None and max(abs(v) for v in s.qd) > 1e-4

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
        state = self.state
        if not self._robot_ready() or state is None or state.runtime_state != RuntimeState.STOPPED:
            # ur_rtde sees a pause before the state polled here does: a paused script resumes by itself, and a new
            # upload would end it, so only a script that the polled state shows stopped is uploaded again
            return None
        if self.restarting_since is None or now - self.restarting_since >= 5.0:
            self.restarting_since = now
            control.reuploadScript()
        return None


def _stop_j(control: Any, args: tuple[Any, ...]) -> bool:
    control.stopJ(args[0], True)          # asynchronous: it returns before the arm stands still
    return True


# ur_rtde's control interface call for each command the control script carries out: (control, args) -> ok
_CONTROL_CALLS: dict[str, Callable[[Any, tuple[Any, ...]], Any]] = {
    "protective_stop": lambda control, args: control.triggerProtectiveStop(),
    "stop": _stop_j,
    "speed_j": lambda control, args: control.speedJ(*args[:3]),
    "set_watchdog": lambda control, args: control.setWatchdog(args[0]),
    "kick_watchdog": lambda control, args: control.kickWatchdog(),
}


def collapse(commands: list[Command]) -> tuple[list[Command], list[Command]]:
    """(kept, superseded): the last speedJ, the last slider write, one kick; no speedJ before a stop."""
    last_stop = max((i for i, c in enumerate(commands) if c.name in _STOPS), default=-1)
    latest = {name: max((i for i, c in enumerate(commands) if c.name == name), default=-1)
              for name in ("speed_j", "set_speed_fraction", "kick_watchdog")}
    keep: list[Command] = []
    dropped: list[Command] = []
    for i, c in enumerate(commands):
        superseded = (c.name in latest and i != latest[c.name]) or (c.name in _MOTION and i < last_stop)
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
