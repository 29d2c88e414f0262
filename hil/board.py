"""The board description: ring geometry, hub ports, USB identities, power, crystal and each slot's radar cfg.

One TOML file (`boards/ring6.toml` ships as the default) is read by everything that needs geometry or USB
identities: stitching, discovery, udev rules, the emulators and the PCB checks. Frames are explained in that file;
`Slot.extrinsic()` is the one place that turns its rotations into a module-to-ring transform.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from hil.tomlfile import TomlTable, load_toml

DEFAULT_BOARD = Path(str(resources.files("hil") / "boards" / "ring6.toml"))
PROFILES_DIR = Path(str(resources.files("hil.radar") / "profiles"))
_AXES = ("x", "y", "z")


def rotation(axis: str, degrees: float) -> np.ndarray:
    """3x3 right-handed rotation about a coordinate axis."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    i = _AXES.index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    r = np.eye(3)
    r[j, j], r[j, k], r[k, j], r[k, k] = c, -s, s, c
    return r


def compose(rotations: list[tuple[str, float]]) -> np.ndarray:
    """The rotation that applies `rotations` in order (the first one first)."""
    r = np.eye(3)
    for axis, degrees in rotations:
        r = rotation(axis, degrees) @ r
    return r


def transform(r: np.ndarray, t: np.ndarray | Sequence[float]) -> np.ndarray:
    """4x4 homogeneous transform from a rotation and a translation."""
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


@dataclass(frozen=True)
class Ring:
    axis: str
    radius_m: float
    mount: tuple[tuple[str, float], ...]
    flange_rotation: tuple[tuple[str, float], ...]
    flange_offset_m: tuple[float, float, float]

    def ring_to_flange(self) -> np.ndarray:
        """4x4 transform taking ring-frame points into the UR tool-flange frame."""
        return transform(compose(list(self.flange_rotation)), self.flange_offset_m)


@dataclass(frozen=True)
class Slot:
    """One radar position on the ring."""

    index: int
    angle_deg: float
    hub_port: int
    cfg: Path            # the radar configuration this slot is sent
    ring: Ring

    def rotation(self) -> np.ndarray:
        """Module frame -> ring frame rotation: the mount rotations, then the slot angle about the ring axis."""
        return rotation(self.ring.axis, self.angle_deg) @ compose(list(self.ring.mount))

    def extrinsic(self) -> np.ndarray:
        """4x4 transform taking points in this module's frame into the ring frame."""
        r = self.rotation()
        return transform(r, r @ np.array([0.0, self.ring.radius_m, 0.0]))

    def boresight(self) -> np.ndarray:
        """Unit vector of the module's boresight in the ring frame."""
        return self.rotation()[:, 1]


@dataclass(frozen=True)
class UsbId:
    vid: int
    pid: int


@dataclass(frozen=True)
class Hub:
    model: str
    id: UsbId
    pid_verified: bool
    ports: int
    package: str
    crystal_mhz: float
    crystal_load_pf: float
    power_switching: str = "per-port"   # what wHubCharacteristics should say: "per-port", "ganged" or "none"


#: The hub's logical power switching modes (wHubCharacteristics bits 1:0), as the board file names them.
POWER_SWITCHING = ("ganged", "per-port", "none")


@dataclass(frozen=True)
class RadarUsb:
    bridge: str
    id: UsbId
    cli_interface: int
    data_interface: int
    cli_baud: int
    data_baud: int


#: The ATmega32u4's general-purpose pins (port letter, bit) in its 44-pin package.
MEGA32U4_PINS = tuple(f"B{b}" for b in range(8)) + ("C6", "C7") + tuple(f"D{b}" for b in range(8)) + (
    "E2", "E6", "F0", "F1", "F4", "F5", "F6", "F7")


