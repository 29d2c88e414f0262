"""The emulated USB tree: a pyusb backend (`usb.backend.IBackend`) with real descriptors.

`EmulatedUsb(board, hub_location)` presents the host's root hub, any hubs between it and the ring (for a location
such as "3-1.4"), the board's XR22417 at `hub_location`, and whatever is plugged into the XR22417's ports: the
emulated rig plugs the sequencer at port 7 and a CP2105 for each module that has power. Pass it as `backend=` to
`usb.core.find` and every pyusb call works on it: descriptors, strings, configuration, kernel-driver state and the
hub class requests (GetHubDescriptor, GetPortStatus, Set/ClearPortFeature, the status-change endpoint).

Behaviour that matters to the bring-up:
- a device plugged with `after_s` appears (on `find`, in GetPortStatus) only once that much time has passed, with a
  fresh address, as after a real enumeration;
- port power follows the hub's switching mode (`per-port`, `ganged`: the gang is powered while any of its ports is,
  `none`: always powered, the requests accepted and without effect); a port without VBUS shows no device, and a
  device that keeps sitting in the port enumerates again once VBUS returns;
- listeners (`on_port_power`) hear every change of a ring-hub port's VBUS, outside the tree's lock: that is how the
  emulated rig cuts a module's supply when its hub port goes dark.
Requests a real device would stall get `USBError` with errno EPIPE; a vanished device gets ENODEV.
"""

from __future__ import annotations

import array
import errno
import itertools
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import SimpleNamespace

import usb.backend
import usb.core
import usb.util

from hil.board import Board
from hil.usb import hub as ch11
from hil.usb.emulator.devices import (
    CONFIGURATION,
    DEVICE,
    HID_REPORT,
    STRING,
    DeviceModel,
    generic_hub,
    root_hub,
    xr22417,
)

# libusb's error codes with the errno pyusb attaches to them
_ERRORS = {
    errno.EPIPE: (-9, "Pipe error"),
    errno.ENODEV: (-4, "No such device (it may have been disconnected)"),
    errno.EBUSY: (-6, "Resource busy"),
    errno.ETIMEDOUT: (-7, "Operation timed out"),
    errno.EINVAL: (-2, "Invalid parameter"),
    errno.ENOSYS: (-12, "Operation not supported or unimplemented on this platform"),
}


def _usb_error(code: int, detail: str = "") -> usb.core.USBError:
    libusb_code, text = _ERRORS[code]
    return usb.core.USBError(f"{text}{': ' + detail if detail else ''}", libusb_code, code)


@dataclass
class _Ports:
    """The downstream side of one emulated hub."""

    count: int
    mode: str                                   # "per-port", "ganged" or "none"
    power: dict[int, bool] = field(default_factory=dict)      # each port's logical power state
    children: dict[int, _Node] = field(default_factory=dict)
    seen_connected: dict[int, bool] = field(default_factory=dict)
    change: dict[int, int] = field(default_factory=dict)
    disabled: set[int] = field(default_factory=set)
    suspended: set[int] = field(default_factory=set)

    def vbus(self, port: int) -> bool:
        if self.mode == "none":
            return True
        if self.mode == "ganged":
            return any(self.power.get(p, True) for p in range(1, self.count + 1))
        return self.power.get(port, True)


@dataclass(eq=False)
class _Node:
    """One device in the tree; pyusb's opaque `dev`."""

    model: DeviceModel
    bus: int
    ports: tuple[int, ...]
    parent: _Node | None
    address: int
    ready_at: float
    enumeration_delay_s: float
    tag: object = None
    hub: _Ports | None = None
    detached: set[int] = field(default_factory=set)
    claimed: set[int] = field(default_factory=set)
    alternate: dict[int, int] = field(default_factory=dict)

    @property
    def downstream(self) -> _Ports:
        """The hub side of this node; only hubs (`model.hub` set) have one."""
        if self.hub is None:
            raise TypeError(f"{self.model.strings.get(self.model.product, 'the device')} at {self.ports} is not a hub")
        return self.hub


@dataclass(eq=False)
class _Handle:
    node: _Node


