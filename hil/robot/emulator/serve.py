"""Run one emulated controller in this process until it is told to stop: the body of `hil emulate ur`.

Prints one JSON line when every server listens (`{"event": "listening", "host": ..., "ports": {...}, ...}`), then
serves until SIGINT/SIGTERM. With `--control`, stdin is a control channel: one JSON object per line,
`{"id": 1, "op": "inject", "name": "stall", "params": {"seconds": 3}}`, answered on stdout by
`{"id": 1, "ok": true, "result": {...}}` (or `"ok": false, "error": "..."`). The operations: `inject` (a fault of
the controller's, answered with its `hil.faults.Injected` record) and `clear`; `state`, `set_q` (q),
`release_emergency_stop`; `safety_inputs` (the lines' levels) and `safety_state`; with `--can`, `can_fault` (name,
params; an `Injected` record), `can_state` and `can_clear`; and `quit`. The end of stdin (the parent went away)
stops the emulator, so it never outlives the process that started it.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable
from typing import Any, Protocol

from hil.errors import HilError, InputError
from hil.faults import Injected
from hil.logfiles import add_log_arguments, limits_from_args
from hil.realtime import ThreadPolicy
from hil.robot.emulator.config import EmulatorConfig
from hil.robot.emulator.controller import SERIES, Controller
from hil.robot.emulator.safety_io import SafetyInputConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = EmulatorConfig()
    parser.add_argument("--host", default=d.host,
                        help="address to listen on (default %(default)s; use 127.0.0.2, ... to run several)")
    parser.add_argument("--series", choices=sorted(SERIES), default=d.series,
                        help="e: e-Series, PolyScope 5.11, 500 Hz (UR10e); cb3: CB3, PolyScope 3.15, 125 Hz (UR10)")
    parser.add_argument("--rtde-port", type=int, default=d.rtde_port, metavar="PORT",
                        help="RTDE port, what ur_rtde's receive, control and io interfaces connect to "
                             "(default %(default)s)")
    parser.add_argument("--dashboard-port", type=int, default=d.dashboard_port, metavar="PORT",
                        help="dashboard server port: play, stop, unlock protective stop, robotmode, ... "
                             "(default %(default)s)")
    parser.add_argument("--script-port", type=int, default=d.script_port, metavar="PORT",
                        help="primary script port (default %(default)s)")
    parser.add_argument("--secondary-port", type=int, default=d.secondary_port, metavar="PORT",
                        help="secondary script port (default %(default)s; 0: none)")
    parser.add_argument("--log", metavar="FILE", help="append JSON-lines events (commands, arm state) to FILE")
    add_log_arguments(parser)
    parser.add_argument("--log-decimation", type=int, default=d.log_decimation, metavar="N",
                        help="log the arm's state every N controller periods (default %(default)s)")
    parser.add_argument("--unlock-after-s", type=float, default=d.unlock_after_s, metavar="S",
                        help="refuse `unlock protective stop` for S seconds after the stop (UR: %(default)s)")
    parser.add_argument("--local-control", action="store_true",
                        help="answer the dashboard as a robot in local control (e-Series)")
    parser.add_argument("--safeguard-reset", choices=("automatic", "input"), default=d.safety_inputs.reset,
                        help="how the arm leaves Safeguard Stop: at once, or on the Safeguard Reset input")
    parser.add_argument("--can", action="store_true",
                        help="emulate the safety I/O module on CAN behind an slcan adapter on a pty, its outputs "
                             "wired to the Safeguard Stop / Reduced Mode inputs (the pty is in the listening line)")
    parser.add_argument("--can-log", metavar="FILE", help="with --can: record the bus (candump .log, .asc, .blf)")
    parser.add_argument("--can-sct-ms", type=int, default=None, metavar="MS",
                        help="with --can: the module's SCT (default: hil.can.params)")
    parser.add_argument("--can-srvt-ms", type=int, default=None, metavar="MS",
                        help="with --can: the module's SRVT (default: hil.can.params)")
    parser.add_argument("--control", action="store_true",
                        help="read fault-injection commands (JSON lines) on stdin; exit when stdin closes")
    parser.add_argument("--realtime", default="normal", metavar="POLICY",
                        help="schedule every thread so, where permitted: normal (default), fifo:N or nice:N")


def config_from_args(args: argparse.Namespace) -> EmulatorConfig:
    try:
        ipaddress.ip_address(args.host)
    except ValueError:
        raise InputError(f"--host must be an IP address, got {args.host!r}") from None
    for option in ("rtde_port", "dashboard_port", "script_port", "secondary_port"):
        port = getattr(args, option)
        if not 0 <= port <= 65535 or (port == 0 and option != "secondary_port"):
            raise InputError(f"--{option.replace('_', '-')} must be a TCP port, got {port}")
    if not args.unlock_after_s >= 0:
        raise InputError(f"--unlock-after-s must be 0 or more seconds, got {args.unlock_after_s}")
    if args.log_decimation < 1:
        raise InputError(f"--log-decimation must be 1 or more, got {args.log_decimation}")
    try:
        ThreadPolicy.parse(args.realtime)
    except ValueError as err:
        raise InputError(f"--realtime: {err}") from None
    return EmulatorConfig(host=args.host, series=args.series, rtde_port=args.rtde_port,
                          dashboard_port=args.dashboard_port, script_port=args.script_port,
                          secondary_port=args.secondary_port, log_path=args.log, log_limits=limits_from_args(args),
                          log_decimation=args.log_decimation,
                          remote_control=not args.local_control, unlock_after_s=args.unlock_after_s,
                          safety_inputs=SafetyInputConfig(reset=args.safeguard_reset))


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    ThreadPolicy.parse(args.realtime).apply("the UR emulator")     # before any thread: they all inherit it
    controller = Controller(config)
    try:
        controller.start()
    except OSError as err:          # the address asked for cannot be had: bad usage, as for `hil lab serve`
        raise InputError(f"cannot listen: {err.strerror or err} (--host and the --*-port options choose where)",
                         path=config.host) from None
    done = threading.Event()
    out_lock = threading.Lock()

    def emit(item: dict[str, Any]) -> None:
        with out_lock:
            print(json.dumps(item), flush=True)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    can_world = None
    if getattr(args, "can", False):
        from hil.can.emulator.network import (
            CanNetwork,  # only an emulator with a CAN module pays for canopen
        )
        from hil.can.params import ChannelParams
        timing = {k: v for k, v in (("sct_ms", args.can_sct_ms), ("srvt_ms", args.can_srvt_ms)) if v is not None}
        try:
            params = ChannelParams(**timing)
        except HilError as err:
            raise InputError(f"--can-sct-ms/--can-srvt-ms: {err}") from None
        # the host opens the adapter by a link that follows it to a new pty when it is plugged back in
        link_dir = tempfile.mkdtemp(prefix="hil-can-")
        can_world = CanNetwork(params, on_outputs=controller.safety_inputs.from_module, log_path=args.can_log,
                               link_path=os.path.join(link_dir, "usb-hil-slcan"))
    emit({"event": "listening", "host": config.host, "series": config.series, "pid": os.getpid(),
          "frequency_hz": controller.frequency_hz,
          "ports": {"rtde": config.rtde_port, "dashboard": config.dashboard_port, "script": config.script_port,
                    "secondary": config.secondary_port},
          **({"can_channel": can_world.channel} if can_world else {})})
    if args.control:
        threading.Thread(target=_control, args=(controller, emit, done, can_world), name="control",
                         daemon=True).start()
    try:
        done.wait()
    finally:
        if can_world is not None:
            can_world.close()
            shutil.rmtree(link_dir, ignore_errors=True)
        controller.close()
    return 0


class CanControl(Protocol):
    """What the control channel asks of the emulated CAN network (`hil.can.emulator.network`)."""

    def inject(self, name: str, /, **params: Any) -> Injected: ...

    def clear(self) -> None: ...

    def state(self) -> dict[str, Any]: ...


def operations(controller: Controller, can: CanControl | None = None) -> dict[str, Callable[..., Any]]:
    """The control channel's operations by name (but `quit`): each takes the request's other fields as keywords
    and returns its JSON-ready result."""

    def inject(name: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        return controller.inject(name, **(params or {})).as_dict()

    def clear() -> dict[str, Any]:
        controller.clear()
        return {}

    def set_q(q: list[float]) -> dict[str, Any]:
        controller.set_q(q)
        return {}

    def safety_inputs(**levels: Any) -> dict[str, Any]:
        controller.safety_inputs.set_lines(**levels)
        return controller.safety_inputs.snapshot()

    def can_network() -> CanControl:
        if can is None:
            raise ValueError("the emulator runs without --can")
        return can

    def can_fault(name: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        return can_network().inject(name, **(params or {})).as_dict()

    def can_clear() -> dict[str, Any]:
        network = can_network()
        network.clear()
        return network.state()

    return {
        "inject": inject,
        "clear": clear,
        "state": controller.snapshot,
        "set_q": set_q,
        "release_emergency_stop": lambda: {"released": controller.release_emergency_stop()},
        "safety_inputs": safety_inputs,
        "safety_state": controller.safety_inputs.snapshot,
        "can_fault": can_fault,
        "can_state": lambda: can_network().state(),
        "can_clear": can_clear,
    }


def _control(controller: Controller, emit: Callable[[dict[str, Any]], None], done: threading.Event,
             can_world: CanControl | None = None) -> None:
    ops = operations(controller, can_world)
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            request = json.loads(line)
            op = request.pop("op")
            ident = request.pop("id", None)
        except (json.JSONDecodeError, KeyError, AttributeError, TypeError):
            emit({"id": None, "ok": False, "error": f"not a control request: {line.strip()[:200]}"})
            continue
        if op == "quit":
            emit({"id": ident, "ok": True, "result": {}})
            break
        try:
            operation = ops.get(op)
            if operation is None:
                raise ValueError(f"unknown operation {op!r}; known: quit, {', '.join(ops)}")
            emit({"id": ident, "ok": True, "result": operation(**request)})
        except Exception as err:  # a bad request must not end the channel
            emit({"id": ident, "ok": False, "error": f"{op}: {err}"})
    done.set()
