"""Descriptors of the devices on the emulated USB tree, as plain data with their wire encodings.

A `DeviceModel` holds what a device answers to GET_DESCRIPTOR: the device descriptor, one configuration with its
interfaces (alternate settings included) and endpoints, class descriptors (a hub's, a HID report descriptor) and
strings. The builders make the ring's devices from the board file: the XR22417 hub, a module's CP2105 and the
ATmega32u4 sequencer, plus the host's root hub. Strings the datasheets do not give are marked as ours.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import usb.util

from hil.board import Board
from hil.usb.hub import LPSM_BITS, HubDescriptor

DEVICE, CONFIGURATION, STRING, INTERFACE, ENDPOINT = 1, 2, 3, 4, 5
HID, HID_REPORT = 0x21, 0x22
HUB_CLASS, HID_CLASS, VENDOR_CLASS = 9, 3, 0xFF
BULK, INTERRUPT = 2, 3
LANGID_EN_US = 0x0409


@dataclass(frozen=True)
class EndpointModel:
    address: int
    attributes: int                 # transfer type in bits 1:0
    max_packet: int
    interval: int = 0

    def encode(self) -> bytes:
        return struct.pack("<BBBBHB", 7, ENDPOINT, self.address, self.attributes, self.max_packet, self.interval)


@dataclass(frozen=True)
class InterfaceModel:
    number: int
    alternate: int
    cls: int
    subclass: int
    protocol: int
    endpoints: tuple[EndpointModel, ...]
    string: int = 0
    extra: bytes = b""              # class descriptors between the interface and its endpoints (HID's 0x21)
    kernel_driver: str | None = None

    def encode(self) -> bytes:
        head = struct.pack("<9B", 9, INTERFACE, self.number, self.alternate, len(self.endpoints), self.cls,
                           self.subclass, self.protocol, self.string)
        return head + self.extra + b"".join(e.encode() for e in self.endpoints)


@dataclass(frozen=True)
class DeviceModel:
    vid: int
    pid: int
    bcd_device: int
    cls: int
    subclass: int
    protocol: int
    speed: int                      # usb.util.SPEED_*
    interfaces: tuple[InterfaceModel, ...]      # every (number, alternate), in descriptor order
    strings: dict[int, str] = field(default_factory=dict)
    manufacturer: int = 0
    product: int = 0
    serial: int = 0
    max_power_ma: int = 100
    attributes: int = 0x80          # bus powered
    bcd_usb: int = 0x0200
    max_packet0: int = 64
    hub: HubDescriptor | None = None
    hid_report: bytes = b""

    @property
    def interface_count(self) -> int:
        return len({i.number for i in self.interfaces})

    def device_descriptor(self) -> bytes:
        return struct.pack("<BBHBBBBHHHBBBB", 18, DEVICE, self.bcd_usb, self.cls, self.subclass, self.protocol,
                           self.max_packet0, self.vid, self.pid, self.bcd_device, self.manufacturer, self.product,
                           self.serial, 1)

    def configuration_descriptor(self) -> bytes:
        body = b"".join(i.encode() for i in self.interfaces)
        head = struct.pack("<BBHBBBBB", 9, CONFIGURATION, 9 + len(body), self.interface_count, 1, 0,
                           self.attributes, min(self.max_power_ma // 2, 255))
        return head + body

    def string_descriptor(self, index: int) -> bytes | None:
        if index == 0:
            return struct.pack("<BBH", 4, STRING, LANGID_EN_US)
        text = self.strings.get(index)
        if text is None:
            return None
        data = text.encode("utf-16-le")[:252]
        return bytes([len(data) + 2, STRING]) + data

    def serial_number(self) -> str | None:
        return self.strings.get(self.serial) if self.serial else None


def _hid_descriptor(report_length: int) -> bytes:
    return struct.pack("<BBHBBBH", 9, HID, 0x0111, 0, 1, HID_REPORT, report_length)


def vendor_raw_hid_report(usage_page: int, report_bytes: int) -> bytes:
    """A vendor-defined report descriptor: one input and one output report of `report_bytes` bytes, no report id."""
    page = usage_page.to_bytes(2, "little")
    item = lambda usage, main: bytes([0x09, usage, 0x15, 0x00, 0x26, 0xFF, 0x00, 0x75, 0x08,  # noqa: E731
                                      0x95, report_bytes]) + main
    return (b"\x06" + page + b"\x09\x61\xa1\x01" + item(0x62, b"\x81\x02") + item(0x63, b"\x91\x02") + b"\xc0")


def xr22417(board: Board, power_switching: str | None = None) -> DeviceModel:
    """The board's hub: 7 ports, multiple TTs; power switching from the board file unless overridden."""
    hub = board.hub
    mode = power_switching or hub.power_switching
    over_current = 1 if hub.package == "LQFP-64" else 0          # per-port sensing on the 64-pin part only
    characteristics = LPSM_BITS[mode] | over_current << 3
    soldered = {board.sequencer.hub_port}
    descriptor = HubDescriptor(hub.ports, characteristics, power_on_to_good_ms=100,
                               controller_current_ma=round(board.power.hub_a * 1000),
                               removable=tuple(p not in soldered for p in range(1, hub.ports + 1)))
    status = EndpointModel(0x81, INTERRUPT, (hub.ports + 1 + 7) // 8, 12)
    return DeviceModel(
        hub.id.vid, hub.id.pid, 0x0100, HUB_CLASS, 0, 2,
        usb.util.SPEED_HIGH,
        (InterfaceModel(0, 0, HUB_CLASS, 0, 1, (status,), kernel_driver="hub"),      # single TT
         InterfaceModel(0, 1, HUB_CLASS, 0, 2, (status,), kernel_driver="hub")),     # multiple TTs
        strings={1: "MaxLinear", 2: f"{hub.model} USB 2.0 Hub"},             # ours: no public source gives them
        manufacturer=1, product=2, max_power_ma=round(board.power.hub_a * 1000), attributes=0xE0, hub=descriptor,
    )


def cp2105(board: Board, serial: str) -> DeviceModel:
    """A radar module's USB bridge: interface 0 the Enhanced port (CLI), interface 1 the Standard port (data)."""
    r = board.radar_usb

    def port(number: int, name_index: int) -> InterfaceModel:
        eps = (EndpointModel(0x81 + number, BULK, 64), EndpointModel(0x01 + number, BULK, 64))
        return InterfaceModel(number, 0, VENDOR_CLASS, 0, 0, eps, string=name_index, kernel_driver="cp210x")

    names = {r.cli_interface: "Enhanced Com Port", r.data_interface: "Standard Com Port"}   # UNVERIFIED strings
    return DeviceModel(
        r.id.vid, r.id.pid, 0x0100, 0, 0, 0, usb.util.SPEED_FULL,
        (port(0, 4), port(1, 5)),
        strings={1: "Silicon Labs", 2: f"{r.bridge} Dual USB to UART Bridge Controller", 3: serial,
                 4: names[0], 5: names[1]},
        manufacturer=1, product=2, serial=3, max_power_ma=100,
    )


def sequencer(board: Board, serial: str) -> DeviceModel:
    """The ATmega32u4 running the sequencer firmware: one vendor raw HID interface, 64-byte interrupt reports."""
    s = board.sequencer
    report = vendor_raw_hid_report(s.usage_page, s.report_bytes)
    # the 32u4's endpoints have one direction each: reports in on endpoint 1, out on endpoint 2
    eps = (EndpointModel(0x81, INTERRUPT, s.report_bytes, 1), EndpointModel(0x02, INTERRUPT, s.report_bytes, 1))
    return DeviceModel(
        s.id.vid, s.id.pid, 0x0100, 0, 0, 0, usb.util.SPEED_FULL,
        (InterfaceModel(0, 0, HID_CLASS, 0, 0, eps, extra=_hid_descriptor(len(report)), kernel_driver="usbhid"),),
        strings={1: "radar-ring", 2: "Radar ring boot sequencer", 3: serial},
        manufacturer=1, product=2, serial=3, max_power_ma=round(board.power.sequencer_a * 1000), hid_report=report,
    )


def root_hub(ports: int = 8) -> DeviceModel:
    """The host controller's USB 2.0 root hub as Linux presents it (1d6b:0002)."""
    status = EndpointModel(0x81, INTERRUPT, 4, 12)
    return DeviceModel(
        0x1D6B, 0x0002, 0x0606, HUB_CLASS, 0, 1, usb.util.SPEED_HIGH,
        (InterfaceModel(0, 0, HUB_CLASS, 0, 0, (status,), kernel_driver="hub"),),
        strings={1: "Linux xhci-hcd", 2: "xHCI Host Controller", 3: "0000:00:14.0"},
        manufacturer=1, product=2, serial=3, max_power_ma=0, attributes=0xE0,
        hub=HubDescriptor(ports, LPSM_BITS["per-port"], 20, 0, (True,) * ports),
    )


def generic_hub(ports: int = 4) -> DeviceModel:
    """A plain 4-port USB 2.0 hub between the host and the ring (for deeper hub locations)."""
    status = EndpointModel(0x81, INTERRUPT, 1, 12)
    return DeviceModel(
        0x05E3, 0x0610, 0x9226, HUB_CLASS, 0, 1, usb.util.SPEED_HIGH,
        (InterfaceModel(0, 0, HUB_CLASS, 0, 0, (status,), kernel_driver="hub"),),
        strings={1: "GenesysLogic", 2: "USB2.1 Hub"}, manufacturer=1, product=2, max_power_ma=100,
        hub=HubDescriptor(ports, LPSM_BITS["ganged"], 100, 100, (True,) * ports),
    )


def from_descriptors(device: bytes, configuration: bytes, strings: dict[int, str], hid_report: bytes = b"",
                     speed: int = usb.util.SPEED_FULL) -> DeviceModel:
    """A `DeviceModel` from the descriptors a device answered GET_DESCRIPTOR with (the firmware under simulation):
    the emulated USB tree then shows pyusb exactly what the firmware sends. Raises ValueError on a malformed one."""
    if len(device) < 18 or device[0] != 18 or device[1] != DEVICE:
        raise ValueError(f"device descriptor of {len(device)} bytes is not one (bLength 18, type {DEVICE})")
    bcd_usb, cls, subclass, protocol, max0, vid, pid, bcd_device, i_man, i_prod, i_serial = struct.unpack_from(
        "<HBBBBHHHBBB", device, 2)
    if len(configuration) < 9 or configuration[1] != CONFIGURATION:
        raise ValueError("configuration descriptor is not one")
    total = int.from_bytes(configuration[2:4], "little")
    if total != len(configuration):
        raise ValueError(f"configuration's wTotalLength is {total}, {len(configuration)} bytes came")
    attributes, max_power = configuration[7], configuration[8]
    interfaces: list[InterfaceModel] = []
    current: dict | None = None
    at = 9
    while at < total:
        length, kind = configuration[at], configuration[at + 1] if at + 1 < total else 0
        if length < 2 or at + length > total:
            raise ValueError(f"descriptor at byte {at} of the configuration has length {length}")
        body = configuration[at:at + length]
        if kind == INTERFACE:
            if current:
                interfaces.append(InterfaceModel(**current))
            current = dict(number=body[2], alternate=body[3], cls=body[5], subclass=body[6], protocol=body[7],
                           endpoints=(), string=body[8], extra=b"",
                           kernel_driver="usbhid" if body[5] == HID_CLASS else None)
        elif kind == ENDPOINT and current is not None:
            address, attrs, size, interval = struct.unpack_from("<BBHB", body, 2)
            current["endpoints"] += (EndpointModel(address, attrs, size, interval),)
        elif current is not None:
            current["extra"] += bytes(body)
        at += length
    if current:
        interfaces.append(InterfaceModel(**current))
    return DeviceModel(vid, pid, bcd_device, cls, subclass, protocol, speed, tuple(interfaces), dict(strings),
                       i_man, i_prod, i_serial, max_power * 2, attributes, bcd_usb, max0, hid_report=hid_report)
