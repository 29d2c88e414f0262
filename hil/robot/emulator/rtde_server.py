"""The emulated controller's RTDE server (port 30004): sessions, recipes, input ownership and the data stream.

Per connection: protocol negotiation (2 or 1; 1 until negotiated), the controller version, output recipes with their
frequency (numbered per connection from 1; `NOT_FOUND` for names UR does not have, and no recipe), input recipes
(numbered per connection from 1; `IN_USE` for a field another connection owns, recipe id 0), start and pause, input
data packages (accepted before start too, as ur_rtde sends them) and client text messages. The stream sends each
started output recipe every `controller rate / frequency` periods; a client that does not keep up loses the oldest
packages beyond a short backlog and gets the latest, never a growing queue. A malformed package closes that
connection with a `protocol_error` log line; the server and every other connection carry on.

The session knows the protocol and what `RtdeController` names of the controller (`version`, `frequency_hz`,
`apply_inputs`), not what the inputs mean.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Protocol

from hil.errors import ProtocolError
from hil.robot import rtde
from hil.robot.emulator.log import EventLog
from hil.robot.emulator.tcp import TcpServer

P = rtde.PackageType
MAX_BACKLOG = 16          # data packages held for a slow client (32 ms at 500 Hz)


class RtdeController(Protocol):
    """What the RTDE server needs of its controller: the version it reports, the rate it streams at, and where
    input data packages go."""

    @property
    def version(self) -> tuple[int, int, int, int]: ...

    @property
    def frequency_hz(self) -> float: ...

    def apply_inputs(self, fields: dict[str, object], arrived: float, connection: int) -> None:
        """An input data package from RTDE connection `connection`, received at host time `arrived`."""


@dataclass
class OutputSubscription:
    recipe: rtde.Recipe
    every_ticks: float
    next_tick: float = -math.inf          # -inf: send at the next period and count from there


class RtdeSession:
    """One RTDE client."""

    def __init__(self, service: RtdeService, sock: socket.socket, number: int) -> None:
        self.service, self.sock, self.number = service, sock, number
        self.protocol = 1
        self.outputs: dict[int, OutputSubscription] = {}
        self.inputs: dict[int, rtde.Recipe] = {}
        self.started = False
        self._send_lock = threading.Lock()
        self._pending: list[bytes] = []
        self._wake = threading.Condition()
        self._open = True

    # ---- sending -----------------------------------------------------------------------------------------------

    def send(self, package: bytes) -> None:
        with self._send_lock:
            self.sock.sendall(package)

    def tell(self, text: str, level: int) -> None:
        """A text message to this client (protocol 2 and 1 layouts), as the controller reports setup problems."""
        self.send(rtde.encode_text_message(text, "RTDE", level, self.protocol))

    def offer(self, packages: list[bytes]) -> None:
        """Data for the writer thread; beyond a short backlog the oldest unsent packages are dropped, so a client
        that does not keep up gets the latest, never a growing queue."""
        with self._wake:
            self._pending.extend(packages)
            del self._pending[:-MAX_BACKLOG]
            self._wake.notify()

    def _write(self) -> None:
        while True:
            with self._wake:
                while self._open and not self._pending:
                    self._wake.wait()
                if not self._open:
                    return
                packages, self._pending = self._pending, []
            try:
                self.send(b"".join(packages))
            except OSError:
                return

    # ---- receiving ---------------------------------------------------------------------------------------------

    def run(self) -> None:
        writer = threading.Thread(target=self._write, name=f"rtde-{self.number}-writer", daemon=True)
        writer.start()
        reader = rtde.PackageReader()
        try:
            while True:
                data = self.sock.recv(65536)
                if not data:
                    return
                arrived = time.monotonic()
                for kind, payload in reader.feed(data):
                    self._handle(kind, payload, arrived)
        except ProtocolError as err:
            self.service.log.write("protocol_error", source="rtde", connection=self.number, message=str(err))
        except OSError:
            pass
        except Exception as err:  # an emulator fault must cost this connection only, never the server
            self.service.log.write("protocol_error", source="rtde", connection=self.number,
                                   message=f"internal error: {err!r}")
        finally:
            with self._wake:
                self._open = False
                self._wake.notify()
            self.service.release(self)

    def _handle(self, kind: int, payload: bytes, arrived: float) -> None:
        service = self.service
        if kind == P.REQUEST_PROTOCOL_VERSION:
            version = rtde.decode_protocol_request(payload)
            accepted = version in (1, 2)
            if accepted:
                self.protocol = version
            self.send(rtde.encode_success(kind, accepted))
        elif kind == P.GET_URCONTROL_VERSION:
            self.send(rtde.encode_version(*service.controller.version))
        elif kind == P.CONTROL_PACKAGE_SETUP_OUTPUTS:
            self._setup_outputs(payload)
        elif kind == P.CONTROL_PACKAGE_SETUP_INPUTS:
            self._setup_inputs(payload)
        elif kind == P.CONTROL_PACKAGE_START:
            for sub in self.outputs.values():
                sub.next_tick = -math.inf
            self.started = True
            self.send(rtde.encode_success(kind, True))
        elif kind == P.CONTROL_PACKAGE_PAUSE:
            self.started = False
            self.send(rtde.encode_success(kind, True))
        elif kind == P.DATA_PACKAGE:
            recipe, values = rtde.decode_data(payload, self.inputs)
            service.controller.apply_inputs(values, arrived, self.number)
        elif kind == P.TEXT_MESSAGE:
            text, source, level = rtde.decode_text_message(payload, self.protocol)
            service.log.write("text", source=source or f"rtde {self.number}", level=level, text=text)
        else:
            raise ProtocolError(f"package type {kind:#04x} is not one a client sends")

    def _setup_outputs(self, payload: bytes) -> None:
        frequency, names = rtde.decode_setup_outputs(payload, self.protocol)
        rate = self.service.controller.frequency_hz
        version = self.service.controller.version
        types = [rtde.output_type(n, version) or rtde.NOT_FOUND for n in names]
        with_id = self.protocol >= 2
        if frequency is None:
            frequency = rate
        bad_frequency = not (math.isfinite(frequency) and frequency > 0)
        if bad_frequency:
            self.tell(f"output frequency {frequency} Hz refused: must be in (0, {rate:g}] Hz", rtde.MessageLevel.ERROR)
        if rtde.NOT_FOUND in types or bad_frequency:
            self.send(rtde.encode_setup_reply(P.CONTROL_PACKAGE_SETUP_OUTPUTS, 0 if with_id else None, types))
            return
        if frequency > rate:
            self.tell(f"output frequency {frequency:g} Hz is above the controller's {rate:g} Hz: "
                      f"streaming at {rate:g} Hz", rtde.MessageLevel.WARNING)
        recipe_id = len(self.outputs) + 1 if with_id else 1
        recipe = rtde.Recipe(recipe_id, names, tuple(types))
        every = max(1.0, rate / frequency)
        self.outputs[recipe_id] = OutputSubscription(recipe, every)
        self.send(rtde.encode_setup_reply(P.CONTROL_PACKAGE_SETUP_OUTPUTS, recipe_id if with_id else None, types))

    def _setup_inputs(self, payload: bytes) -> None:
        names = rtde.decode_setup_inputs(payload)
        types = [rtde.input_type(n) or rtde.NOT_FOUND for n in names]
        types = self.service.claim(self, names, types)
        if rtde.NOT_FOUND in types or rtde.IN_USE in types:
            self.send(rtde.encode_setup_reply(P.CONTROL_PACKAGE_SETUP_INPUTS, 0, types))
            return
        recipe_id = len(self.inputs) + 1
        self.inputs[recipe_id] = rtde.Recipe(recipe_id, names, tuple(types))
        self.send(rtde.encode_setup_reply(P.CONTROL_PACKAGE_SETUP_INPUTS, recipe_id, types))

    def wants_data(self, tick: int) -> bool:
        return self.started and any(tick >= sub.next_tick for sub in list(self.outputs.values()))

    def due(self, tick: int, values: dict[str, object]) -> list[bytes]:
        """The data packages this session should get at controller period `tick`."""
        if not self.started:
            return []
        out = []
        for sub in list(self.outputs.values()):
            if tick < sub.next_tick:
                continue
            if sub.next_tick == -math.inf:          # just started: send now and count from here
                sub.next_tick = tick
            late = tick - sub.next_tick
            if late >= 1.0:                         # its period was skipped (a busy host): the next one on the
                sub.next_tick += math.ceil(late / sub.every_ticks) * sub.every_ticks    # grid, never off it
                if tick < sub.next_tick:
                    continue
            out.append(rtde.encode_data(sub.recipe, values, with_recipe_id=self.protocol >= 2))
            sub.next_tick += sub.every_ticks
        return out


class RtdeService:
    """The RTDE server: its sessions, who owns which input field, and the stream."""

    def __init__(self, controller: RtdeController, host: str, port: int, log: EventLog) -> None:
        self.controller = controller
        self.log = log
        self.server = TcpServer("rtde", host, port, self._serve, log)
        self._lock = threading.Lock()
        self._sessions: dict[int, RtdeSession] = {}
        self._owners: dict[str, int] = {}

    def _serve(self, sock: socket.socket, peer: str, number: int) -> None:
        session = RtdeSession(self, sock, number)
        with self._lock:
            self._sessions[number] = session
        session.run()

    def claim(self, session: RtdeSession, names: tuple[str, ...], types: list[str]) -> list[str]:
        """Input fields owned by another connection come back `IN_USE`; the rest become this session's."""
        with self._lock:
            out = [rtde.IN_USE if t != rtde.NOT_FOUND and self._owners.get(n, session.number) != session.number
                   else t for n, t in zip(names, types, strict=True)]
            if rtde.IN_USE not in out and rtde.NOT_FOUND not in out:
                for n in names:
                    self._owners[n] = session.number
        return out

    def release(self, session: RtdeSession) -> None:
        with self._lock:
            self._sessions.pop(session.number, None)
            for name in [n for n, owner in self._owners.items() if owner == session.number]:
                del self._owners[name]

    def wants_data(self, tick: int) -> bool:
        """Whether any session has a package due at `tick` (the controller builds the values only then)."""
        with self._lock:
            sessions = list(self._sessions.values())
        return any(session.wants_data(tick) for session in sessions)

    def publish(self, tick: int, values: dict[str, object]) -> None:
        with self._lock:
            sessions = list(self._sessions.values())
        for session in sessions:
            packages = session.due(tick, values)
            if packages:
                session.offer(packages)