@dataclass(frozen=True)
class SequencerPins:
    """The sequencer MCU's lines, as "B0"-style pin names; one per slot, in slot order, where a list."""

    enable: tuple[str, ...]          # opto switch drive, active high (a pull-down keeps it off while the pin floats)
    power_good: tuple[str, ...]      # the module rail's supervisor, active high
    dip_manual: tuple[str, ...]      # DIP pole 1 closed (low): the channel follows pole 2, not the MCU
    dip_on: tuple[str, ...]          # DIP pole 2 closed (low): held on; open: held off
    led_status: str
    led_fault: str


@dataclass(frozen=True)
class SequencerUsb:
    mcu: str
    id: UsbId
    hub_port: int
    usage_page: int
    report_bytes: int
    pins: SequencerPins | None = None    # the board file's [usb.sequencer.pins]; the firmware's pin map


@dataclass(frozen=True)
class Power:
    input_v: float
    supply_limit_a: float
    cable_limit_a: float
    module_typical_a: float
    module_peak_a: float
    module_inrush_a: float
    hub_a: float
    sequencer_a: float
    module_inrush_s: float = 0.05      # how long one module's boot transient lasts


@dataclass(frozen=True)
class Crystal:
    part: str
    frequency_mhz: float
    load_pf: float
    c1_pf: float
    c2_pf: float
    stray_pf: float
    pullability_ppm_per_pf: float


@dataclass(frozen=True)
class Timing:
    enumeration_timeout_s: float
    banner_timeout_s: float
    dwell_s: float


@dataclass(frozen=True)
class RadarModel:
    model: str
    firmware: str
    fov_azimuth_deg: float
    fov_elevation_deg: float


@dataclass(frozen=True)
class Board:
    """The whole board description; `slots` are in index order."""

    path: Path
    name: str
    revision: str
    ring: Ring
    radar: RadarModel
    hub: Hub
    radar_usb: RadarUsb
    sequencer: SequencerUsb
    power: Power
    crystal: Crystal
    timing: Timing
    slots: tuple[Slot, ...]

    def slot(self, index: int) -> Slot:
        return self.slots[index]

    def slot_at_port(self, hub_port: int) -> Slot | None:
        return next((s for s in self.slots if s.hub_port == hub_port), None)


def load_board(path: str | Path | None = None) -> Board:
    """Read a board file (the shipped default when `path` is None); errors name the file, key and rule."""
    path = Path(path) if path is not None else DEFAULT_BOARD
    return parse_board(load_toml(path), path)


def parse_board(top: TomlTable, path: Path) -> Board:
    b = top.table("board")
    name, revision = b.get("name", str), b.get("revision", str)
    b.finish()
    ring = _ring(top.table("ring"))
    radar = _radar_model(top.table("radar"))
    usb = top.table("usb")
    hub = _hub(usb.table("hub"))
    radar_usb = _radar_usb(usb.table("radar"))
    sequencer = _sequencer_usb(usb.table("sequencer"), hub, _count(top.data.get("slot")))
    usb.finish()
    power = _power(top.table("power"))
    crystal = _crystal(top.table("crystal"))
    timing = _timing(top.table("timing"))
    slots = _slots(top, ring, hub, path)
    top.finish()
    return Board(path, name, revision, ring, radar, hub, radar_usb, sequencer, power, crystal, timing, slots)


#: A number's check and the rule its error message states.
_Rule = tuple[Callable[[float], bool], str]
_POSITIVE: _Rule = (lambda v: v > 0, "greater than 0")
_NON_NEGATIVE: _Rule = (lambda v: v >= 0, "0 or more")


def _num(t: TomlTable, key: str, rule: _Rule = _POSITIVE) -> float:
    return t.get(key, float, check=rule[0], rule=rule[1])


