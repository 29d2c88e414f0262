"""The emulated controller's dashboard server (port 29999): one command per line, one reply line each, UR's wording.

On connect it sends `Connected: Universal Robots Dashboard Server`. Commands are matched without regard to case and
surrounding blanks, as the real server does; an unknown one gets `could not understand: '<line>'`. Commands the
controller version does not have (e.g. `is in remote control` and `get serial number` before PolyScope 5.6) are
unknown too. Every command is logged (`command`, source `dashboard`) with its reply.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, Protocol

from hil.robot.emulator.arm import Arm
from hil.robot.emulator.log import EventLog
from hil.robot.emulator.tcp import TcpServer
from hil.robot.modes import RobotMode, RuntimeState, SafetyMode

BANNER = "Connected: Universal Robots Dashboard Server"
MAX_LINE_BYTES = 4096
UNLOCK_REFUSED = ("Cannot unlock protective stop until 5s after occurrence. "
                  "Always inspect cause of protective stop before unlocking")
MODERN = (5, 6, 0, 0)          # PolyScope 5.6: remote control, the serial number


class DashboardController(Protocol):
    """What the dashboard needs of its controller: what it reports and the operations its commands start."""

    @property
    def lock(self) -> AbstractContextManager[Any]: ...

    @property
    def version(self) -> tuple[int, int, int, int]: ...

    @property
    def polyscope_version(self) -> str: ...

    @property
    def serial_number(self) -> str: ...

    @property
    def remote_control(self) -> bool: ...

    @property
    def arm(self) -> Arm: ...

    @property
    def runtime_state(self) -> RuntimeState: ...

    loaded_program: str | None           # set by `load <program>.urp`

    def unlock_protective_stop(self) -> bool: ...

    def restart_safety(self) -> None: ...

    def power_off(self) -> None: ...

    def play(self) -> bool: ...

    def pause(self) -> bool: ...

    def stop_program(self, reason: str) -> bool: ...


class DashboardService:
    def __init__(self, controller: DashboardController, host: str, port: int, log: EventLog) -> None:
        self.controller = controller
        self.log = log
        self.server = TcpServer("dashboard", host, port, self._serve, log)

    def _serve(self, sock: socket.socket, peer: str, number: int) -> None:
        sock.sendall((BANNER + "\n").encode())
        buffer = b""
        while True:
            data = sock.recv(4096)
            if not data:
                return
            arrived = time.monotonic()
            buffer += data
            if b"\n" not in buffer and len(buffer) > MAX_LINE_BYTES:
                self.log.write("protocol_error", source="dashboard", connection=number,
                               message=f"a line of more than {MAX_LINE_BYTES} bytes without a newline")
                return
            *lines, buffer = buffer.split(b"\n")
            for raw in lines:
                line = raw.decode("utf-8", "replace").strip()
                if not line:
                    continue
                reply, close = answer(self.controller, line)
                self.log.write("command", t=arrived, source="dashboard", name=line, args={"reply": reply})
                sock.sendall((reply + "\n").encode())
                if close:
                    return


@dataclass(frozen=True)
class _Request:
    line: str                            # the command line as sent, blanks around it stripped
    rest: str                            # what follows its first word, as sent


@dataclass(frozen=True)
class _Command:
    reply: Callable[[DashboardController, _Request], str]      # runs under the controller's lock
    modern: bool = False                 # only PolyScope >= 5.6 has it: unknown before
    needs_remote: bool = False           # PolyScope >= 5.6 refuses it in local control
    closes: bool = False                 # the server closes the connection after the reply


def _load(c: DashboardController, r: _Request) -> str:
    name = r.rest.strip()
    if not name.lower().endswith(".urp"):
        return f"File not found: {name}"
    c.loaded_program = name
    return f"Loading program: {name}"


def _restart_safety(c: DashboardController, r: _Request) -> str:
    c.restart_safety()
    return "Restarting safety"


def _power_off(reply: str) -> Callable[[DashboardController, _Request], str]:
    def power_off(c: DashboardController, r: _Request) -> str:
        c.power_off()
        return reply
    return power_off


def _power_on(c: DashboardController, r: _Request) -> str:
    c.arm.power_on()
    return "Powering on"


def _brake_release(c: DashboardController, r: _Request) -> str:
    c.arm.brake_release()
    return "Brake releasing"


# Commands by their words, lower case and single-spaced.
_COMMANDS: dict[str, _Command] = {
    "quit": _Command(lambda c, r: "Disconnected", closes=True),
    "polyscopeversion": _Command(lambda c, r: c.polyscope_version),
    "get robot model": _Command(lambda c, r: "UR10"),
    "get serial number": _Command(lambda c, r: c.serial_number, modern=True),
    "is in remote control": _Command(lambda c, r: "true" if c.remote_control else "false", modern=True),
    "robotmode": _Command(lambda c, r: f"Robotmode: {RobotMode(c.arm.robot_mode).name}"),
    "safetymode": _Command(lambda c, r: f"Safetymode: {SafetyMode(c.arm.safety_mode).name}"),
    "safetystatus": _Command(lambda c, r: f"Safetystatus: {SafetyMode(c.arm.safety_mode).name}"),
    "running": _Command(
        lambda c, r: f"Program running: {'true' if c.runtime_state == RuntimeState.PLAYING else 'false'}"),
    "programstate": _Command(
        lambda c, r: f"{RuntimeState(c.runtime_state).name} {c.loaded_program or '<unnamed>'}"),
    "get loaded program": _Command(
        lambda c, r: f"Loaded program: {c.loaded_program}" if c.loaded_program else "No program loaded"),
    "isprogramsaved": _Command(lambda c, r: f"true {c.loaded_program}" if c.loaded_program else "false"),
    "close popup": _Command(lambda c, r: "closing popup"),
    "close safety popup": _Command(lambda c, r: "closing safety popup"),
    "unlock protective stop": _Command(
        lambda c, r: "Protective stop releasing" if c.unlock_protective_stop() else UNLOCK_REFUSED),
    "restart safety": _Command(_restart_safety),
    "power off": _Command(_power_off("Powering off")),
    "shutdown": _Command(_power_off("Shutting down")),
    "power on": _Command(_power_on, needs_remote=True),
    "brake release": _Command(_brake_release, needs_remote=True),
    "play": _Command(lambda c, r: "Starting program" if c.play() else "Failed to execute: play", needs_remote=True),
    "stop": _Command(lambda c, r: "Stopped" if c.stop_program("dashboard stop") else "Failed to execute: stop"),
    "pause": _Command(lambda c, r: "Pausing program" if c.pause() else "Failed to execute: pause"),
}

# Commands that take an argument, by their leading words (with the blank after them); the longest match wins.
_PREFIXED: dict[str, _Command] = {
    "popup ": _Command(lambda c, r: "showing popup"),
    "addtolog ": _Command(lambda c, r: "Added log message" if r.rest.strip() else "No log message to add"),
    "setuserrole ": _Command(lambda c, r: f"Setting user role: {r.rest.strip()}"),
    "load installation ": _Command(lambda c, r: f"Loading installation: {r.line.split(None, 2)[2]}",
                                   needs_remote=True),
    "load ": _Command(_load, needs_remote=True),
}
_PREFIXES = sorted(_PREFIXED, key=len, reverse=True)


def _command(words: str) -> _Command | None:
    found = _COMMANDS.get(words)
    if found is not None:
        return found
    prefix = next((p for p in _PREFIXES if words.startswith(p)), None)
    return None if prefix is None else _PREFIXED[prefix]


def answer(controller: DashboardController, line: str) -> tuple[str, bool]:
    """The dashboard's reply to one command line, and whether the server then closes the connection."""
    line = line.strip()
    words = line.split(None, 1)
    request = _Request(line, words[1] if len(words) > 1 else "")
    modern = controller.version >= MODERN
    command = _command(" ".join(line.lower().split()))
    if command is None or (command.modern and not modern):
        return f"could not understand: '{line}'", False
    with controller.lock:
        if command.needs_remote and modern and not controller.remote_control:
            return "Not in remote control", False
        return command.reply(controller, request), command.closes
