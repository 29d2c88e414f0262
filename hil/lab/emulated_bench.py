"""The scenario world through a labgrid place: the emulated bench on one side, the suite on the other.

`EmulatedBench` is what a bench host of an emulated place runs (`hil lab serve RIG --world DIR`): the UR emulator,
the six modules riding its arm (`FollowRobot`, frame log), the emulated rig around them and a `RigServer` serving
it all, plus the `emulation` service the scenarios need and a real bench does not have: one JSON line per request
on a connection, `{"cmd": "scene", "name", "t0"}`, `{"cmd": "inject", "slot", "fault", "params"}` (answered with the `Injected` record), `{"cmd": "clear", "slot"}`,
`{"cmd": "robot", "op", "args"}` (the UR emulator's requests), `{"cmd": "info"}` (where its logs are), each
answered `{"ok": true, ...}` or `{"ok": false, "error"}`. The logs are files on the bench host: the judge reads
them there, so this plays where the bench host's files are visible (CI's loopback lab).

`PlaceWorld` is `hil.scenarios.world.World` on a place's rig: the robot link to the place's `robot`, the ring
booted through the place (sequencer over hidtcp, ports over RFC 2217), the scene and faults through `emulation`.
Everything else (the safety path, the arm's work, playing and judging) is the world's own.
"""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path
from typing import Any

from hil.emulation.rig import EmulatedRig
from hil.errors import BringUpError, DeviceDisconnected, InputError
from hil.faults import Injected
from hil.lab.layout import Layout
from hil.lab.place import PlaceDevices
from hil.lab.server import RigServer
from hil.radar.emulator.host import FollowRobot, ModuleProcess
from hil.radar.frames import FrameDecoder
from hil.radar.port import DATA_BAUD, open_serial
from hil.rig import RigDescription
from hil.rigs import open_rig
from hil.robot.emulator.process import EmulatorProcess
from hil.robot.kinematics import arm_for_series
from hil.robot.link import RobotLink
from hil.safety.config import load_safety_config
from hil.scenarios.motion import home
from hil.scenarios.world import (
    IDLE_SCENE,
    LOG_DECIMATION,
    READY_TIMEOUT_S,
    STATE_HZ,
    WORLD_REALISM,
    World,
)
from hil.scenes.catalog import make_scene
from hil.scenes.scene import Scene

CONTROL_TIMEOUT_S = 10.0


class EmulatedBench:
    """An emulated rig as the bench host of a place serves it, with the scenario world's emulators behind it."""

    def __init__(self, description: RigDescription, out_dir: str | Path, *, host: str = "127.0.0.1",
                 base_port: int, realtime: str | None = None) -> None:
        """`realtime`: the emulators' scheduling (`hil.realtime`); by default the safety config's, as the scenario
        world runs its own: the place's hardware keeps its times whatever else the bench host runs."""
        if not description.emulated:
            raise InputError("--world needs an emulated rig (ground truth, fault injection)", path=str(description.path))
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.ur_log, self.frame_log = out / "ur_emulator.jsonl", out / "radar_frames.jsonl"
        board, e, series = description.board, description.emulation, description.robot.series
        self.emulator: EmulatorProcess | None = None
        self.modules: ModuleProcess | None = None
        self.rig: EmulatedRig | None = None
        self.server: RigServer | None = None
        try:
            if realtime is None:
                realtime = load_safety_config().realtime.emulators
            self.emulator = EmulatorProcess(series=series, log_path=self.ur_log, realtime=realtime,
                                            log_decimation=LOG_DECIMATION.get(series, 1)).start()
            self.emulator.set_q(home(arm_for_series(series)).tolist())
            self.modules = ModuleProcess(
                [s.index for s in board.slots], board=board, scene=make_scene(IDLE_SCENE, realism=WORLD_REALISM),
                firmware=description.radar_firmware, boot_delay_s=e.enumeration_delay_s + e.boot_delay_s,
                wire_pacing=e.wire_pacing, pose=FollowRobot(self.emulator.host, series), frame_log_path=self.frame_log,
                realtime=realtime)
            self.rig = EmulatedRig(description, host=self.modules)
            layout = Layout(base_port, len(board.slots))
            self.server = RigServer(description, self.rig.devices, host=host, base_port=base_port,
                                    extra={layout.emulation: self._serve_control})
        except BaseException:
            self.close()
            raise
        self.robot_host = self.emulator.host

    def start(self) -> EmulatedBench:
        assert self.server is not None
        self.server.start()
        return self

    def _answer(self, request: dict[str, Any]) -> dict[str, Any]:
        assert self.modules is not None and self.emulator is not None
        cmd = request.get("cmd")
        if cmd == "scene":
            self.modules.set_scene(make_scene(str(request["name"]), t0=float(request["t0"]),
                                               realism=str(request.get("realism", WORLD_REALISM))))
            return {"ok": True}
        if cmd == "inject":
            injected = self.modules.inject(str(request["fault"]), slot=int(request["slot"]),
                                           **dict(request.get("params") or {}))
            return {"ok": True, "injected": injected.as_dict()}
        if cmd == "clear":
            self.modules.clear(None if request.get("slot") is None else int(request["slot"]))
            return {"ok": True}
        if cmd == "robot":
            return {"ok": True, "answer": self.emulator.request(str(request["op"]), **dict(request.get("args") or {}))}
        if cmd == "info":
            return {"ok": True, "ur_log": str(self.ur_log), "frame_log": str(self.frame_log),
                    "robot": self.robot_host, "pids": {"ur_emulator": self.emulator.pid, "radar_emulator": self.modules.pid}}
        return {"ok": False, "error": f"unknown command {cmd!r}"}

    def _serve_control(self, sock: socket.socket) -> None:
        with sock, sock.makefile("rwb") as stream:
            for line in stream:
                try:
                    answer = self._answer(json.loads(line))
                except Exception as err:          # one bad request answers an error; the service goes on
                    answer = {"ok": False, "error": f"{type(err).__name__}: {err}"}
                stream.write(json.dumps(answer).encode() + b"\n")
                stream.flush()

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        if self.rig is not None:
            self.rig.close()
        if self.modules is not None:
            self.modules.close()
        if self.emulator is not None:
            self.emulator.stop()


