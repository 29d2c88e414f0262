"""The rig description: where each device of one rig is, emulated or on the bench.

A rig file (`rigs/emulated.toml` is the default, `rigs/bench.toml` a template) says *where* things are: the board
description it carries, the USB location of the hub, each slot's serial ports and CP2105 serial, the sequencer, and
the robot's address. Drivers say *how* to talk to them. Tests and the `hil` command ask for a device by what it is.
An optional `[timing]` table overrides the board's bring-up timing for this rig (a slow host, or emulators that need
no settle time); an optional `[can]` table names the safety channel's bus (`hil.can.resource`); an optional
`[logging]` table sizes the logs of a long run (`max_mb`: each log rotates at that size, `keep`: rotated files kept
of each; `hil.logfiles`), so that a shift on the bench does not fill the disk. `RigDevices` is what
the drivers are handed to reach the devices; `hil.rigs` chooses them, the bring-up itself (`Rig`) is `hil.bringup`.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from hil.board import POWER_SWITCHING, Board, Timing, load_board
from hil.can.resource import CanResource, parse_can
from hil.errors import InputError
from hil.logfiles import UNLIMITED, LogLimits
from hil.sequencer.driver import HidFactory
from hil.tomlfile import TomlTable, load_toml
from hil.usb.discovery import PortProvider

RIGS_DIR = Path(__file__).resolve().parent.parent / "rigs"
DEFAULT_RIG = RIGS_DIR / "emulated.toml"
BENCH_RIG = RIGS_DIR / "bench.toml"
KINDS = ("emulated", "bench")
SEQUENCERS = ("model", "firmware")     # what an emulated rig's boot sequencer is


@dataclass(frozen=True)
class RadarPorts:
    """Where one slot's two serial ports are; None means "find it by USB location through discovery"."""

    slot: int
    cli: str | None = None       # a device path (e.g. /dev/serial/by-path/...) or a pyserial URL
    data: str | None = None
    serial: str | None = None    # the CP2105 serial number expected in that slot


@dataclass(frozen=True)
class SequencerResource:
    """The boot sequencer's raw HID device; VID:PID come from the board file."""

    path: str | None = None      # a hidraw/libusb path; None: open by VID:PID (and serial)
    serial: str | None = None


@dataclass(frozen=True)
class RobotResource:
    host: str                    # the controller's address; emulated rigs use a loopback address
    series: str                  # "e" (e-Series, 500 Hz) or "cb3" (125 Hz)
    max_speed_fraction: float    # cap on the speed slider the suite may ever set (bench safety)


@dataclass(frozen=True)
class Emulation:
    """How the emulated devices behave; ignored on a bench rig."""

    scene: str = "default"
    enumeration_delay_s: float = 0.15    # module powered -> its CP2105 appears on the hub
    boot_delay_s: float = 0.25           # CP2105 enumerated -> the firmware's banner on the CLI
    wire_pacing: bool = True             # pace the data port at its baud rate (real time on the wire)
    hub_power_switching: str | None = None   # the emulated hub's LPSM; None: what the board file says
    sequencer: str = "model"             # "model": hil.sequencer.emulator.model; "firmware": the C firmware under simavr


@dataclass(frozen=True)
class RigDevices:
    """How the drivers reach a rig's devices: chosen from the rig description (`hil.rigs`), never inside a driver."""

    hid_factory: HidFactory          # makes an unopened hid.device-like handle
    usb_backend: object | None       # a pyusb backend; None: pyusb's default (libusb) on the bench
    port_provider: PortProvider      # lists serial ports as pyserial's ListPortInfo records


class RemoteRig(Protocol):
    """How the drivers reach a rig whose devices are served elsewhere (a labgrid place: `hil.lab.place`)."""

    @property
    def where(self) -> str: ...

    @property
    def motion_reserved(self) -> bool: ...      # the place is reserved for tests that move the arm

    def devices(self) -> RigDevices: ...


@dataclass(frozen=True)
class RigDescription:
    path: Path
    name: str
    kind: str                    # "emulated" or "bench"
    board: Board
    hub_location: str            # the hub's USB location on the host, e.g. "1-2" (its ports are "1-2.<k>")
    radar_firmware: str
    radar_ports: tuple[RadarPorts, ...]
    sequencer: SequencerResource
    robot: RobotResource
    emulation: Emulation
    timing: Timing | None = None     # the board's timing with this rig's overrides (None: the board's)
    can: CanResource | None = None   # the safety channel on CAN (`[can]`); None: the rig has none
    remote: RemoteRig | None = None  # a labgrid place's devices (`hil.lab.place`); None: this host's or emulators
    logging: LogLimits = UNLIMITED  # how big each log may grow (`[logging]`); unlimited without the table

    def __post_init__(self) -> None:
        if self.timing is None:
            object.__setattr__(self, "timing", self.board.timing)

    @property
    def emulated(self) -> bool:
        return self.kind == "emulated"

    def ports(self, slot: int) -> RadarPorts:
        return next((p for p in self.radar_ports if p.slot == slot), RadarPorts(slot))


def load_rig(path: str | Path | None = None) -> RigDescription:
    """Read a rig file (`rigs/emulated.toml` when `path` is None); errors name the file, key and rule."""
    path = Path(path) if path is not None else DEFAULT_RIG
    return parse_rig(load_toml(path), path)


