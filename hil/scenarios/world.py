"""The emulated world the scenarios play in, brought up as a user brings up the rig, and taken down again.

`World.start()`:
1. the UR controller emulator in its own process on its own loopback address, logging every command's arrival and
   the arm's state (JSON lines), with the arm placed at the motion's home; with a CAN stop channel, the safety I/O
   module in the same process, its outputs wired to the controller's safety inputs, behind an emulated slcan
   adapter, the bus recorded to `can.log`;
2. `RobotLink` (ur_rtde in its child process) connected to it; with a CAN stop channel, the host's
   `SafetyChannel` on python-can's slcan backend at the adapter's pty, the module checked and started;
3. the six radar modules in a child process (`ModuleProcess`) whose scene clock is shared and whose ring rides on
   the UR emulator's arm (`FollowRobot`: the child follows the arm's joint state over RTDE, and the radars see the
   arm's links too), logging the last byte of every frame;
4. the emulated rig around them (`EmulatedRig`: sequencer, hub, USB) and `Rig.boot()`, one module at a time;
5. each slot's cfg validated and sent over its CLI (it ends with `sensorStart`), each data port opened;
6. the safety path (`SafetyPath` over `Supervisor.for_board`, its `DecisionLog`), reading the data ports on its own
   thread;
7. the arm's work (`ArmMotion`), scaled by the slider the path sets;
8. the interpreter tuned for the path (`hil.realtime.path_process`'s switch interval; the automatic garbage
   collection off, the path runs the young generations itself; put back by `close()`).

Scheduling follows the safety config's `[realtime]` plan (`hil.realtime`): the path's thread real-time, the rest of
this process (every thread started by the world inherits the caller's policy), the link's child and the two
emulator processes raised among the normal tasks; `realtime()` says what each got.
The link asks for `STATE_HZ` robot states a second, not the controller's 500.

`World.play(scenario)` resets the world (faults lifted, the idle scene, the path back in NORMAL: after a stop that
takes the path's own resume, the clear hold and the robot's unlock delay) and plays one scenario: its scene from a
fresh `t0`, its faults at their times, a progress line while it runs. It returns a `Recording`: the time window,
where every log is, the faults as injected. The world knows how to run things, not how to judge them.
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import serial

from hil.bringup import BootReport, Rig
from hil.can.host import SafetyChannel, open_bus
from hil.emulation.rig import EmulatedRig
from hil.errors import BringUpError, HilError
from hil.faults import Injected
from hil.logfiles import remove_log
from hil.radar.console import RadarCli
from hil.radar.emulator.host import FollowRobot, ModuleProcess
from hil.radar.frames import FrameDecoder
from hil.radar.port import DATA_BAUD, open_serial
from hil.realtime import path_process, process_policy
from hil.rig import RigDescription
from hil.robot.emulator.process import EmulatorProcess
from hil.robot.kinematics import arm_for_series
from hil.robot.link import RobotLink
from hil.robot.modes import SafetyMode
from hil.safety.commands import Mode
from hil.safety.config import STOP_CHANNELS, SafetyConfig, load_safety_config
from hil.safety.decisions import DecisionLog, log_header
from hil.safety.path import SafetyPath
from hil.safety.supervisor import Supervisor
from hil.scenarios.catalog import Fault, Scenario
from hil.scenarios.motion import ArmMotion, home, waypoints
from hil.scenes.catalog import make_scene
from hil.scenes.scene import Scene

Progress = Callable[[str], None]

#: A state line every N controller periods in the UR emulator's log: 125 Hz, every 8 ms, on both series (the arm
#: moves 2 mm between lines at its working speed, a running person 2 cm).
LOG_DECIMATION = {"e": 4, "cb3": 1}
#: Once the world is up, what exists lives until it closes (`gc.freeze`), and the automatic collection is off: the
#: path collects the young generations on its own thread (`SafetyPath(collect_garbage=True)`). A full collection
#: paused the path for up to 100 ms, and a young one on a preempted normal-priority thread for 142 ms.
#: How long the path may take to be back in NORMAL between scenarios: a stop's unlock delay, the clear hold, the
#: link reconnecting after a link-loss scenario.
SETTLE_TIMEOUT_S = 30.0
#: Robot states a second the link asks for: the path allows a state 100 ms of age and stitches each frame with the
#: state of its chirps; 125 Hz (every 8 ms, 8 mm of arm motion at 1 m/s) is plenty and a quarter of the work.
STATE_HZ = 125.0
#: What the radars see between scenarios: someone walking beyond the guarded range.
IDLE_SCENE = "cell_far_walker"
READY_TIMEOUT_S = 30.0
#: How long the CAN channel may take to open an adapter plugged back in (its version query takes up to 1 s).
CAN_REOPEN_TIMEOUT_S = 5.0


class RobotEmulator(Protocol):
    """What the world asks of the UR emulator, in a process of its own here or on an emulated place's bench host."""

    @property
    def host(self) -> str: ...

    @property
    def pid(self) -> int | None: ...

    def inject(self, name: str, /, **params: Any) -> Injected: ...

    def stop(self) -> None: ...


