"""`hil emulate radar`: emulated IWR6843AOP modules on pseudo-terminals, until SIGINT or SIGTERM.

Prints one JSON object per module on its own line, flushed, `{"slot": k, "cli": "/dev/pts/N", "data": "/dev/pts/M"}`
(null paths for a module left unpowered), then serves. Exit 0 on SIGINT/SIGTERM, 2 on bad options or input.

With `--control` it also reads JSON commands on stdin, one per line, and answers each with one JSON line, `"ok":
true` plus the command's fields, or `"ok": false, "error": "...", "kind": "input" | "device"`:

    {"cmd": "power", "slot": k, "on": true}           -> {"ok": true, "slot": k, "cli": ..., "data": ...}
    {"cmd": "ports"}                                   -> {"ok": true, "ports": [{"slot": k, "cli": ..., "data": ...}]}
    {"cmd": "ports", "slot": k}                        -> {"ok": true, "slot": k, "cli": ..., "data": ...}
    {"cmd": "inject", "slot": k, "fault": F, "params": {...}}   -> {"ok": true, "injected": {name, where, params, t, ...}}
    {"cmd": "clear", "slot": k}                        -> {"ok": true}      (every slot without "slot"; also fault "clear")
    {"cmd": "frames", "slot": k, "last": n}            -> {"ok": true, "frames": [{frame_number, last_byte_s, ...}]}
    {"cmd": "pose", "matrix": [[4x4]]}                 -> {"ok": true}      (a new static flange pose)
    {"cmd": "scene", "name": NAME, "t0": T}            -> {"ok": true}      (another named scene, its clock at t0;
                                                          "realism": "real" | "ideal", default real)
    {"cmd": "quit"}                                    -> {"ok": true}, then exit 0 (so does the end of stdin)

This is how `hil.radar.emulator.host.ModuleProcess` drives a child process.

With `--pose-rtde HOST[:PORT]` the ring rides on the arm of the UR controller there: the process subscribes to its
RTDE stream (actual_q, actual_qd), places the ring by forward kinematics of the `--pose-series` arm, and shows that
arm's links to the radars as a reflector (the safety path's capsule model, `--no-arm-echoes` to leave it out).
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import threading
from typing import Any

import numpy as np

from hil.board import load_board
from hil.errors import HilError, InputError
from hil.logfiles import add_log_arguments, limits_from_args
from hil.radar.emulator.host import LocalModules
from hil.radar.grammar import Firmware
from hil.realtime import ThreadPolicy
from hil.rig import load_rig
from hil.robot.kinematics import SERIES, arm_for_series
from hil.robot.subscriber import RTDE_PORT, RtdeSubscriber
from hil.scenes.bodies import ArmReflector
from hil.scenes.catalog import SCENES, make_scene
from hil.scenes.poses import JointStatePose, PoseSource, StaticPose


class _Stop(Exception):
    """SIGINT or SIGTERM arrived."""


def register(tree) -> None:
    p = tree.add("emulate radar", None, run, description=(
        "Emulated IWR6843AOP modules (SDK 3.5 out-of-box demo) on pseudo-terminals, serving until SIGINT or SIGTERM. "
        "Prints one JSON line per module: {\"slot\": k, \"cli\": PATH, \"data\": PATH}."))
    p.add_argument("--count", type=int, metavar="N", help="emulate slots 0..N-1 (default: every slot of the board)")
    p.add_argument("--slots", metavar="LIST", help="emulate these slots, e.g. 0,2,4 (instead of --count)")
    p.add_argument("--scene", metavar="NAME", help=f"what the radars see: {', '.join(SCENES)} (default: the rig's)")
    p.add_argument("--firmware", choices=[f.value for f in Firmware], help="the image (default: the rig's)")
    p.add_argument("--replay", metavar="FILE", help="play this recording on the data ports at each sensor start")
    p.add_argument("--control", action="store_true", help="also take JSON commands on stdin (one answer each)")
    p.add_argument("--no-pacing", action="store_true", help="send as fast as the pty goes, not at the baud rate")
    p.add_argument("--seed", type=int, default=0, help="random seed of the detections (default 0)")
    p.add_argument("--realism", choices=("real", "ideal"), default="real",
                   help="real: the sensor as messy as the reference recordings (dropouts, mirrors, clutter, late "
                        "reads; the default); ideal: the clean world")
    p.add_argument("--rig", metavar="PATH", help="rig description giving the defaults (default: rigs/emulated.toml)")
    p.add_argument("--board", metavar="PATH", help="board description (default: the rig's)")
    p.add_argument("--boot-delay-s", type=float, metavar="S", help="power-on to banner (default: the rig's)")
    p.add_argument("--t0", type=float, metavar="T", help="the scene's clock origin, a time.monotonic() value")
    p.add_argument("--flange-pose", metavar="JSON", help="4x4 flange pose in the world (default: the documented "
                   "static pose with slot 0 looking along +x)")
    p.add_argument("--frame-log", metavar="PATH", help="append a JSON line per frame sent (slot, last_byte_s, ...)")
    add_log_arguments(p)
    p.add_argument("--unpowered", action="store_true", help="leave the modules off (with --control: power them)")
    p.add_argument("--pose-rtde", metavar="HOST[:PORT]", help="ride on the arm of the UR controller there (its RTDE "
                   "stream gives the joint state; instead of --flange-pose)")
    p.add_argument("--pose-series", choices=sorted(SERIES), default="e",
                   help="the arm of --pose-rtde: e (UR10e) or cb3 (UR10) (default %(default)s)")
    p.add_argument("--no-arm-echoes", action="store_true", help="with --pose-rtde: the radars do not see the arm")
    p.add_argument("--realtime", default="normal", metavar="POLICY",
                   help="schedule every thread so, where permitted: normal (default), fifo:N or nice:N")


def _slots(args: argparse.Namespace, board_slots: int) -> list[int]:
    if args.slots is not None:
        try:
            slots = [int(s) for s in args.slots.split(",") if s.strip()]
        except ValueError:
            raise InputError(f"--slots {args.slots!r}: give slot numbers separated by commas") from None
    else:
        count = board_slots if args.count is None else args.count
        if not 1 <= count <= board_slots:
            raise InputError(f"--count {count}: the board has {board_slots} slots (1..{board_slots})")
        slots = list(range(count))
    if not slots or len(set(slots)) != len(slots):
        raise InputError(f"--slots {args.slots!r}: give each slot once")
    return slots


def _pose(text: str | None) -> StaticPose | None:
    if text is None:
        return None
    try:
        matrix = np.array(json.loads(text), float)
    except (ValueError, TypeError):
        raise InputError(f"--flange-pose: not a JSON 4x4 matrix: {text[:60]!r}") from None
    return StaticPose(_check_pose(matrix))


def _check_pose(matrix: np.ndarray) -> np.ndarray:
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)) or not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise InputError("a flange pose must be a finite 4x4 homogeneous transform")
    r = matrix[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise InputError("a flange pose's rotation must be orthonormal and right-handed")
    return matrix


#: The interpreter's thread switch interval in this process: a data thread whose frame is due must get the GIL
#: from a thread computing another module's frame within a fraction of a millisecond, not Python's default 5 ms.
SWITCH_INTERVAL_S = 0.0002


def run(args: argparse.Namespace) -> int:
    try:
        policy = ThreadPolicy.parse(args.realtime)
    except ValueError as err:
        raise InputError(f"--realtime: {err}") from None
    policy.apply("the radar emulator")                  # before any thread: they all inherit it
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    rig = load_rig(args.rig)
    board = load_board(args.board) if args.board else rig.board
    scene = make_scene(args.scene or rig.emulation.scene, t0=args.t0, realism=args.realism, seed=args.seed)
    slots = _slots(args, len(board.slots))
    follower, arm = None, None
    pose: PoseSource | None = _pose(args.flange_pose)
    if args.pose_rtde is not None:
        follower, pose, arm = _follow_robot(args.pose_rtde, args.pose_series, not args.no_arm_echoes)
    modules = LocalModules(
        slots, board=board, scene=scene, firmware=args.firmware or rig.radar_firmware,
        boot_delay_s=rig.emulation.boot_delay_s if args.boot_delay_s is None else args.boot_delay_s,
        wire_pacing=rig.emulation.wire_pacing and not args.no_pacing, pose=pose,
        seed=args.seed, frame_log_path=args.frame_log, replay_path=args.replay, arm=arm,
        log_limits=limits_from_args(args))

    def stop(signum: int, frame: object) -> None:
        raise _Stop

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    gc.freeze()              # what exists now lives as long as the process: keep collector pauses short
    try:
        if not args.unpowered:
            for slot in slots:
                modules.set_power(slot, True)
        for slot in slots:
            _print(_ports(modules, slot))
        if args.control:
            _control(modules)
        else:
            threading.Event().wait()
    except _Stop:
        pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        modules.close()
        if follower is not None:
            follower.close()
    return 0


class _Follower:
    """The joint state of the controller at host:port, kept fresh: a dropped RTDE connection is made again (the
    radars ride on the arm whatever happens to the host's link), and the last sample stays readable meanwhile."""

    RETRY_S = 0.2
    #: The rate it asks for. The ring's pose is extrapolated with qd to each chirp's instant (`JointStatePose`), so
    #: 8 ms between samples costs well under a millimetre; the controller's own 500 Hz would cost the emulated
    #: controller and this process four times the packets.
    FREQUENCY_HZ = 125.0

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.subscriber = self._connect()
        self.subscriber.wait_for_sample()
        self._last = self.subscriber.latest()
        self._closed = threading.Event()
        threading.Thread(target=self._keep, name="rtde follower", daemon=True).start()

    def _connect(self) -> RtdeSubscriber:
        return RtdeSubscriber(self.host, port=self.port, fields=("actual_q", "actual_qd"),
                             frequency_hz=self.FREQUENCY_HZ).start()

    def _keep(self) -> None:
        while not self._closed.wait(self.RETRY_S):
            if self.subscriber.connected:
                continue
            self._last = self.subscriber.latest() or self._last
            try:
                self.subscriber = self._connect()
            except HilError:
                continue

    def state(self) -> tuple[Any, Any, float] | None:
        sample = self.subscriber.latest() or self._last
        return None if sample is None else (sample.q, sample.values["actual_qd"], sample.received_at)

    def close(self) -> None:
        self._closed.set()
        self.subscriber.close()


def _follow_robot(where: str, series: str, arm_echoes: bool) -> tuple[_Follower, JointStatePose,
                                                                      ArmReflector | None]:
    """Follow the joint state of the controller at `where` (HOST[:PORT]): the ring's pose and, with `arm_echoes`,
    the arm's links (the safety path's capsules: the arm's own geometry)."""
    from hil.safety.config import load_safety_config
    from hil.safety.separation import ArmCapsules

    host, _, port_text = where.partition(":")
    try:
        port = int(port_text) if port_text else RTDE_PORT
    except ValueError:
        raise InputError(f"--pose-rtde {where!r}: give HOST or HOST:PORT") from None
    try:
        follower = _Follower(host, port)
    except HilError as err:       # no controller there to ride on: the option names a wrong place
        raise InputError(f"--pose-rtde {where}: {err}") from None
    model = arm_for_series(series)
    pose = JointStatePose(model, follower.state)
    if not arm_echoes:
        return follower, pose, None
    config = load_safety_config()
    capsules = ArmCapsules(model, config.arm, config.tool)
    return follower, pose, ArmReflector(lambda t: capsules.pose(*pose.joints(t)))


def _print(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def _ports(modules: LocalModules, slot: int) -> dict[str, Any]:
    ports = modules.ports(slot)
    return {"slot": slot, "cli": ports[0] if ports else None, "data": ports[1] if ports else None}


def _control(modules: LocalModules) -> None:
    """Answer JSON commands on stdin until `quit` or the end of input."""
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            request = json.loads(line)
            if not isinstance(request, dict):
                raise InputError("a command is a JSON object such as {\"cmd\": \"ports\"}")
            answer = _execute(modules, request)
        except json.JSONDecodeError as err:
            answer = {"ok": False, "kind": "input", "error": f"not JSON: {err.msg} at column {err.colno}"}
        except InputError as err:
            answer = {"ok": False, "kind": "input", "error": str(err)}
        except HilError as err:
            answer = {"ok": False, "kind": "device", "error": str(err)}
        _print(answer)
        if answer.get("quit"):
            return


def _field(request: dict[str, Any], key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
    value = request.get(key, default)
    if value is ...:
        raise InputError(f"command {request.get('cmd')!r} needs {key!r}")
    if value is not default and (not isinstance(value, kind) or isinstance(value, bool) and kind is int):
        raise InputError(f"command {request.get('cmd')!r}: {key!r} must be {getattr(kind, '__name__', kind)}")
    return value


def _execute(modules: LocalModules, request: dict[str, Any]) -> dict[str, Any]:
    cmd = request.get("cmd")
    if cmd == "power":
        slot = _field(request, "slot", int)
        modules.set_power(slot, _field(request, "on", bool))
        return {"ok": True, **_ports(modules, slot)}
    if cmd == "ports":
        if "slot" in request:
            return {"ok": True, **_ports(modules, _field(request, "slot", int))}
        return {"ok": True, "ports": [_ports(modules, s) for s in sorted(modules.modules)]}
    if cmd == "inject":
        fault, slot = _field(request, "fault", str), _field(request, "slot", int)
        if fault == "clear":
            modules.clear(slot)
            return {"ok": True}
        injected = modules.module(slot).inject(fault, **_field(request, "params", dict, {}))
        return {"ok": True, "injected": injected.as_dict()}
    if cmd == "clear":
        modules.clear(_field(request, "slot", int, None))
        return {"ok": True}
    if cmd == "frames":
        last = _field(request, "last", int, None)
        records = modules.sent_frames(_field(request, "slot", int), last)
        return {"ok": True, "frames": [r.as_dict() for r in records]}
    if cmd == "pose":
        try:
            matrix = np.array(_field(request, "matrix", list), float)
        except (ValueError, TypeError):
            raise InputError("command 'pose': 'matrix' must be a 4x4 list of numbers") from None
        modules.set_pose(StaticPose(_check_pose(matrix)))
        return {"ok": True}
    if cmd == "scene":
        name = _field(request, "name", str)
        t0 = _field(request, "t0", (int, float))
        if isinstance(t0, bool) or not np.isfinite(t0):
            raise InputError("command 'scene': 't0' must be a finite time.monotonic() value")
        realism = _field(request, "realism", str, "real")
        if realism not in ("real", "ideal"):
            raise InputError(f"command 'scene': 'realism' must be 'real' or 'ideal', not {realism!r}")
        modules.set_scene(make_scene(name, t0=float(t0), realism=realism))
        return {"ok": True}
    if cmd == "quit":
        return {"ok": True, "quit": True}
    raise InputError(f"unknown command {cmd!r}; known: power, ports, inject, clear, frames, pose, scene, quit")