class EmulatedUsb(usb.backend.IBackend):
    """The ring's USB tree on one emulated bus; `plug`/`unplug` change what sits on the ring hub's ports."""

    def __init__(self, board: Board, hub_location: str = "1-2", *, power_switching: str | None = None) -> None:
        bus_text, _, chain_text = hub_location.partition("-")
        chain = tuple(int(p) for p in chain_text.split("."))
        self.board = board
        self.bus = int(bus_text)
        self.on_port_power: list[Callable[[int, bool], None]] = []
        self._lock = threading.RLock()
        self._addresses = itertools.count(1)
        now = time.monotonic()
        self.root = self._node(root_hub(max(8, chain[0])), (), None, now, 0.0)
        parent = self.root
        for depth, port in enumerate(chain):
            model = xr22417(board, power_switching) if depth == len(chain) - 1 else generic_hub(max(4, chain[depth + 1]))
            parent = self._attach(parent, port, model, now, 0.0)
        self.ring_hub = parent
        self.ring_hub_ports = chain

    # -- the bench side: what is plugged where ----------------------------------------------------------------

    def plug(self, port: int, model: DeviceModel, *, after_s: float = 0.0, tag: object = None) -> None:
        """Plug `model` into ring-hub port `port`; it enumerates `after_s` from now (and again after each VBUS loss)."""
        with self._lock:
            self._check_port(port)
            self._attach(self.ring_hub, port, model, time.monotonic(), after_s, tag)

    def unplug(self, port: int) -> None:
        with self._lock:
            self._check_port(port)
            self.ring_hub.downstream.children.pop(port, None)

    def plugged(self, port: int) -> tuple[DeviceModel, object] | None:
        """What is in the port, enumerated or not: (model, tag)."""
        with self._lock:
            node = self.ring_hub.downstream.children.get(port)
            return (node.model, node.tag) if node else None

    def enumerated(self, port: int) -> tuple[DeviceModel, object] | None:
        """What the host sees at the port right now: (model, tag) or None."""
        with self._lock:
            node = self.ring_hub.downstream.children.get(port)
            return (node.model, node.tag) if node is not None and self._visible(node) else None

    def vbus(self, port: int) -> bool:
        with self._lock:
            return self.ring_hub.downstream.vbus(port)

    @property
    def power_switching(self) -> str:
        return self.ring_hub.downstream.mode

    def location(self, port: int) -> str:
        return f"{self.bus}-{'.'.join(map(str, self.ring_hub_ports + (port,)))}"

    # -- tree plumbing -----------------------------------------------------------------------------------------

    def _check_port(self, port: int) -> None:
        if not 1 <= port <= self.ring_hub.downstream.count:
            raise ValueError(f"the ring hub has ports 1..{self.ring_hub.downstream.count}, not {port}")

    def _node(self, model: DeviceModel, ports: tuple[int, ...], parent: _Node | None, now: float,
              delay_s: float, tag: object = None) -> _Node:
        hub = _Ports(model.hub.ports, model.hub.power_switching) if model.hub else None
        return _Node(model, self.bus, ports, parent, next(self._addresses), now + delay_s, delay_s, tag, hub)

    def _attach(self, parent: _Node, port: int, model: DeviceModel, now: float, delay_s: float,
                tag: object = None) -> _Node:
        node = self._node(model, parent.ports + (port,), parent, now, delay_s, tag)
        parent.downstream.children[port] = node
        return node

    def _visible(self, node: _Node, now: float | None = None) -> bool:
        now = time.monotonic() if now is None else now
        while node.parent is not None:
            parent = node.parent
            port = node.ports[-1]
            if parent.downstream.children.get(port) is not node or not parent.downstream.vbus(port) or now < node.ready_at:
                return False
            node = parent
        return True

    def _walk(self, node: _Node) -> Iterator[_Node]:
        yield node
        if node.hub:
            for port in sorted(node.hub.children):
                yield from self._walk(node.hub.children[port])

    def _set_port_power(self, node: _Node, port: int, on: bool) -> list[tuple[int, bool]]:
        """Switch a port's logical power; returns the ring-hub VBUS edges to announce."""
        ports = node.downstream
        before = {p: ports.vbus(p) for p in range(1, ports.count + 1)}
        ports.power[port] = on
        now = time.monotonic()
        edges = []
        for p in range(1, ports.count + 1):
            after = ports.vbus(p)
            if after == before[p]:
                continue
            child = ports.children.get(p)
            if after and child is not None:          # still in the socket: enumerates again, with a new address
                child.address, child.ready_at = next(self._addresses), now + child.enumeration_delay_s
            if node is self.ring_hub:
                edges.append((p, after))
        return edges

    def _announce(self, edges: list[tuple[int, bool]]) -> None:
        for port, on in edges:
            for listener in list(self.on_port_power):
                listener(port, on)

    # -- IBackend --------------------------------------------------------------------------------------------

    def enumerate_devices(self) -> Iterator[_Node]:
        with self._lock:
            now = time.monotonic()
            found = [n for n in self._walk(self.root) if self._visible(n, now)]
        return iter(sorted(found, key=lambda n: n.address))

    def get_parent(self, dev: _Node) -> _Node | None:
        return dev.parent

    def get_device_descriptor(self, dev: _Node) -> SimpleNamespace:
        m = dev.model
        return SimpleNamespace(
            bLength=18, bDescriptorType=DEVICE, bcdUSB=m.bcd_usb, bDeviceClass=m.cls, bDeviceSubClass=m.subclass,
            bDeviceProtocol=m.protocol, bMaxPacketSize0=m.max_packet0, idVendor=m.vid, idProduct=m.pid,
            bcdDevice=m.bcd_device, iManufacturer=m.manufacturer, iProduct=m.product, iSerialNumber=m.serial,
            bNumConfigurations=1, address=dev.address, bus=dev.bus,
            port_number=dev.ports[-1] if dev.ports else 0, port_numbers=dev.ports, speed=m.speed,
        )

    def get_configuration_descriptor(self, dev: _Node, config: int) -> SimpleNamespace:
        if config != 0:
            raise IndexError(f"configuration {config}: the device has one")
        m = dev.model
        raw = m.configuration_descriptor()
        return SimpleNamespace(
            bLength=9, bDescriptorType=CONFIGURATION, wTotalLength=len(raw), bNumInterfaces=m.interface_count,
            bConfigurationValue=1, iConfiguration=0, bmAttributes=m.attributes,
            bMaxPower=min(m.max_power_ma // 2, 255), extra_descriptors=[],
        )

    def _interface(self, dev: _Node, intf: int, alt: int, config: int):
        if config != 0:
            raise IndexError(f"configuration {config}")
        numbers = sorted({i.number for i in dev.model.interfaces})
        if not 0 <= intf < len(numbers):
            raise IndexError(f"interface {intf}")
        alts = [i for i in dev.model.interfaces if i.number == numbers[intf]]
        if not 0 <= alt < len(alts):
            raise IndexError(f"alternate setting {alt} of interface {intf}")
        return alts[alt]

    def get_interface_descriptor(self, dev: _Node, intf: int, alt: int, config: int) -> SimpleNamespace:
        i = self._interface(dev, intf, alt, config)
        return SimpleNamespace(
            bLength=9, bDescriptorType=4, bInterfaceNumber=i.number, bAlternateSetting=i.alternate,
            bNumEndpoints=len(i.endpoints), bInterfaceClass=i.cls, bInterfaceSubClass=i.subclass,
            bInterfaceProtocol=i.protocol, iInterface=i.string, extra_descriptors=list(i.extra),
        )

    def get_endpoint_descriptor(self, dev: _Node, ep: int, intf: int, alt: int, config: int) -> SimpleNamespace:
        i = self._interface(dev, intf, alt, config)
        if not 0 <= ep < len(i.endpoints):
            raise IndexError(f"endpoint {ep}")
        e = i.endpoints[ep]
        return SimpleNamespace(
            bLength=7, bDescriptorType=5, bEndpointAddress=e.address, bmAttributes=e.attributes,
            wMaxPacketSize=e.max_packet, bInterval=e.interval, bRefresh=0, bSynchAddress=0, extra_descriptors=[],
        )

    def _live(self, handle: _Handle) -> _Node:
        with self._lock:
            if not self._visible(handle.node):
                raise _usb_error(errno.ENODEV)
        return handle.node

    def open_device(self, dev: _Node) -> _Handle:
        handle = _Handle(dev)
        self._live(handle)
        return handle

    def close_device(self, dev_handle: _Handle) -> None:
        dev_handle.node.claimed.clear()

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        self._live(dev_handle)
        if config_value not in (0, 1):
            raise _usb_error(errno.EINVAL, f"configuration {config_value}")

    def get_configuration(self, dev_handle: _Handle) -> int:
        self._live(dev_handle)
        return 1

    def set_interface_altsetting(self, dev_handle: _Handle, intf: int, altsetting: int) -> None:
        node = self._live(dev_handle)
        if not any(i.number == intf and i.alternate == altsetting for i in node.model.interfaces):
            raise _usb_error(errno.EINVAL, f"interface {intf} has no alternate setting {altsetting}")
        node.alternate[intf] = altsetting

    def _driver(self, node: _Node, intf: int) -> str | None:
        drivers = [i.kernel_driver for i in node.model.interfaces if i.number == intf]
        if not drivers:
            raise _usb_error(errno.EINVAL, f"no interface {intf}")
        return drivers[0] if intf not in node.detached else None

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        node = self._live(dev_handle)
        driver = self._driver(node, intf)
        if driver is not None:
            raise _usb_error(errno.EBUSY, f"the {driver} kernel driver holds interface {intf}")
        node.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        dev_handle.node.claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: int) -> bool:
        return self._driver(self._live(dev_handle), intf) is not None

    def detach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        node = self._live(dev_handle)
        self._driver(node, intf)
        node.detached.add(intf)

    def attach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        node = self._live(dev_handle)
        if intf in node.claimed:
            raise _usb_error(errno.EBUSY, f"interface {intf} is claimed")
        node.detached.discard(intf)

    def clear_halt(self, dev_handle: _Handle, ep: int) -> None:
        self._live(dev_handle)

    def reset_device(self, dev_handle: _Handle) -> None:
        self._live(dev_handle)

    def _not_here(self, dev_handle: _Handle, *args: object) -> int:
        node = self._live(dev_handle)
        raise _usb_error(errno.ENOSYS, f"{node.model.strings.get(node.model.product, 'the device')}: the emulated"
                         " tree carries descriptors and hub requests; UART traffic runs on pseudo-terminals and the"
                         " sequencer's reports on its emulated HID handle")

    bulk_write = bulk_read = iso_write = iso_read = intr_write = _not_here

    def intr_read(self, dev_handle: _Handle, ep: int, intf: int, buff: array.array, timeout: int) -> int:
        """A hub's status-change endpoint: bit 0 the hub, bit k a change on port k."""
        node = self._live(dev_handle)
        if node.hub is None:
            return self._not_here(dev_handle)
        deadline = time.monotonic() + (timeout or 1000) / 1000
        while True:
            with self._lock:
                bitmap = 0
                for port in range(1, node.hub.count + 1):
                    if self._port_status(node, port).change:
                        bitmap |= 1 << port
            if bitmap:
                data = bitmap.to_bytes((node.hub.count + 1 + 7) // 8, "little")[:len(buff)]
                buff[:len(data)] = array.array("B", data)
                return len(data)
            if time.monotonic() >= deadline:
                raise _usb_error(errno.ETIMEDOUT)
            time.sleep(0.005)

    def ctrl_transfer(self, dev_handle: _Handle, bmRequestType: int, bRequest: int, wValue: int, wIndex: int,
                      data: array.array, timeout: int) -> int:
        node = self._live(dev_handle)
        edges: list[tuple[int, bool]] = []
        with self._lock:
            reply = self._control(node, bmRequestType, bRequest, wValue, wIndex, len(data), edges)
        self._announce(edges)
        if bmRequestType & 0x80:
            out = reply[:len(data)]
            data[:len(out)] = array.array("B", out)
            return len(out)
        return len(data)

    # -- control requests --------------------------------------------------------------------------------------

    def _control(self, node: _Node, rt: int, request: int, value: int, index: int, length: int,
                 edges: list[tuple[int, bool]]) -> bytes:
        kind, recipient = rt & 0x60, rt & 0x1F
        m = node.model
        if kind == 0x00:                                           # standard
            if request == 6 and rt & 0x80:
                dtype, dindex = value >> 8, value & 0xFF
                if recipient == 0 and dtype == DEVICE:
                    return m.device_descriptor()
                if recipient == 0 and dtype == CONFIGURATION and dindex == 0:
                    return m.configuration_descriptor()
                if recipient == 0 and dtype == STRING and (s := m.string_descriptor(dindex)) is not None:
                    return s
                if recipient == 1 and dtype == HID_REPORT and m.hid_report and index == 0:
                    return m.hid_report
            elif request == 0 and rt & 0x80:                       # GET_STATUS
                return bytes([1 if recipient == 0 and m.attributes & 0x40 else 0, 0])
            elif request == 8 and rt & 0x80:                       # GET_CONFIGURATION
                return b"\x01"
            elif request in (1, 3, 9, 11) and not rt & 0x80:       # CLEAR/SET_FEATURE, SET_CONFIGURATION, SET_INTERFACE
                return b""
        elif kind == 0x20 and node.hub is not None:                # hub class
            if (rt == ch11.RT_HUB_IN and request == ch11.GET_DESCRIPTOR and value >> 8 == ch11.HUB_DESCRIPTOR_TYPE
                    and m.hub is not None):                        # a node has `hub` exactly when its model does
                return m.hub.encode()
            if rt == ch11.RT_HUB_IN and request == ch11.GET_STATUS:
                return bytes(4)
            if rt == ch11.RT_HUB_OUT and request in (ch11.CLEAR_FEATURE, ch11.SET_FEATURE) and value in (0, 1):
                return b""
            if 1 <= index <= node.hub.count:
                if rt == ch11.RT_PORT_IN and request == ch11.GET_STATUS:
                    return self._port_status(node, index).encode()
                if rt == ch11.RT_PORT_OUT and request in (ch11.SET_FEATURE, ch11.CLEAR_FEATURE):
                    if self._port_feature(node, index, value, request == ch11.SET_FEATURE, edges):
                        return b""
        raise _usb_error(errno.EPIPE, f"request 0x{rt:02x}/{request} value 0x{value:04x} index {index}")

    def _port_status(self, node: _Node, port: int) -> ch11.PortStatus:
        ports = node.downstream
        vbus = ports.vbus(port)
        child = ports.children.get(port)
        connected = bool(vbus and child is not None and time.monotonic() >= child.ready_at)
        if connected != ports.seen_connected.get(port, False):
            ports.seen_connected[port] = connected
            ports.change[port] = ports.change.get(port, 0) | 0x0001          # C_PORT_CONNECTION
            if not connected:
                ports.disabled.discard(port)
                ports.suspended.discard(port)
        status = ch11.ST_POWER if vbus else 0
        if connected and child is not None:
            status |= ch11.ST_CONNECTION
            if port not in ports.disabled:
                status |= ch11.ST_ENABLE
            if port in ports.suspended:
                status |= ch11.ST_SUSPEND
            if child.model.speed == usb.util.SPEED_HIGH:
                status |= ch11.ST_HIGH_SPEED
            elif child.model.speed == usb.util.SPEED_LOW:
                status |= ch11.ST_LOW_SPEED
        return ch11.PortStatus(port, status, ports.change.get(port, 0))

    def _port_feature(self, node: _Node, port: int, feature: int, on: bool, edges: list[tuple[int, bool]]) -> bool:
        ports = node.downstream
        change_bits = {ch11.C_PORT_CONNECTION: 0x01, ch11.C_PORT_ENABLE: 0x02, ch11.C_PORT_SUSPEND: 0x04,
                       ch11.C_PORT_OVER_CURRENT: 0x08, ch11.C_PORT_RESET: 0x10}
        if feature == ch11.PORT_POWER:
            if ports.mode != "none":
                edges += self._set_port_power(node, port, on)
            return True
        if feature in change_bits and not on:
            ports.change[port] = ports.change.get(port, 0) & ~change_bits[feature]
            return True
        if feature == ch11.PORT_RESET and on:
            ports.disabled.discard(port)
            ports.change[port] = ports.change.get(port, 0) | 0x10
            return True
        if feature == ch11.PORT_ENABLE and not on:
            ports.disabled.add(port)
            return True
        if feature == ch11.PORT_SUSPEND:
            (ports.suspended.add if on else ports.suspended.discard)(port)
            return True
        return feature in (ch11.PORT_TEST, ch11.PORT_INDICATOR) and on or feature == ch11.PORT_INDICATOR