class ModuleEmulators(Protocol):
    """What the world asks of the emulated radar modules, wherever they run."""

    scene: Scene

    @property
    def pid(self) -> int | None: ...

    def set_scene(self, scene: Scene) -> None: ...

    def inject(self, name: str, /, *, slot: int, **params: Any) -> Injected: ...

    def clear(self, slot: int | None = None) -> None: ...

    def close(self) -> None: ...


@dataclass
class InjectedFault:
    """A fault as it was injected: the plan and the monotonic time of the injection."""

    fault: Fault
    t: float


@dataclass
class Recording:
    """One scenario as played: its window (monotonic s; `t0` is also the scene's clock origin) and the logs."""

    scenario: Scenario
    scene: Scene
    t0: float
    t_end: float
    decision_log: Path
    ur_log: Path
    frame_log: Path
    faults: list[InjectedFault] = field(default_factory=list)
    frames: dict[int, int] = field(default_factory=dict)          # frames each reader delivered in the window
    can_log: Path | None = None                                   # the CAN bus, with a CAN stop channel


#: How messy the sensor a scenario plays against is ("real" or "ideal", `hil.scenes.realism`): the realistic one,
#: calibrated against recordings of a real IWR6843AOP (docs/guides/emulator-calibration.md).
WORLD_REALISM = "real"


