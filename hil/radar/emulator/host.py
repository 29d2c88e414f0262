"""Where emulated radar modules live: threads in this process, or a child process the parent drives.

`ModuleHost` is what the emulated boot sequencer switches: `set_power(slot, on)` (on: a fresh pty pair and the banner
after `boot_delay_s`; off: the ptys close), `ports(slot)` (the (cli, data) pty paths while powered, else None),
`inject(name, slot=k, **params)` and `clear(slot)` (the fault protocol of `hil.faults`; names and parameters in
`faults`) and `close()`. `LocalModules` runs the modules
as threads here. `ModuleProcess` runs the same modules in a child process (`hil emulate radar --control`), so six
streaming modules never compete with the caller for its interpreter lock; it speaks JSON lines with the child over
its stdin and stdout (one command, one answer; the protocol is in `hil.commands.radar_emulate`). Both agree on the
scene's clock because scene time counts from a monotonic `t0` handed to the child. Either host can switch to another
scene while the modules run (`set_scene`), and a child can follow a moving arm (`FollowRobot`: it subscribes to the
UR controller's RTDE stream itself, so the ring's pose and the arm's own links come from the same joint state).
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol, cast

import numpy as np

from hil.board import Board, load_board
from hil.errors import DeviceDisconnected, DeviceError, DeviceTimeout, InputError
from hil.faults import Injected
from hil.logfiles import UNLIMITED, LogLimits, RotatingFile
from hil.radar.emulator.framelog import FrameLog, JsonLinesSink, SentFrame
from hil.radar.emulator.module import RadarEmulator
from hil.radar.emulator.replay import recording
from hil.radar.grammar import Firmware
from hil.scenes.bodies import ArmReflector
from hil.scenes.catalog import SCENES, make_scene
from hil.scenes.poses import PoseSource, StaticPose
from hil.scenes.realism import Realism
from hil.scenes.scene import Scene

#: How long the child may take to come up (it imports numpy and builds its modules) and to answer a command.
START_TIMEOUT_S = 60.0
ANSWER_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class FollowRobot:
    """Where a child's ring rides: on the arm of the UR controller at `host` (its RTDE port, `series` e or cb3);
    with `arm_echoes`, the radars also see that arm's links."""

    host: str
    series: str = "e"
    port: int = 30004
    arm_echoes: bool = True


class ModuleHost(Protocol):
    """Where emulated radar modules live; the emulated sequencer switches their power."""

    def set_power(self, slot: int, on: bool) -> None: ...
    def ports(self, slot: int) -> tuple[str, str] | None: ...
    def inject(self, name: str, /, *, slot: int, **params: Any) -> Injected: ...
    def clear(self, slot: int | None = None) -> None: ...
    def close(self) -> None: ...


