"""The XR22417 hub as the host sees it: USB 2.0 hub class requests over pyusb.

`UsbHub.find(vid, pid, location=..., backend=...)` finds the hub by the board's VID:PID (and its host location such
as "1-2"); it reads the hub descriptor (GetHubDescriptor), each port's status (GetPortStatus), switches a port's
power with SetPortFeature/ClearPortFeature(PORT_POWER) and lists the device behind each port. Port power is switched
only when the hub says it switches ports one by one (LPSM in wHubCharacteristics); a ganged hub or one without
switching is refused with an error that says so, and a switch the hub accepts but does not carry out is reported.

It knows the USB 2.0 chapter 11 layouts and nothing of what sits behind the ports. The pyusb backend is whatever the
caller gives: libusb on the bench (None), the emulated tree in CI.
"""

from __future__ import annotations

import errno
import struct
import time
from dataclasses import dataclass

import usb.core

from hil.errors import DeviceDisconnected, DeviceError, ProtocolError

# bmRequestType values (direction | type | recipient) and requests
RT_HUB_IN = 0xA0          # IN, class, device: the hub itself
RT_HUB_OUT = 0x20
RT_PORT_IN = 0xA3         # IN, class, other: a port
RT_PORT_OUT = 0x23
GET_STATUS, CLEAR_FEATURE, SET_FEATURE, GET_DESCRIPTOR = 0, 1, 3, 6
HUB_DESCRIPTOR_TYPE = 0x29

# port feature selectors
PORT_CONNECTION, PORT_ENABLE, PORT_SUSPEND, PORT_OVER_CURRENT, PORT_RESET = 0, 1, 2, 3, 4
PORT_POWER, PORT_LOW_SPEED = 8, 9
C_PORT_CONNECTION, C_PORT_ENABLE, C_PORT_SUSPEND, C_PORT_OVER_CURRENT, C_PORT_RESET = 16, 17, 18, 19, 20
PORT_TEST, PORT_INDICATOR = 21, 22

# wPortStatus bits
ST_CONNECTION, ST_ENABLE, ST_SUSPEND, ST_OVER_CURRENT, ST_RESET = 0x0001, 0x0002, 0x0004, 0x0008, 0x0010
ST_POWER, ST_LOW_SPEED, ST_HIGH_SPEED, ST_TEST, ST_INDICATOR = 0x0100, 0x0200, 0x0400, 0x0800, 0x1000

#: wHubCharacteristics bits 1:0 (logical power switching mode) as the board file names them
LPSM = {0: "ganged", 1: "per-port", 2: "none", 3: "none"}
LPSM_BITS = {"ganged": 0, "per-port": 1, "none": 2}
OCPM = {0: "global", 1: "per-port", 2: "none", 3: "none"}