class EmulationControl:
    """The client of an emulated place's `emulation` service."""

    def __init__(self, host: str, port: int) -> None:
        self.where = f"emulation service {host}:{port}"
        try:
            self._sock = socket.create_connection((host, port), timeout=CONTROL_TIMEOUT_S)
        except OSError as err:
            raise DeviceDisconnected(f"cannot reach it: {err}", where=self.where) from None
        self._stream = self._sock.makefile("rwb")
        self._lock = threading.Lock()

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        with self._lock:
            try:
                self._stream.write(json.dumps({"cmd": cmd, **fields}).encode() + b"\n")
                self._stream.flush()
                line = self._stream.readline()
            except OSError as err:
                raise DeviceDisconnected(f"{cmd}: {err}", where=self.where) from None
        if not line:
            raise DeviceDisconnected(f"{cmd}: the bench host closed the connection", where=self.where)
        answer = json.loads(line)
        if not answer.get("ok"):
            raise BringUpError(f"{cmd}: {answer.get('error')}", where=self.where)
        return answer

    def close(self) -> None:
        self._stream.close()
        self._sock.close()


class RemoteModules:
    """What the world asks of its module host, through the place: the scene (a copy kept for ground truth), faults."""

    def __init__(self, control: EmulationControl, pid: int | None) -> None:
        self.control = control
        self.pid = pid
        self.scene: Scene = make_scene(IDLE_SCENE, realism=WORLD_REALISM)

    def set_scene(self, scene: Scene) -> None:
        self.control.request("scene", name=scene.name, t0=scene.t0)
        self.scene = scene

    def inject(self, name: str, /, *, slot: int, **params: Any) -> Injected:
        return Injected.from_dict(self.control.request("inject", slot=slot, fault=name, params=params)["injected"])

    def clear(self, slot: int | None = None) -> None:
        self.control.request("clear", slot=slot)

    def close(self) -> None:
        """The bench's modules are the bench host's to stop."""


class RemoteRobot:
    """What the world asks of its UR emulator, through the place."""

    def __init__(self, control: EmulationControl, host: str, pid: int | None) -> None:
        self.control, self.host, self.pid = control, host, pid

    def request(self, op: str, **args: Any) -> dict[str, Any]:
        return self.control.request("robot", op=op, args=args)["answer"]

    def inject(self, name: str, /, **params: Any) -> Injected:
        return Injected.from_dict(self.request("inject", name=name, params=params))

    def stop(self) -> None:
        """The bench's emulator is the bench host's to stop."""


class PlaceWorld(World):
    """The scenario world on a place's rig (see the module docstring)."""

    def __init__(self, description: RigDescription, out_dir: str | Path, **options: Any) -> None:
        if description.remote is None:
            raise InputError("a place world needs a rig from a labgrid place", path=str(description.path))
        # an emulated place's CAN module lives in the bench host's UR emulator, out of this process's reach: RTDE
        options.setdefault("stop_channel", "rtde")
        super().__init__(description, out_dir, **options)
        self.control: EmulationControl | None = None

    def _start_robot(self) -> None:
        remote = self.description.remote
        if not isinstance(remote, PlaceDevices) or remote.emulation is None:
            where = remote.where if remote is not None else "this rig"
            raise BringUpError(f"{where} has no `emulation` resource: the scenarios need an emulated place",
                               where=str(self.description.path))
        self.control = EmulationControl(*remote.emulation)
        info = self.control.request("info")
        self.ur_log, self.frame_log = Path(info["ur_log"]), Path(info["frame_log"])
        self.emulator = RemoteRobot(self.control, self.description.robot.host, info["pids"]["ur_emulator"])
        self.modules = RemoteModules(self.control, info["pids"]["radar_emulator"])
        self.link = RobotLink(self.description.robot.host, series=self.series, state_hz=STATE_HZ,
                              realtime=self.config.realtime.link)
        self.link.start()
        self.link.wait_for_state(timeout_s=READY_TIMEOUT_S)
        self.say(f"robot link up to the place's robot {self.description.robot.host}")

    def _start_ring(self) -> None:
        self.rig = open_rig(self.description)
        self.boot = self.rig.boot(on_slot=lambda r: self.say(r.line()))
        if not self.boot.ok:
            broken = "; ".join(s.line() for s in self.boot.slots if not s.ok)
            raise BringUpError(f"the ring did not come up through the place: {broken}")
        for slot in self.board.slots:
            cli = self.clis[slot.index] = self.rig.cli(slot.index)
            cli.configure(slot.cfg)
        for slot in self.board.slots:
            data = self.boot.slot(slot.index).data
            assert data is not None
            name = f"slot {slot.index} data"
            self.data_ports[slot.index] = open_serial(data, DATA_BAUD, timeout_s=0, name=name)
            self.decoders[slot.index] = FrameDecoder(name=name)

    def close(self) -> None:
        super().close()
        if self.control is not None:
            self.control.close()
            self.control = None