class LocalModules:
    """Emulated modules as threads in this process, one per slot; all start powered off."""

    def __init__(self, slots: Sequence[int], *, board: Board | None = None, scene: Scene | None = None,
                 firmware: Firmware | str = Firmware.XWR64XX_AOP, boot_delay_s: float = 0.25,
                 wire_pacing: bool = True, pose: PoseSource | None = None, seed: int = 0,
                 frame_log_path: str | Path | None = None, replay_path: str | Path | None = None,
                 arm: ArmReflector | None = None, log_limits: LogLimits = UNLIMITED) -> None:
        self.board = board or load_board()
        self.scene = scene if scene is not None else make_scene("default")
        self.arm = arm                    # the arm's links, shown in every scene these modules see
        if arm is not None:
            self.scene.arm = arm
        for slot in slots:
            if not 0 <= slot < len(self.board.slots):
                raise InputError(f"slot {slot} is not on the board (slots 0..{len(self.board.slots) - 1})")
        replay = recording(replay_path) if replay_path is not None else None
        self._sink = JsonLinesSink(RotatingFile(frame_log_path, log_limits)) if frame_log_path else None
        self.modules = {
            slot: RadarEmulator(slot, board=self.board, scene=self.scene, firmware=firmware,
                                boot_delay_s=boot_delay_s, wire_pacing=wire_pacing, pose=pose, seed=seed,
                                frame_log=FrameLog(slot, sink=self._sink), replay=replay)
            for slot in slots
        }

    def module(self, slot: int) -> RadarEmulator:
        try:
            return self.modules[slot]
        except KeyError:
            raise InputError(f"no emulated module in slot {slot} (slots: {sorted(self.modules)})") from None

    def set_power(self, slot: int, on: bool) -> None:
        self.module(slot).set_power(on)

    def ports(self, slot: int) -> tuple[str, str] | None:
        return self.module(slot).ports()

    def inject(self, name: str, /, *, slot: int, **params: Any) -> Injected:
        return self.module(slot).inject(name, **params)

    def clear(self, slot: int | None = None) -> None:
        """Lift the lasting faults of one module, or of every module."""
        for m in self.modules.values() if slot is None else (self.module(slot),):
            m.clear()

    def sent_frames(self, slot: int, last: int | None = None) -> list[SentFrame]:
        """When each of the module's frames left it (see `framelog`)."""
        return self.module(slot).frame_log.records(last)

    def set_pose(self, pose: PoseSource) -> None:
        """Move the ring: every module takes its pose from `pose` from now on."""
        for m in self.modules.values():
            m.pose = pose

    def set_scene(self, scene: Scene) -> None:
        """Every module shows `scene` from its next frame on (with the arm's links, if these modules have them)."""
        if self.arm is not None:
            scene.arm = self.arm
        self.scene = scene
        for m in self.modules.values():
            m.set_scene(scene)

    def close(self) -> None:
        for m in self.modules.values():
            m.close()
        if self._sink is not None:
            self._sink.close()
            self._sink = None

    def __enter__(self) -> LocalModules:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ModuleProcess:
    """The same modules in a child process running `hil emulate radar --control`, all starting powered off.

    The child runs a named scene (`scene.name` must be in `hil.scenes.catalog.SCENES`) with this process's `t0`, and a
    `StaticPose` or a `FollowRobot` (the child follows that controller's arm itself); anything else cannot cross the
    process boundary and is refused with `InputError`. `scene` here is a copy of what the child shows, for ground
    truth: both are built from the same name and `t0`.
    """

    def __init__(self, slots: Sequence[int], *, board: Board | None = None, scene: Scene | None = None,
                 firmware: Firmware | str = Firmware.XWR64XX_AOP, boot_delay_s: float = 0.25,
                 wire_pacing: bool = True, pose: PoseSource | FollowRobot | None = None, seed: int = 0,
                 frame_log_path: str | Path | None = None, replay_path: str | Path | None = None,
                 realtime: str = "normal", log_limits: LogLimits = UNLIMITED) -> None:
        self.board = board or load_board()
        self.scene = scene if scene is not None else make_scene("default")
        _check_named(self.scene)
        if pose is not None and not isinstance(pose, (StaticPose, FollowRobot)):
            raise InputError("a child process takes a StaticPose or a FollowRobot only")
        self.slots = tuple(slots)
        matrix = (pose if isinstance(pose, StaticPose) else StaticPose()).matrix
        argv = [
            sys.executable, "-m", "hil.cli", "emulate", "radar", "--control", "--unpowered",
            "--slots", ",".join(str(s) for s in self.slots), "--scene", self.scene.name,
            "--t0", repr(self.scene.t0), "--firmware", Firmware(firmware).value,
            "--boot-delay-s", repr(boot_delay_s), "--seed", str(seed), "--board", str(self.board.path),
            "--realism", _realism_name(self.scene),
            "--flange-pose", json.dumps(np.asarray(matrix, float).tolist()),
        ]
        if isinstance(pose, FollowRobot):
            argv += ["--pose-rtde", f"{pose.host}:{pose.port}", "--pose-series", pose.series]
            if not pose.arm_echoes:
                argv.append("--no-arm-echoes")
        if not wire_pacing:
            argv.append("--no-pacing")
        if frame_log_path is not None:
            argv += ["--frame-log", str(frame_log_path), *log_limits.args()]
        if replay_path is not None:
            argv += ["--replay", str(replay_path)]
        if realtime != "normal":
            argv += ["--realtime", realtime]
        self._proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, bufsize=1)
        self._stdin = cast(IO[str], self._proc.stdin)       # stdin=PIPE: always a pipe
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._stderr: list[str] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._pump, args=(self._proc.stdout, self._lines.put), daemon=True).start()
        threading.Thread(target=self._pump, args=(self._proc.stderr, self._stderr.append), daemon=True).start()
        try:
            for _ in self.slots:
                self._answer(START_TIMEOUT_S)
        except DeviceError:
            self.close()
            raise

    @staticmethod
    def _pump(stream, put: Callable[[str | None], None]) -> None:
        try:
            for line in stream:
                put(line)
        except (OSError, ValueError):
            pass                                      # closed under us: the process is going away
        put(None)

    def _answer(self, timeout_s: float) -> dict:
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            raise DeviceTimeout(f"no answer in {timeout_s:.0f} s", where=self._where()) from None
        if line is None:
            self._lines.put(None)
            code = self._proc.wait(timeout=5)
            tail = "".join(self._stderr[-5:]).strip()
            raise DeviceDisconnected(f"the emulator process exited (code {code}){': ' + tail if tail else ''}",
                                     where=self._where())
        return json.loads(line)

    @property
    def pid(self) -> int:
        """The child process's id."""
        return self._proc.pid

    def _where(self) -> str:
        return f"radar emulator process {self._proc.pid}"

    def request(self, cmd: str, **fields: object) -> dict:
        """Send one control command and return its answer; a refused command raises the error it names."""
        with self._lock:
            try:
                self._stdin.write(json.dumps({"cmd": cmd, **fields}) + "\n")
                self._stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass                                  # the answer (none) says why
            answer = self._answer(ANSWER_TIMEOUT_S)
        if not answer.get("ok"):
            kind = InputError if answer.get("kind") == "input" else DeviceError
            raise kind(answer.get("error", "refused"))
        return answer

    def set_power(self, slot: int, on: bool) -> None:
        self.request("power", slot=slot, on=on)

    def ports(self, slot: int) -> tuple[str, str] | None:
        answer = self.request("ports", slot=slot)
        return (answer["cli"], answer["data"]) if answer.get("cli") else None

    def inject(self, name: str, /, *, slot: int, **params: Any) -> Injected:
        return Injected.from_dict(self.request("inject", slot=slot, fault=name, params=params)["injected"])

    def clear(self, slot: int | None = None) -> None:
        self.request("clear", slot=slot)

    def sent_frames(self, slot: int, last: int | None = None) -> list[SentFrame]:
        answer = self.request("frames", slot=slot, last=last)
        return [SentFrame(**r) for r in answer["frames"]]

    def set_pose(self, pose: StaticPose) -> None:
        self.request("pose", matrix=np.asarray(pose.matrix, float).tolist())

    def set_scene(self, scene: Scene) -> None:
        """The child shows the named scene `scene` (its name and `t0` cross) from its modules' next frames on."""
        _check_named(scene)
        self.request("scene", name=scene.name, t0=scene.t0, realism=_realism_name(scene))
        self.scene = scene

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                with self._lock:
                    self._stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                    self._stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            try:
                if stream is not None:
                    stream.close()
            except (OSError, ValueError):
                pass

    def __enter__(self) -> ModuleProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _realism_name(scene: Scene) -> str:
    """How a child process is told the scene's realism: "ideal", or "real" for the defaults (others cannot cross)."""
    if scene.realism is None:
        return "ideal"
    if scene.realism != Realism():
        raise InputError("a child process runs realism 'real' (the defaults) or 'ideal' only, not a custom Realism")
    return "real"


def _check_named(scene: Scene) -> None:
    if scene.name not in SCENES:
        raise InputError(f"a child process can only run a named scene ({', '.join(SCENES)}), not {scene.name!r}")