def _rotations(t: TomlTable, key: str) -> tuple[tuple[str, float], ...]:
    value = t.get(key, list)
    out = []
    for item in value:
        if (
            not isinstance(item, list)
            or len(item) != 2
            or item[0] not in _AXES
            or not isinstance(item[1], (int, float))
            or isinstance(item[1], bool)
            or not -360 <= item[1] <= 360
        ):
            raise t.error(key, f'must be a list of ["x"|"y"|"z", degrees in -360..360] pairs, got {item!r}')
        out.append((item[0], float(item[1])))
    return tuple(out)


def _usb_id(t: TomlTable) -> UsbId:
    word = (lambda v: 0 <= v <= 0xFFFF, "a 16-bit id")
    return UsbId(t.get("vid", int, check=word[0], rule=word[1]), t.get("pid", int, check=word[0], rule=word[1]))


def _ring(r: TomlTable) -> Ring:
    ring = Ring(
        axis=r.get("axis", str, check=lambda v: v in _AXES, rule='"x", "y" or "z"'),
        radius_m=_num(r, "radius_m"),
        mount=_rotations(r, "mount"),
        flange_rotation=_rotations(r, "flange_rotation"),
        flange_offset_m=_xyz(r.floats("flange_offset_m", 3)),
    )
    r.finish()
    return ring


def _radar_model(rd: TomlTable) -> RadarModel:
    fov: _Rule = (lambda v: 0 < v <= 180, "in (0, 180] degrees")
    radar = RadarModel(
        rd.get("model", str),
        rd.get("firmware", str, check=lambda v: v in ("xwr64xx-aop", "xwr68xx"), rule='"xwr64xx-aop" or "xwr68xx"'),
        _num(rd, "fov_azimuth_deg", fov),
        _num(rd, "fov_elevation_deg", fov),
    )
    rd.finish()
    return radar


def _hub(h: TomlTable) -> Hub:
    hub = Hub(
        h.get("model", str), _usb_id(h), h.get("pid_verified", bool),
        h.get("ports", int, check=lambda v: 1 <= v <= 15, rule="1..15"), h.get("package", str),
        _num(h, "crystal_mhz"), _num(h, "crystal_load_pf"),
        h.get("power_switching", str, Hub.power_switching, check=lambda v: v in POWER_SWITCHING,
              rule='"per-port", "ganged" or "none"'),
    )
    h.finish()
    return hub


def _radar_usb(ru: TomlTable) -> RadarUsb:
    iface = (lambda v: 0 <= v <= 1, "0 or 1 (the CP2105's two interfaces)")
    baud = (lambda v: 1200 <= v <= 3_125_000, "a baud rate in 1200..3125000")
    radar_usb = RadarUsb(
        ru.get("bridge", str), _usb_id(ru),
        ru.get("cli_interface", int, check=iface[0], rule=iface[1]),
        ru.get("data_interface", int, check=iface[0], rule=iface[1]),
        ru.get("cli_baud", int, check=baud[0], rule=baud[1]), ru.get("data_baud", int, check=baud[0], rule=baud[1]),
    )
    if radar_usb.cli_interface == radar_usb.data_interface:
        raise ru.error("data_interface", "must differ from cli_interface")
    ru.finish()
    return radar_usb


def _sequencer_usb(sq: TomlTable, hub: Hub, n_slots: int) -> SequencerUsb:
    sequencer = SequencerUsb(
        sq.get("mcu", str), _usb_id(sq),
        sq.get("hub_port", int, check=lambda v: 1 <= v <= hub.ports, rule=f"a hub port in 1..{hub.ports}"),
        sq.get("usage_page", int, check=lambda v: 0 <= v <= 0xFFFF, rule="a 16-bit usage page"),
        sq.get("report_bytes", int, check=lambda v: 8 <= v <= 64, rule="8..64 (a full-speed interrupt packet)"),
        _sequencer_pins(sq, n_slots) if "pins" in sq.data else None,
    )
    sq.finish()
    return sequencer


