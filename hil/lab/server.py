"""A rig's devices served on TCP from its bench host, for a labgrid place (`hil lab serve`).

`RigServer(description, devices, host, base_port)` listens on the ports of `hil.lab.layout.Layout`: each slot's
CLI and data port over RFC 2217 (`hil.lab.rfc2217`; a connection opens whatever port the slot has at that moment,
found by its USB location as bring-up finds it, and is refused while the module is off), the sequencer's raw HID
(`hil.lab.hidtcp`) and the host's serial ports with their locations (`hil.lab.portlist`). The devices are the
bench host's own (`hil.rigs.bench_devices`) or an emulated rig's (`EmulatedRig.devices`): the server never asks
which. The labgrid exporter then exports these ports as NetworkSerialPort and NetworkService resources
(`hil.lab.export`), so the coordinator can hand the rig to whoever acquires its place.
"""

from __future__ import annotations

import os
import socket
import threading
from collections.abc import Callable
from typing import Any

from hil.errors import InputError
from hil.lab.hidtcp import serve_hid
from hil.lab.layout import Layout
from hil.lab.portlist import serve_ports
from hil.lab.rfc2217 import Rfc2217Port
from hil.rig import RigDescription, RigDevices
from hil.usb.discovery import discover


class TcpService:
    """A listener on `host:port` that hands each connection to `handle` on a thread of its own."""

    def __init__(self, host: str, port: int, handle: Callable[[socket.socket], None], *, name: str) -> None:
        self.name = name
        try:
            self._listener = socket.create_server((host, port))
        except OSError as err:
            raise InputError(f"cannot listen on {host}:{port} for the {name}: {err}") from None
        self.host, self.port = self._listener.getsockname()[:2]
        self._handle = handle
        self._thread = threading.Thread(target=self._accept, name=name, daemon=True)

    def start(self) -> TcpService:
        self._thread.start()
        return self

    def _accept(self) -> None:
        while True:
            try:
                sock, _ = self._listener.accept()
            except OSError:
                return
            threading.Thread(target=self._handle, args=(sock,), name=f"{self.name} client", daemon=True).start()

    def close(self) -> None:
        try:
            self._listener.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._listener.close()
        if self._thread.ident is not None:          # started: a server that failed to build closes unstarted ones
            self._thread.join(1.0)


class RigServer:
    """Serve one rig's devices (see the module docstring); `close()` stops every listener and connection."""

    def __init__(self, description: RigDescription, devices: RigDevices, *, host: str = "127.0.0.1",
                 base_port: int, extra: dict[int, Callable[[socket.socket], None]] | None = None) -> None:
        self.description = description
        self.board = description.board
        self.devices = devices
        self.layout = Layout(base_port, len(self.board.slots))
        self.host = host
        self.ports: dict[tuple[int, str], Rfc2217Port] = {}
        self.services: list[TcpService] = []
        try:
            for slot in self.board.slots:
                for role, port in (("cli", self.layout.cli(slot.index)), ("data", self.layout.data(slot.index))):
                    try:
                        self.ports[slot.index, role] = Rfc2217Port(self._locator(slot.index, role), host, port,
                                                                   name=f"slot {slot.index} {role}")
                    except OSError as err:
                        raise InputError(f"cannot listen on {host}:{port} for slot {slot.index} {role}: {err}") from None
            self.services.append(TcpService(host, self.layout.sequencer, self._serve_sequencer, name="sequencer"))
            self.services.append(TcpService(host, self.layout.portlist, self._serve_portlist, name="port list"))
            for port, handle in (extra or {}).items():
                self.services.append(TcpService(host, port, handle, name=f"service on {port}"))
        except BaseException:
            self.close()
            raise

    def start(self) -> RigServer:
        for p in self.ports.values():
            p.start()
        for s in self.services:
            s.start()
        return self

    # -- where each device is now ----------------------------------------------------------------------------

    def _discover(self) -> dict[int, Any]:
        return discover(self.board, self.description.hub_location, self.devices.port_provider()).slots

    def _locator(self, slot: int, role: str) -> Callable[[], str | None]:
        def locate() -> str | None:
            found = self._discover().get(slot)
            if found is not None and getattr(found, role):
                return getattr(found, role)
            named = getattr(self.description.ports(slot), role)       # a bench rig file may name the path
            return named if named and ("://" in named or os.path.exists(named)) else None
        return locate

    def _served(self) -> Callable[[str], int | None]:
        where: dict[str, int] = {}
        for k, found in self._discover().items():
            if found.cli:
                where[found.cli] = self.layout.cli(k)
            if found.data:
                where[found.data] = self.layout.data(k)
        return where.get

    # -- the services ------------------------------------------------------------------------------------------

    def _serve_sequencer(self, sock: socket.socket) -> None:
        serve_hid(sock, self.devices.hid_factory)

    def _serve_portlist(self, sock: socket.socket) -> None:
        served = self._served()
        serve_ports(sock, self.devices.port_provider(), served)

    def urls(self) -> dict[str, str]:
        """What each device is served as, by the resource name the exporter configuration gives it."""
        out = {f"slot{k}-{role}": p.url for (k, role), p in sorted(self.ports.items())}
        out["sequencer"] = f"hidtcp://{self.host}:{self.layout.sequencer}"
        out["ports"] = f"portlist://{self.host}:{self.layout.portlist}"
        return out

    def close(self) -> None:
        for p in self.ports.values():
            p.close()
        for s in self.services:
            s.close()
