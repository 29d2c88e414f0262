"""Which serial ports belong to which slot: discovery by physical USB location, never by enumeration order.

Six modules carry the same CP2105 VID:PID, so only where a port sits tells them apart. pyserial reports a USB
serial port's location as `<bus>-<port>.<port>...:<config>.<interface>` (e.g. `1-2.3:1.0`); behind the ring hub at
`1-2` that is hub port 3, interface 0, which the board file maps to a slot and to CLI (interface 0) or data
(interface 1). The CP2105's serial number comes along as a second identity.

Port records come from a provider: on the bench `serial.tools.list_ports.comports` (sysfs underneath); in emulation
the emulated rig's provider, which yields the same `ListPortInfo` records for the modules that are powered. This
module takes whichever it is given and never looks at the system itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from hil.board import Board
from hil.errors import InputError


class PortInfo(Protocol):
    """The fields of pyserial's `ListPortInfo` that discovery reads."""

    device: str
    vid: int | None
    pid: int | None
    serial_number: str | None
    location: str | None


PortProvider = Callable[[], Iterable[Any]]


@dataclass(frozen=True)
class UsbLocation:
    """A sysfs USB path: bus, the port chain from the root hub, and (for an interface) configuration and number."""

    bus: int
    ports: tuple[int, ...]
    config: int | None = None
    interface: int | None = None

    @classmethod
    def parse(cls, text: object) -> UsbLocation:
        """Parse `1-2.3`, `1-2.3:1.0`; anything else raises `InputError` saying what a location looks like."""
        def bad() -> InputError:
            return InputError(f"{text!r} is not a USB location (<bus>-<port>[.<port>...][:<config>.<interface>])")

        if not isinstance(text, str):
            raise bad()
        device, colon, iface = text.partition(":")
        bus, dash, chain = device.partition("-")
        numbers = chain.split(".")
        if not (dash and _number(bus) and all(_number(p) for p in numbers)):
            raise bad()
        ports = tuple(int(p) for p in numbers)
        if int(bus) < 1 or not all(1 <= p <= 255 for p in ports) or len(ports) > 7:
            raise bad()
        if not colon:
            return cls(int(bus), ports)
        config, dot, number = iface.partition(".")
        if not (dot and _number(config) and _number(number)):
            raise bad()
        return cls(int(bus), ports, int(config), int(number))

    @property
    def device(self) -> str:
        return f"{self.bus}-{'.'.join(map(str, self.ports))}"

    def __str__(self) -> str:
        return self.device + (f":{self.config}.{self.interface}" if self.interface is not None else "")

    def port_under(self, hub: UsbLocation) -> int | None:
        """The hub port this location hangs on when it sits directly behind `hub`, else None."""
        if self.bus == hub.bus and len(self.ports) == len(hub.ports) + 1 and self.ports[:-1] == hub.ports:
            return self.ports[-1]
        return None


def _number(text: str) -> bool:
    return text.isascii() and text.isdigit() and len(text) <= 3


@dataclass(frozen=True)
class SlotPorts:
    """One slot's serial ports as found on the hub."""

    slot: int
    hub_port: int
    location: str                 # the CP2105's USB location, e.g. "1-2.3"
    cli: str | None = None
    data: str | None = None
    serial: str | None = None     # the CP2105's serial number

    @property
    def complete(self) -> bool:
        return self.cli is not None and self.data is not None


@dataclass(frozen=True)
class StrayPort:
    """A port of the modules' bridge that discovery could not give to a slot, and why."""

    device: str
    location: str | None
    reason: str


@dataclass
class Discovery:
    slots: dict[int, SlotPorts] = field(default_factory=dict)
    stray: list[StrayPort] = field(default_factory=list)

    def at_hub_port(self, hub_port: int) -> SlotPorts | None:
        return next((s for s in self.slots.values() if s.hub_port == hub_port), None)

    def hub_ports(self) -> set[int]:
        return {s.hub_port for s in self.slots.values()}


def discover(board: Board, hub_location: str, ports: Iterable[Any]) -> Discovery:
    """Give every port of the modules' bridge behind the ring hub to its slot; the rest are stray, with a reason."""
    hub = UsbLocation.parse(hub_location)
    radar = board.radar_usb
    found: dict[int, dict[str, Any]] = {}
    stray: list[StrayPort] = []
    for info in ports:
        if (getattr(info, "vid", None), getattr(info, "pid", None)) != (radar.id.vid, radar.id.pid):
            continue
        device, text = str(getattr(info, "device", "?")), getattr(info, "location", None)
        try:
            where = UsbLocation.parse(text)
        except InputError as err:
            stray.append(StrayPort(device, text, err.message))
            continue
        port = where.port_under(hub)
        if port is None:
            stray.append(StrayPort(device, str(where), f"not behind the ring hub at {hub_location}"))
            continue
        slot = board.slot_at_port(port)
        if slot is None:
            stray.append(StrayPort(device, str(where), f"on hub port {port}, which no slot of the board uses"))
            continue
        if where.interface not in (radar.cli_interface, radar.data_interface):
            stray.append(StrayPort(device, str(where), f"interface {where.interface} is neither CLI nor data"))
            continue
        role = "cli" if where.interface == radar.cli_interface else "data"
        entry = found.setdefault(slot.index, {"hub_port": port, "location": where.device})
        if role in entry:
            stray.append(StrayPort(device, str(where), f"a second {role} port for slot {slot.index}"))
            continue
        entry[role] = device
        entry.setdefault("serial", getattr(info, "serial_number", None))
    slots = {k: SlotPorts(k, v["hub_port"], v["location"], v.get("cli"), v.get("data"), v.get("serial"))
             for k, v in sorted(found.items())}
    return Discovery(slots, stray)