def _power(p: TomlTable) -> Power:
    power = Power(
        _num(p, "input_v"), _num(p, "supply_limit_a"), _num(p, "cable_limit_a"), _num(p, "module_typical_a"),
        _num(p, "module_peak_a"), _num(p, "module_inrush_a"), _num(p, "hub_a", _NON_NEGATIVE),
        _num(p, "sequencer_a", _NON_NEGATIVE),
        p.get("module_inrush_s", float, Power.module_inrush_s, check=lambda v: v > 0, rule="greater than 0"))
    p.finish()
    return power


def _crystal(c: TomlTable) -> Crystal:
    crystal = Crystal(
        c.get("part", str), _num(c, "frequency_mhz"), _num(c, "load_pf"), _num(c, "c1_pf"), _num(c, "c2_pf"),
        _num(c, "stray_pf", _NON_NEGATIVE), _num(c, "pullability_ppm_per_pf", _NON_NEGATIVE),
    )
    c.finish()
    return crystal


def _timing(t: TomlTable) -> Timing:
    timing = Timing(_num(t, "enumeration_timeout_s"), _num(t, "banner_timeout_s"), _num(t, "dwell_s", _NON_NEGATIVE))
    t.finish()
    return timing


def _slots(top: TomlTable, ring: Ring, hub: Hub, path: Path) -> tuple[Slot, ...]:
    slots = []
    for i, s in enumerate(top.tables("slot")):
        index = s.get("index", int, check=i.__eq__, rule=f"{i} (slots are listed in index order)")
        slots.append(Slot(
            index=index,
            angle_deg=s.get("angle_deg", float, check=lambda v: -360 <= v <= 360, rule="in -360..360 degrees"),
            hub_port=s.get("hub_port", int, check=lambda v: 1 <= v <= hub.ports, rule=f"a hub port in 1..{hub.ports}"),
            cfg=_resolve_cfg(s.get("cfg", str, check=_is_file_name, rule="a file name"), path),
            ring=ring,
        ))
        s.finish()
    if not slots:
        raise top.error("slot", "must list at least one slot")
    return tuple(slots)


def _xyz(values: list[float]) -> tuple[float, float, float]:
    """A vector `TomlTable.floats(key, 3)` read."""
    x, y, z = values
    return x, y, z


def _count(value: object) -> int:
    return len(value) if isinstance(value, list) else 0      # the slots' own parse reports anything else


def _sequencer_pins(sq: TomlTable, n_slots: int) -> SequencerPins:
    t = sq.table("pins")
    used: dict[str, str] = {}

    def pin(key: str, value: str) -> str:
        if value not in MEGA32U4_PINS:
            raise t.error(key, f"must name ATmega32u4 pins (B0-B7, C6, C7, D0-D7, E2, E6, F0, F1, F4-F7), got {value!r}")
        if value in used:
            raise t.error(key, f"must not reuse pin {value}, which {used[value]} already uses")
        used[value] = key
        return value

    def pins(key: str) -> tuple[str, ...]:
        values = t.get(key, list, check=lambda v: len(v) >= n_slots and all(isinstance(x, str) for x in v),
                       rule=f"a list of at least {n_slots} pin names: one per slot, in slot order (more: unfitted)")
        return tuple(pin(key, v) for v in values)

    out = SequencerPins(pins("enable"), pins("power_good"), pins("dip_manual"), pins("dip_on"),
                        pin("led_status", t.get("led_status", str)), pin("led_fault", t.get("led_fault", str)))
    t.finish()
    return out


def _is_file_name(name: str) -> bool:
    return bool(name) and "\x00" not in name and len(name) < 1024 and all(len(p) < 256 for p in Path(name).parts)


def _resolve_cfg(name: str, board_path: Path) -> Path:
    """A cfg beside the board file wins; a bare name otherwise means a profile shipped in `hil/radar/profiles`."""
    beside = board_path.parent / name
    return beside if beside.exists() or Path(name).parent != Path(".") else PROFILES_DIR / name