class World:
    """One emulated rig, robot and safety path, brought up once and reused by every scenario."""

    def __init__(self, description: RigDescription, out_dir: str | Path, *, config: SafetyConfig | None = None,
                 series: str | None = None, unlock_after_s: float | None = None, stop_channel: str | None = "both",
                 progress: Progress | None = None, verbose: bool = False, realism: str = "") -> None:
        if not description.emulated:
            raise BringUpError("the scenarios need the emulated rig (ground truth, fault injection)",
                               where=str(description.path))
        if stop_channel is not None and stop_channel not in STOP_CHANNELS:
            raise BringUpError(f"the stop channel must be one of {', '.join(STOP_CHANNELS)}, got {stop_channel!r}",
                               where="scenario world")
        config = config or load_safety_config()
        if stop_channel is not None:            # None: the configuration's own `[stop] channel`
            config = replace(config, stop=replace(config.stop, channel=stop_channel))
        if config.stop.can and description.can is None:
            raise BringUpError(f"the stop channel {config.stop.channel!r} needs the rig's [can] section",
                               where=str(description.path))
        self.description = description
        self.realism = realism or WORLD_REALISM
        self.board = description.board
        self.out_dir = Path(out_dir)
        self.config = config
        self.series = series or description.robot.series
        self.arm = arm_for_series(self.series)
        self.unlock_after_s = unlock_after_s
        self.say = progress or (lambda line: None)
        self.ur_log = self.out_dir / "ur_emulator.jsonl"
        self.frame_log = self.out_dir / "radar_frames.jsonl"
        self.decision_log = self.out_dir / "decisions.jsonl"
        self.can_log = self.out_dir / "can.log" if self.config.stop.can else None
        self.emulator: RobotEmulator | None = None
        self._ur: EmulatorProcess | None = None            # the local UR emulator (its CAN network, arm placement)
        self.link: RobotLink | None = None
        self.verbose = verbose                       # ur_rtde's own prints passed on as they come, not only counted
        self.ur_rtde_output: dict[str, int] = {}     # what ur_rtde printed, by line (`RobotLink.ur_rtde_output`)
        self.safety_io: SafetyChannel | None = None
        self.modules: ModuleEmulators | None = None
        self.rig: Rig | None = None
        self.boot: BootReport | None = None
        self.clis: dict[int, RadarCli] = {}
        self.data_ports: dict[int, serial.SerialBase] = {}  # each slot's open data port (pyserial)
        self.decoders: dict[int, FrameDecoder] = {}          # and its decoder, kept across path restarts
        self.path: SafetyPath | None = None
        self.motion: ArmMotion | None = None
        self.started_at: float | None = None
        self._scheduling: ExitStack | None = None
        self._gc_enabled: bool | None = None
        self._can_faulted = False

    # -- bring-up ------------------------------------------------------------------------------------------------

    def start(self) -> World:
        """Bring everything up (see the module docstring); on failure what came up is taken down again."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        for log in (self.ur_log, self.frame_log, self.can_log):
            if log is not None:
                remove_log(log)
        self.started_at = time.monotonic()
        self._scheduling = ExitStack()                                # threads started now inherit it
        self._scheduling.enter_context(path_process(self.config.realtime.policy("path_process")))
        try:
            self._start_robot()
            self._start_ring()
            self._start_path()
        except BaseException:
            self.close()
            raise
        gc.collect()
        gc.freeze()
        self._gc_enabled = gc.isenabled()
        gc.disable()
        return self

    def _start_robot(self) -> None:
        rt = self.config.realtime
        can = self.description.can if self.config.stop.can else None
        ur = EmulatorProcess(series=self.series, log_path=self.ur_log,
                             log_decimation=LOG_DECIMATION.get(self.series, 1),
                             unlock_after_s=self.unlock_after_s, realtime=rt.emulators,
                             can=can is not None, can_log=self.can_log,
                             can_timing=(can.params.sct_ms, can.params.srvt_ms) if can else None,
                             log_limits=self.description.logging).start()
        self.emulator = self._ur = ur
        ur.set_q(home(self.arm).tolist())
        self.say(f"UR emulator ({self.arm.name}) on {ur.host}; arm at home")
        self.link = RobotLink(ur.host, series=self.series, state_hz=STATE_HZ, realtime=rt.link,
                              verbose_output=self.verbose)
        self.link.start()
        self.link.wait_for_state(timeout_s=READY_TIMEOUT_S)
        self.say(f"robot link up (ur_rtde in process {self.link.child_pid})")
        if can is not None:
            assert ur.can_channel is not None
            channel = ur.can_channel
            self.safety_io = SafetyChannel(open_bus(can, channel), can, realtime=rt.policy("path"),
                                           reopen=lambda: open_bus(can, channel))
            found = self.safety_io.bring_up(timeout_s=READY_TIMEOUT_S)
            self.say(f"CAN safety channel up: module node {can.params.module_node_id} (vendor "
                     f"0x{found['vendor id']:08X}, product 0x{found['product code']:08X}) on "
                     f"{can.interface}:{self.emulator.can_channel}, SCT {can.params.sct_ms} ms")
    def _start_ring(self) -> None:
        e = self.description.emulation
        assert self.emulator is not None
        self.modules = ModuleProcess(
            [s.index for s in self.board.slots], board=self.board,
            scene=make_scene(IDLE_SCENE, realism=self.realism),
            firmware=self.description.radar_firmware, boot_delay_s=e.enumeration_delay_s + e.boot_delay_s,
            wire_pacing=e.wire_pacing, pose=FollowRobot(self.emulator.host, self.series),
            frame_log_path=self.frame_log, realtime=self.config.realtime.emulators,
            log_limits=self.description.logging)
        emulated = EmulatedRig(self.description, host=self.modules)
        self.rig = Rig(self.description, emulated.devices, emulator=emulated)
        self.boot = self.rig.boot(on_slot=lambda r: self.say(r.line()))
        if not self.boot.ok:
            broken = "; ".join(s.line() for s in self.boot.slots if not s.ok)
            raise BringUpError(f"the ring did not come up: {broken}")
        for slot in self.board.slots:
            cli = self.rig.cli(slot.index)
            self.clis[slot.index] = cli
            cli.configure(slot.cfg)
            self.say(f"slot {slot.index}: {slot.cfg.name} validated, sent, sensor started")
        for slot in self.board.slots:
            report = self.boot.slot(slot.index)
            assert report.data is not None
            name = f"slot {slot.index} data"
            self.data_ports[slot.index] = open_serial(report.data, DATA_BAUD, timeout_s=0, name=name)
            self.decoders[slot.index] = FrameDecoder(name=name)

    def _start_path(self) -> None:
        self._new_path()
        assert self.link is not None
        self.motion = ArmMotion(self.link, waypoints(self.arm)).start()
        self.say("safety path started, arm moving on its path")

    def _new_path(self) -> None:
        assert self.link is not None
        supervisor = Supervisor.for_board(self.board, self.arm, self.config)
        path = SafetyPath(supervisor, self.link, safety_io=self.safety_io,
                          log=DecisionLog(self.decision_log, log_header(supervisor), self.description.logging),
                          realtime=self.config.realtime.policy("path"), collect_garbage=True)
        for slot, port in self.data_ports.items():
            path.attach_port(slot, port, decoder=self.decoders[slot])
        self.path = path.start()

    def restart_path(self, config: SafetyConfig | None = None, *, log_name: str = "decisions") -> None:
        """Replace the safety path by a fresh one: a new supervisor (with `config`, else the world's) and a new
        decision log `<log_name>.jsonl`. Meanwhile the controller's watchdog stops the arm (nobody kicks it); the
        new path holds it until every radar and the robot have reported."""
        assert self.path is not None
        self.path.stop()
        self.path = None
        if config is not None:             # on the channels this world was brought up with
            self.config = replace(config, stop=replace(config.stop, channel=self.config.stop.channel))
        self.decision_log = self.out_dir / f"{log_name}.jsonl"
        self._new_path()
        self.say(f"safety path restarted ({self.config.source}), decisions in {self.decision_log.name}")

    def realtime(self) -> dict[str, str]:
        """What each role runs with ("SCHED_FIFO 80", "SCHED_OTHER (... not permitted)"), read back from the OS."""
        return {"path": (self.path.realtime_applied if self.path is not None else None) or "not running",
                "path_process": process_policy(os.getpid()),
                "link_child": process_policy(self.link.child_pid if self.link is not None else None),
                "ur_emulator": process_policy(self.emulator.pid if self.emulator is not None else None),
                "radar_emulator": process_policy(self.modules.pid if self.modules is not None else None)}

    # -- scenarios -------------------------------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        assert self.path is not None
        return self.path.supervisor.mode

    def settle(self, timeout_s: float = SETTLE_TIMEOUT_S) -> None:
        """Lift every fault, show the idle scene and wait until the path runs the arm in NORMAL again. A person the
        restart interlock holds (one the last scene left standing still near the arm) is cleared by the operator's
        reset: the world has taken everyone out of the cell, as the operator of a manual-restart cell sees."""
        assert self.modules is not None and self.link is not None and self.path is not None
        self._idle()
        began = time.monotonic()
        deadline = began + timeout_s
        said = reset_at = 0.0
        while True:
            self._check_running()
            state = self.link.state()
            if (self.mode is Mode.NORMAL and state is not None and not self.link.is_stale()
                    and state.safety_mode == SafetyMode.NORMAL and state.speed_fraction >= 1.0):
                if time.monotonic() - began > 0.5:
                    self.say(f"back in NORMAL after {time.monotonic() - began:.1f} s")
                return
            now = time.monotonic()
            if self.path.supervisor.assessor.interlock.held and now - reset_at >= 1.0:
                self.path.request_reset("scenario world: the idle scene has nobody in the cell")
                reset_at = now
            if now > deadline:
                can = f"; the CAN channel: {self.safety_io.describe()}" if self.safety_io is not None else ""
                raise HilError(f"the path did not return to NORMAL within {timeout_s:.0f} s: "
                               f"{self.path.supervisor.reason}{can}", where="scenario world")
            if now - said >= 1.0:
                self.say(f"settling: {self.mode.value}, {self.path.supervisor.reason}")
                said = now
            time.sleep(0.02)

    def _idle(self) -> None:
        assert self.modules is not None
        self.modules.clear()
        self.modules.set_scene(make_scene(IDLE_SCENE, realism=self.realism))
        if self._can_faulted and self._ur is not None and self.safety_io is not None:
            self._ur.can_clear()       # an unplugged adapter plugged back in: the channel reopens its port
            end = time.monotonic() + CAN_REOPEN_TIMEOUT_S
            while self.safety_io.error is not None and time.monotonic() < end:
                time.sleep(0.02)
            self.safety_io.recover()        # NMT start after a module reset; the path's resume asks for the reset
            self._can_faulted = False

    def play(self, scenario: Scenario, progress: Progress | None = None) -> Recording:
        """Reset the world, play `scenario` for its duration, and return what was recorded."""
        assert self.modules is not None and self.emulator is not None and self.path is not None
        say = progress or self.say
        self.settle()
        frames_before = {s: d.counters.frames for s, d in self.decoders.items()}
        scene = make_scene(scenario.scene, t0=time.monotonic(), realism=self.realism)
        self.modules.set_scene(scene)
        t0 = scene.t0
        recording = Recording(scenario, scene, t0, t0, self.decision_log, self.ur_log, self.frame_log,
                              can_log=self.can_log)
        pending = sorted(scenario.faults, key=lambda f: f.at_s)
        end = t0 + scenario.duration_s
        said = 0.0
        while (now := time.monotonic()) < end:
            self._check_running()
            while pending and now - t0 >= pending[0].at_s:
                fault = pending.pop(0)
                recording.faults.append(InjectedFault(fault, self._inject(fault)))
                say(f"  t={time.monotonic() - t0:5.2f} s  fault: {fault.describe()}")
            if now - said >= 0.5:
                said = now
                say(self._progress_line(scenario, now - t0))
            wake = min(end, t0 + pending[0].at_s if pending else end)
            time.sleep(max(0.0, min(0.05, wake - time.monotonic())))
        recording.t_end = time.monotonic()
        recording.frames = {s: d.counters.frames - frames_before[s] for s, d in self.decoders.items()}
        self._idle()                # the path can start its way back to NORMAL while the recording is judged
        return recording

    def _inject(self, fault: Fault) -> float:
        """Inject `fault` now; returns when (monotonic, just before the request went out)."""
        assert self.modules is not None and self.emulator is not None
        t = time.monotonic()
        if fault.target == "path":
            assert self.path is not None
            getattr(self.path, fault.name)(**fault.params)
        elif fault.target == "radar":
            for slot in fault.slots:
                self.modules.inject(fault.name, slot=slot, **fault.params)
        elif fault.target == "can":
            if self.safety_io is None or self._ur is None:
                raise HilError(f"{fault.describe()} needs the CAN stop channel (this world runs "
                               f"{self.config.stop.channel!r})", where="scenario world")
            self._ur.can_fault(fault.name, **fault.params)
            self._can_faulted = True
        else:
            self.emulator.inject(fault.name, **fault.params)
        return t

    def _progress_line(self, scenario: Scenario, t: float) -> str:
        assert self.path is not None and self.modules is not None
        sup = self.path.supervisor
        people = self.modules.scene.people_at(t)
        nearest = min((float(p.centre[0] ** 2 + p.centre[1] ** 2) ** 0.5 for p in people), default=None)
        where = f"person {nearest:4.1f} m from the base" if nearest is not None else "nobody"
        return (f"  t={t:5.2f} s / {scenario.duration_s:.0f} s  {sup.mode.value:<7} slider {sup.speed_fraction:4.2f}"
                f"  {where}  ({sup.reason})")

    def _check_running(self) -> None:
        assert self.path is not None
        if self.path.error is not None:
            raise HilError(f"the safety path's thread ended: {self.path.error!r}", where="scenario world")

    # -- take-down -------------------------------------------------------------------------------------------------

    def close(self) -> None:
        """Take everything down, the arm's motion and the path first; safe to call after a failed start."""
        if self.motion is not None:
            self.motion.close()
        if self.path is not None:
            self.path.stop()
        for port in self.data_ports.values():
            port.close()
        for cli in self.clis.values():
            cli.close()
        if self.rig is not None:
            self.rig.close()
        if self.modules is not None:
            self.modules.close()
        if self.safety_io is not None:
            self.safety_io.close()
        if self.link is not None:
            self.link.close()
            for text, n in self.link.ur_rtde_output().items():
                self.ur_rtde_output[text] = self.ur_rtde_output.get(text, 0) + n
        if self.emulator is not None:
            self.emulator.stop()
        self.motion = self.path = self.rig = self.modules = self.link = self.emulator = self._ur = self.safety_io = None
        self.data_ports, self.decoders, self.clis = {}, {}, {}
        if self._scheduling is not None:
            self._scheduling.close()
            self._scheduling = None
        if self._gc_enabled is not None:
            gc.unfreeze()
            if self._gc_enabled:
                gc.enable()
            self._gc_enabled = None

    def __enter__(self) -> World:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