def parse_rig(top: TomlTable, path: Path) -> RigDescription:
    name, kind, board_path = _rig_table(top.table("rig"), path)
    board = load_board(board_path)
    u = top.table("usb")
    hub_location = u.get("hub_location", str, check=_is_location, rule='a USB location such as "1-2" or "3-1.4"')
    u.finish()
    firmware, ports = _radar_ports(top.table("radar"), board)
    s = top.table("sequencer", required=False)
    sequencer = SequencerResource(s.get("path", str, None), s.get("serial", str, None))
    s.finish()
    robot = _robot(top.table("robot"), kind)
    emulation = _emulation(top.table("emulation", required=False))
    timing = _timing(top.table("timing", required=False), board.timing)
    can = parse_can(top.table("can"), kind == "emulated") if top.has("can") else None
    logging = _logging(top.table("logging", required=False))
    top.finish()
    return RigDescription(path, name, kind, board, hub_location, firmware, ports, sequencer, robot, emulation,
                          timing, can, logging=logging)


_NON_NEGATIVE = (lambda v: v >= 0, "0 or more seconds")
_POSITIVE = (lambda v: v > 0, "greater than 0 seconds")


def _rig_table(r: TomlTable, path: Path) -> tuple[str, str, Path | None]:
    """The rig's name, its kind and its board file (None: the shipped default)."""
    name = r.get("name", str)
    kind = r.get("kind", str, check=lambda v: v in KINDS, rule='"emulated" or "bench"')
    board_name = r.get("board", str, "default", check=lambda v: bool(v) and "\x00" not in v,
                       rule='"default" or a board file path')
    board_path = None if board_name == "default" else path.parent / board_name
    try:
        readable = board_path is None or board_path.is_file()
    except (OSError, ValueError):
        readable = False
    if not readable:
        raise r.error("board", f'must be "default" or a board file, got {board_name!r} ({board_path} is no file)')
    r.finish()
    return name, kind, board_path


def _radar_ports(rd: TomlTable, board: Board) -> tuple[str, tuple[RadarPorts, ...]]:
    """The radar firmware and each listed slot's ports."""
    firmware = rd.get("firmware", str, board.radar.firmware,
                      check=lambda v: v in ("xwr64xx-aop", "xwr68xx"), rule='"xwr64xx-aop" or "xwr68xx"')
    ports = []
    for p in rd.tables("slot", required=False):
        slot = p.get("slot", int, check=lambda v: 0 <= v < len(board.slots), rule=f"a slot in 0..{len(board.slots) - 1}")
        ports.append(RadarPorts(slot, p.get("cli", str, None), p.get("data", str, None), p.get("serial", str, None)))
        p.finish()
    if len({p.slot for p in ports}) != len(ports):
        raise rd.error("slot", "lists a slot twice")
    rd.finish()
    return firmware, tuple(ports)


def _robot(rb: TomlTable, kind: str) -> RobotResource:
    host = rb.get("host", str, check=_is_host, rule="an IP address or host name")
    if kind == "emulated" and not _is_loopback(host):
        raise rb.error("host", f"must be a loopback address on an emulated rig (the suite never leaves loopback), got {host!r}")
    robot = RobotResource(
        host,
        rb.get("series", str, "e", check=lambda v: v in ("e", "cb3"), rule='"e" or "cb3"'),
        rb.get("max_speed_fraction", float, 1.0, check=lambda v: 0 < v <= 1, rule="in (0, 1]"),
    )
    rb.finish()
    return robot


def _emulation(e: TomlTable) -> Emulation:
    emulation = Emulation(
        e.get("scene", str, Emulation.scene),
        e.get("enumeration_delay_s", float, Emulation.enumeration_delay_s, *_NON_NEGATIVE),
        e.get("boot_delay_s", float, Emulation.boot_delay_s, *_NON_NEGATIVE),
        e.get("wire_pacing", bool, Emulation.wire_pacing),
        e.get("hub_power_switching", str, None, check=lambda v: v in POWER_SWITCHING,
              rule='"per-port", "ganged" or "none"'),
        e.get("sequencer", str, Emulation.sequencer, check=lambda v: v in SEQUENCERS, rule='"model" or "firmware"'),
    )
    e.finish()
    return emulation


def _logging(t: TomlTable) -> LogLimits:
    """`[logging]`: `max_mb` (a number of MB, 1 MB = 10^6 bytes; absent: logs never rotate) and `keep`."""
    max_mb = t.get("max_mb", float, None, check=lambda v: 0 < v <= 1e6, rule="greater than 0 MB (at most 10^6)")
    keep = t.get("keep", int, LogLimits.keep, check=lambda v: 0 <= v <= 1000, rule="0 to 1000 files")
    t.finish()
    return LogLimits(None if max_mb is None else int(max_mb * 1e6), keep)


def _timing(t: TomlTable, bt: Timing) -> Timing:
    """The board's bring-up timing `bt` with the rig's overrides."""
    timing = Timing(
        t.get("enumeration_timeout_s", float, bt.enumeration_timeout_s, *_POSITIVE),
        t.get("banner_timeout_s", float, bt.banner_timeout_s, *_POSITIVE),
        t.get("dwell_s", float, bt.dwell_s, *_NON_NEGATIVE),
    )
    t.finish()
    return timing


def _is_location(v: str) -> bool:
    bus, _, ports = v.partition("-")
    return bus.isdigit() and all(p.isdigit() for p in ports.split("."))


def _is_host(v: str) -> bool:
    return bool(v) and all(c.isalnum() or c in ".-:" for c in v)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def rig_from_option(path: str | None, hw: bool) -> RigDescription:
    """The rig a `--rig`/`--hw` pair names: an explicit path wins, `--hw` alone means `rigs/bench.toml`."""
    if path is None:
        return load_rig(BENCH_RIG if hw else DEFAULT_RIG)
    rig = load_rig(path)
    if hw and rig.emulated:
        raise InputError("--hw needs a bench rig, but this rig is emulated", path=str(path))
    return rig