@dataclass(frozen=True)
class HubDescriptor:
    """The USB 2.0 hub descriptor (type 0x29)."""

    ports: int
    characteristics: int
    power_on_to_good_ms: int          # bPwrOn2PwrGood is in 2 ms units
    controller_current_ma: int
    removable: tuple[bool, ...]       # per port 1..n: False where DeviceRemovable marks a soldered device

    @property
    def power_switching(self) -> str:
        """"per-port", "ganged" or "none"."""
        return LPSM[self.characteristics & 0x3]

    @property
    def compound(self) -> bool:
        return bool(self.characteristics & 0x4)

    @property
    def over_current(self) -> str:
        return OCPM[self.characteristics >> 3 & 0x3]

    @property
    def port_indicators(self) -> bool:
        return bool(self.characteristics & 0x80)

    def encode(self) -> bytes:
        n = (self.ports + 1 + 7) // 8             # bitmap bytes: bit 0 is reserved, bit k is port k
        removable = sum(1 << k for k, r in enumerate(self.removable, start=1) if not r)
        body = struct.pack("<BBHBB", HUB_DESCRIPTOR_TYPE, self.ports, self.characteristics,
                           self.power_on_to_good_ms // 2, self.controller_current_ma)
        body += removable.to_bytes(n, "little") + b"\xff" * n     # PortPwrCtrlMask: all ones (USB 1.0 compat)
        return bytes([len(body) + 1]) + body

    @classmethod
    def decode(cls, data: bytes) -> HubDescriptor:
        if len(data) < 7:
            raise ProtocolError(f"hub descriptor of {len(data)} bytes, at least 7 expected")
        length, kind, ports, chars, pwr2good, current = struct.unpack_from("<BBBHBB", data)
        if kind != HUB_DESCRIPTOR_TYPE:
            raise ProtocolError(f"descriptor type 0x{kind:02x} is not a hub descriptor (0x29)")
        if not 1 <= ports <= 255:
            raise ProtocolError(f"hub descriptor says {ports} ports")
        n = (ports + 1 + 7) // 8
        if length < 7 + 2 * n or len(data) < 7 + 2 * n:
            raise ProtocolError(f"hub descriptor of {min(length, len(data))} bytes is too short for {ports} ports")
        removable_bits = int.from_bytes(data[7:7 + n], "little")
        return cls(ports, chars, pwr2good * 2, current,
                   tuple(not removable_bits >> k & 1 for k in range(1, ports + 1)))


@dataclass(frozen=True)
class PortStatus:
    """wPortStatus and wPortChange of one port."""

    port: int
    status: int
    change: int

    connected = property(lambda self: bool(self.status & ST_CONNECTION))
    enabled = property(lambda self: bool(self.status & ST_ENABLE))
    suspended = property(lambda self: bool(self.status & ST_SUSPEND))
    over_current = property(lambda self: bool(self.status & ST_OVER_CURRENT))
    resetting = property(lambda self: bool(self.status & ST_RESET))
    powered = property(lambda self: bool(self.status & ST_POWER))

    @property
    def speed(self) -> str:
        if not self.connected:
            return "none"
        return "low" if self.status & ST_LOW_SPEED else "high" if self.status & ST_HIGH_SPEED else "full"

    def encode(self) -> bytes:
        return struct.pack("<HH", self.status, self.change)

    @classmethod
    def decode(cls, port: int, data: bytes) -> PortStatus:
        if len(data) != 4:
            raise ProtocolError(f"port {port} status of {len(data)} bytes, expected 4")
        status, change = struct.unpack("<HH", bytes(data))
        return cls(port, status, change)

    def __str__(self) -> str:
        flags = [name for name, on in (("power", self.powered), ("connect", self.connected),
                                       ("enable", self.enabled), ("suspend", self.suspended),
                                       ("over-current", self.over_current), ("reset", self.resetting)) if on]
        return f"port {self.port}: {' '.join(flags) or 'off'}" + (f" ({self.speed} speed)" if self.connected else "")


def location_of(dev: usb.core.Device) -> str:
    """The sysfs-style location of a device: "<bus>-<port>.<port>..." (a root hub is "usb<bus>")."""
    ports = tuple(dev.port_numbers or ())
    return f"{dev.bus}-{'.'.join(map(str, ports))}" if ports else f"usb{dev.bus}"


class UsbHub:
    """One hub on the host: its descriptor, ports, port power and children."""

    def __init__(self, device: usb.core.Device, *, name: str | None = None, timeout_ms: int = 1000) -> None:
        self.device = device
        self.location = location_of(device)
        self.name = name or f"hub {self.location} ({device.idVendor:04x}:{device.idProduct:04x})"
        self.timeout_ms = timeout_ms
        self._descriptor: HubDescriptor | None = None

    @classmethod
    def find(cls, vid: int, pid: int, *, location: str | None = None, backend: object | None = None,
             name: str | None = None) -> UsbHub:
        """The hub with this VID:PID (at `location` when given); `DeviceError` says what was there instead."""
        found = list(usb.core.find(find_all=True, idVendor=vid, idProduct=pid, backend=backend))
        at = [d for d in found if location is None or location_of(d) == location]
        what = f"hub {vid:04x}:{pid:04x}" + (f" at {location}" if location else "")
        if not at:
            elsewhere = ", ".join(location_of(d) for d in found)
            raise DeviceError("not found" + (f" (there is one at {elsewhere})" if elsewhere else
                                             ": is the ring plugged in, and is the board file's hub PID right?"),
                              where=name or what)
        if len(at) > 1:
            raise DeviceError(f"{len(at)} hubs match at {', '.join(location_of(d) for d in at)}: give its location",
                              where=name or what)
        return cls(at[0], name=name)

    # -- reading -------------------------------------------------------------------------------------------

    def descriptor(self) -> HubDescriptor:
        if self._descriptor is None:
            data = self._ctrl(RT_HUB_IN, GET_DESCRIPTOR, HUB_DESCRIPTOR_TYPE << 8, 0, 71, "GetHubDescriptor")
            self._descriptor = HubDescriptor.decode(bytes(data))
        return self._descriptor

    @property
    def ports(self) -> int:
        return self.descriptor().ports

    @property
    def power_switching(self) -> str:
        """"per-port", "ganged" or "none", as the hub's descriptor says."""
        return self.descriptor().power_switching

    def port_status(self, port: int) -> PortStatus:
        self._check_port(port)
        data = self._ctrl(RT_PORT_IN, GET_STATUS, 0, port, 4, f"GetPortStatus(port {port})")
        return PortStatus.decode(port, bytes(data))

    def children(self) -> dict[int, usb.core.Device]:
        """The device enumerated behind each port (ports with nothing are left out)."""
        mine = tuple(self.device.port_numbers or ())
        out = {}
        for dev in usb.core.find(find_all=True, backend=self.device.backend):
            ports = tuple(dev.port_numbers or ())
            if dev.bus == self.device.bus and len(ports) == len(mine) + 1 and ports[:-1] == mine:
                out[ports[-1]] = dev
        return dict(sorted(out.items()))

    # -- port power ----------------------------------------------------------------------------------------

    def set_port_power(self, port: int, on: bool, *, settle: bool = True) -> PortStatus:
        """Switch one port's VBUS; refused unless the hub switches ports one by one. Returns the new status."""
        self._check_port(port)
        mode = self.power_switching
        if mode != "per-port":
            what = ("switches power to all ports together (ganged): switching port "
                    f"{port} {'on' if on else 'off'} would switch every port" if mode == "ganged"
                    else "has no port power switching: its ports are always powered")
            raise DeviceError(f"port {port}: the hub {what}", where=self.name)
        request = SET_FEATURE if on else CLEAR_FEATURE
        self._ctrl(RT_PORT_OUT, request, PORT_POWER, port, None,
                   f"{'Set' if on else 'Clear'}PortFeature(PORT_POWER, port {port})")
        if on and settle:
            time.sleep(self.descriptor().power_on_to_good_ms / 1000)
        status = self.port_status(port)
        if status.powered != on:
            raise DeviceError(
                f"port {port} is still {'off' if on else 'powered'} after "
                f"{'Set' if on else 'Clear'}PortFeature(PORT_POWER): the hub does not switch its VBUS",
                where=self.name)
        return status

    def power_cycle(self, port: int, off_s: float = 0.5) -> PortStatus:
        self.set_port_power(port, False)
        time.sleep(off_s)
        return self.set_port_power(port, True)

    # -- plumbing ------------------------------------------------------------------------------------------

    def _check_port(self, port: int) -> None:
        if not 1 <= port <= self.ports:
            raise DeviceError(f"no port {port}: the hub has ports 1..{self.ports}", where=self.name)

    def _ctrl(self, rt: int, request: int, value: int, index: int, length: int | None, what: str):
        try:
            return self.device.ctrl_transfer(rt, request, value, index, length, self.timeout_ms)
        except usb.core.USBError as err:
            if err.errno == errno.ENODEV:
                raise DeviceDisconnected(f"{what}: the hub is gone", where=self.name) from None
            if err.errno == errno.EPIPE:
                raise DeviceError(f"{what}: the hub stalled the request", where=self.name) from None
            if err.errno in (errno.EACCES, errno.EPERM):
                raise DeviceError(f"{what}: no permission (install the udev rules: pcb-tools udev-rules)",
                                  where=self.name) from None
            raise DeviceError(f"{what}: {err}", where=self.name) from None
