"""The RTDE wire protocol (UR port 30004), both directions: packages, recipes, and UR's field-type table.

Every package is `>HB` (uint16 size counting the 3-byte header, uint8 type) plus a payload; all values are
big-endian. Protocol 2 carries an output frequency in the output setup, a recipe id in every data package and a
structured text message; protocol 1 has neither the frequency nor the output recipe id. Field names map to types by
UR's table (`output_type`, `input_type`); an unknown name has no type (the controller answers `NOT_FOUND`).

This module is the codec and nothing else: no sockets, no state. A controller uses it to read requests and build
replies, a client to build requests and read replies. Malformed bytes raise `ProtocolError`, never anything else.
"""

from __future__ import annotations

import functools
import math
import re
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

from hil.errors import ProtocolError

HEADER = struct.Struct(">HB")
MAX_NAMES_BYTES = 2048          # the controller's limit on a recipe's name list
NOT_FOUND = "NOT_FOUND"
IN_USE = "IN_USE"


class PackageType(IntEnum):
    REQUEST_PROTOCOL_VERSION = ord("V")
    GET_URCONTROL_VERSION = ord("v")
    TEXT_MESSAGE = ord("M")
    DATA_PACKAGE = ord("U")
    CONTROL_PACKAGE_SETUP_OUTPUTS = ord("O")
    CONTROL_PACKAGE_SETUP_INPUTS = ord("I")
    CONTROL_PACKAGE_START = ord("S")
    CONTROL_PACKAGE_PAUSE = ord("P")


class MessageLevel(IntEnum):
    EXCEPTION = 0
    ERROR = 1
    WARNING = 2
    INFO = 3


#: RTDE type name -> struct format of one value.
TYPE_FORMATS: dict[str, str] = {
    "BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
    "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I",
}

_V6, _V3 = "VECTOR6D", "VECTOR3D"
#: Named output fields -> type (the numbered registers follow `_REGISTER_TYPES`).
OUTPUT_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE",
    **dict.fromkeys(("target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q",
                     "actual_qd", "actual_current", "actual_current_window", "joint_control_output",
                     "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose",
                     "target_TCP_speed", "joint_temperatures", "actual_joint_voltage", "payload_inertia",
                     "ft_raw_wrench", "actual_current_as_torque"), _V6),
    **dict.fromkeys(("actual_tool_accelerometer", "elbow_position", "elbow_velocity", "payload_cog"), _V3),
    **dict.fromkeys(("actual_digital_input_bits", "actual_digital_output_bits"), "UINT64"),
    **dict.fromkeys(("robot_mode", "safety_mode", "safety_status", "tool_output_voltage"), "INT32"),
    "joint_mode": "VECTOR6INT32",
    **dict.fromkeys(("actual_execution_time", "speed_scaling", "target_speed_fraction", "actual_momentum",
                     "actual_main_voltage", "actual_robot_voltage", "actual_robot_current",
                     "standard_analog_input0", "standard_analog_input1", "standard_analog_output0",
                     "standard_analog_output1", "io_current", "euromap67_24V_voltage", "euromap67_24V_current",
                     "tool_analog_input0", "tool_analog_input1", "tool_output_current", "tool_temperature",
                     "tcp_force_scalar", "payload", "joint_position_deviation_ratio", "collision_detection_ratio"),
                  "DOUBLE"),
    **dict.fromkeys(("runtime_state", "robot_status_bits", "safety_status_bits", "analog_io_types",
                     "euromap67_input_bits", "euromap67_output_bits", "tool_mode", "tool_analog_input_types",
                     "output_bit_registers0_to_31", "output_bit_registers32_to_63", "input_bit_registers0_to_31",
                     "input_bit_registers32_to_63", "script_control_line", "time_scale_source"), "UINT32"),
    **dict.fromkeys(("tool_output_mode", "tool_digital_output0_mode", "tool_digital_output1_mode"), "UINT8"),
}

#: Named input fields -> type.
INPUT_TYPES: dict[str, str] = {
    "speed_slider_mask": "UINT32",
    "speed_slider_fraction": "DOUBLE",
    **dict.fromkeys(("standard_digital_output_mask", "standard_digital_output", "configurable_digital_output_mask",
                     "configurable_digital_output", "tool_digital_output_mask", "tool_digital_output",
                     "standard_analog_output_mask", "standard_analog_output_type"), "UINT8"),
    "standard_analog_output_0": "DOUBLE",
    "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    "external_force_torque": _V6,
}

# Numbered registers: (direction, kind) -> type, valid numbers.
_REGISTER = re.compile(r"(input|output)_(int|double|bit)_register_(\d{1,3})")
_REGISTER_TYPES = {"int": ("INT32", range(0, 48)), "double": ("DOUBLE", range(0, 48)), "bit": ("BOOL", range(64, 128))}


@functools.lru_cache(maxsize=1024)
def parse_register(name: str) -> tuple[str, str, int] | None:
    """("input" | "output", "int" | "double" | "bit", number) for a numbered register UR has; None otherwise."""
    m = _REGISTER.fullmatch(name)
    if m is None or (len(m[3]) > 1 and m[3].startswith("0")):
        return None
    number = int(m[3])
    return (m[1], m[2], number) if number in _REGISTER_TYPES[m[2]][1] else None


def _register_type(name: str) -> tuple[str, str] | None:
    found = parse_register(name)
    return (found[0], _REGISTER_TYPES[found[1]][0]) if found else None


#: Output fields a controller has only from some version on: field -> (first CB3 version or None, first e-Series).
SINCE: dict[str, tuple[tuple[int, int] | None, tuple[int, int]]] = {
    "safety_status": ((3, 10), (5, 4)),
    "ft_raw_wrench": (None, (5, 9)),
    "actual_current_as_torque": (None, (5, 23)),
}


def available(name: str, version: Sequence[int]) -> bool:
    """Whether a controller of `version` (major, minor, ...) has the output field `name`."""
    if name not in SINCE:
        return True
    cb3, eseries = SINCE[name]
    first = cb3 if version[0] < 5 else eseries
    return first is not None and tuple(version[:2]) >= first


def output_type(name: str, version: Sequence[int] | None = None) -> str | None:
    """The RTDE type of an output field (input registers can be read back as outputs); None if UR has no such
    field (or, given a controller `version`, if that version does not have it yet)."""
    if name in OUTPUT_TYPES:
        return OUTPUT_TYPES[name] if version is None or available(name, version) else None
    found = _register_type(name)
    return found[1] if found else None


def input_type(name: str) -> str | None:
    """The RTDE type of an input field a client may write; None if UR has no such."""
    if name in INPUT_TYPES:
        return INPUT_TYPES[name]
    found = _register_type(name)
    return found[1] if found and found[0] == "input" else None


def default_value(rtde_type: str) -> object:
    """The zero of a type, as `Recipe.pack` takes it."""
    fmt = TYPE_FORMATS[rtde_type]
    zero = False if fmt == "?" else (0.0 if fmt[-1] == "d" else 0)
    return tuple([zero] * int(fmt[:-1])) if len(fmt) > 1 else zero


@dataclass(frozen=True)
class Recipe:
    """A set-up recipe: its id, names and types; packs and unpacks the fields of a data package in order."""

    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]
    _struct: struct.Struct = field(init=False, repr=False, compare=False)
    _widths: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.names) != len(self.types):
            raise ValueError("a recipe needs one type per name")
        formats = [TYPE_FORMATS[t] for t in self.types]
        object.__setattr__(self, "_struct", struct.Struct(">" + "".join(formats)))
        object.__setattr__(self, "_widths", tuple(int(f[:-1]) if len(f) > 1 else 0 for f in formats))

    @property
    def size(self) -> int:
        return self._struct.size

    def pack(self, values: Mapping[str, object]) -> bytes:
        flat: list[object] = []
        for name, width in zip(self.names, self._widths, strict=True):
            value = values[name]
            if width:
                if not isinstance(value, Iterable):
                    raise TypeError(f"{name} takes {width} values, got {value!r}")
                flat.extend(value)
            else:
                flat.append(value)
        return self._struct.pack(*flat)

    def unpack(self, data: bytes) -> dict[str, object]:
        if len(data) != self._struct.size:
            raise ProtocolError(f"data package for recipe {self.recipe_id} has {len(data)} bytes of fields, "
                                f"the recipe needs {self._struct.size}")
        flat = self._struct.unpack(data)
        out: dict[str, object] = {}
        i = 0
        for name, width in zip(self.names, self._widths, strict=True):
            if width:
                out[name] = flat[i:i + width]
                i += width
            else:
                out[name] = flat[i]
                i += 1
        return out


# ---- packages --------------------------------------------------------------------------------------------------

def encode(kind: int, payload: bytes = b"") -> bytes:
    """One package: header plus payload."""
    if len(payload) + HEADER.size > 0xFFFF:
        raise ValueError(f"RTDE payload of {len(payload)} bytes does not fit a package")
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


class PackageReader:
    """Splits a byte stream into (type, payload) packages; keeps the tail of an incomplete one for the next feed.

    A size below the header's own is unrecoverable (the stream has lost its framing): `ProtocolError`.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        self._buffer += data
        out: list[tuple[int, bytes]] = []
        while len(self._buffer) >= HEADER.size:
            size, kind = HEADER.unpack_from(self._buffer)
            if size < HEADER.size:
                raise ProtocolError(f"package header gives size {size}, less than the header itself "
                                    f"(type byte {kind:#04x})")
            if len(self._buffer) < size:
                break
            out.append((kind, bytes(self._buffer[HEADER.size:size])))
            del self._buffer[:size]
        return out

    @property
    def pending(self) -> int:
        """Bytes held for an incomplete package."""
        return len(self._buffer)


def _need(payload: bytes, size: int, what: str) -> None:
    if len(payload) != size:
        raise ProtocolError(f"{what} payload must be {size} bytes, got {len(payload)}")


def encode_protocol_request(version: int) -> bytes:
    return encode(PackageType.REQUEST_PROTOCOL_VERSION, struct.pack(">H", version))


def decode_protocol_request(payload: bytes) -> int:
    _need(payload, 2, "protocol version request")
    return struct.unpack(">H", payload)[0]


def encode_success(kind: int, success: bool) -> bytes:
    """The one-byte accepted/success reply of V, S and P."""
    return encode(kind, struct.pack(">B", 1 if success else 0))


def decode_success(payload: bytes) -> bool:
    _need(payload, 1, "success reply")
    return payload[0] != 0


def encode_version(major: int, minor: int, bugfix: int, build: int) -> bytes:
    return encode(PackageType.GET_URCONTROL_VERSION, struct.pack(">IIII", major, minor, bugfix, build))


def decode_version(payload: bytes) -> tuple[int, int, int, int]:
    _need(payload, 16, "controller version")
    return struct.unpack(">IIII", payload)


def _names(data: bytes, what: str) -> tuple[str, ...]:
    if len(data) > MAX_NAMES_BYTES:
        raise ProtocolError(f"{what} lists {len(data)} bytes of names, more than the controller's {MAX_NAMES_BYTES}")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(f"{what} names are not ASCII: {data[:40]!r}") from None
    # ur_rtde ends every list with a comma; empty names are dropped, as the controller does
    names = tuple(n for n in text.split(",") if n)
    if not names:
        raise ProtocolError(f"{what} lists no names")
    return names


def encode_setup_outputs(names: Iterable[str], frequency_hz: float | None, protocol: int = 2) -> bytes:
    text = ",".join(names).encode("ascii")
    payload = (struct.pack(">d", frequency_hz) if protocol >= 2 else b"") + text
    return encode(PackageType.CONTROL_PACKAGE_SETUP_OUTPUTS, payload)


def decode_setup_outputs(payload: bytes, protocol: int = 2) -> tuple[float | None, tuple[str, ...]]:
    """(frequency in Hz or None under protocol 1, names)."""
    if protocol >= 2:
        if len(payload) < 8:
            raise ProtocolError(f"output setup needs an 8-byte frequency, got {len(payload)} bytes")
        frequency = struct.unpack_from(">d", payload)[0]
        return frequency, _names(payload[8:], "output setup")
    return None, _names(payload, "output setup")


def encode_setup_inputs(names: Iterable[str]) -> bytes:
    return encode(PackageType.CONTROL_PACKAGE_SETUP_INPUTS, ",".join(names).encode("ascii"))


def decode_setup_inputs(payload: bytes) -> tuple[str, ...]:
    return _names(payload, "input setup")


def encode_setup_reply(kind: int, recipe_id: int | None, types: Sequence[str]) -> bytes:
    """Reply to O or I: the recipe id (absent for outputs under protocol 1) and the CSV of types."""
    head = b"" if recipe_id is None else struct.pack(">B", recipe_id)
    return encode(kind, head + ",".join(types).encode("ascii"))


def decode_setup_reply(payload: bytes, with_recipe_id: bool = True) -> tuple[int | None, tuple[str, ...]]:
    if with_recipe_id:
        if not payload:
            raise ProtocolError("setup reply has no recipe id")
        recipe_id, payload = payload[0], payload[1:]
    else:
        recipe_id = None
    try:
        types = tuple(payload.decode("ascii").split(","))
    except UnicodeDecodeError:
        raise ProtocolError(f"setup reply types are not ASCII: {payload[:40]!r}") from None
    return recipe_id, types


def encode_text_message(text: str, source: str = "hil", level: int = MessageLevel.INFO, protocol: int = 2) -> bytes:
    message, src = text.encode("utf-8")[:255], source.encode("utf-8")[:255]
    if protocol >= 2:
        payload = bytes((len(message),)) + message + bytes((len(src),)) + src + bytes((level,))
    else:
        payload = bytes((level,)) + message
    return encode(PackageType.TEXT_MESSAGE, payload)


def decode_text_message(payload: bytes, protocol: int = 2) -> tuple[str, str, int]:
    """(text, source, level) of a text message."""
    if protocol < 2:
        if not payload:
            raise ProtocolError("text message has no level byte")
        return payload[1:].decode("utf-8", "replace"), "", payload[0]
    if not payload:
        raise ProtocolError("text message is empty")
    n = payload[0]
    if len(payload) < 1 + n + 1:
        raise ProtocolError(f"text message says {n} bytes of text but has {len(payload) - 1}")
    m = payload[1 + n]
    if len(payload) != 1 + n + 1 + m + 1:
        raise ProtocolError(f"text message sizes ({n} text, {m} source, 1 level) do not add up to {len(payload)}")
    return (payload[1:1 + n].decode("utf-8", "replace"), payload[2 + n:2 + n + m].decode("utf-8", "replace"),
            payload[-1])


def encode_data(recipe: Recipe, values: Mapping[str, object], with_recipe_id: bool = True) -> bytes:
    head = struct.pack(">B", recipe.recipe_id) if with_recipe_id else b""
    return encode(PackageType.DATA_PACKAGE, head + recipe.pack(values))


def decode_data(payload: bytes, recipes: Mapping[int, Recipe]) -> tuple[Recipe, dict[str, object]]:
    """A data package that starts with its recipe id (inputs always; outputs under protocol 2)."""
    if not payload:
        raise ProtocolError("data package has no recipe id")
    recipe = recipes.get(payload[0])
    if recipe is None:
        known = ", ".join(str(i) for i in sorted(recipes)) or "none"
        raise ProtocolError(f"data package for recipe {payload[0]}, which was never set up (set up: {known})")
    return recipe, recipe.unpack(payload[1:])


def finite(value: object) -> bool:
    """True when every double in a decoded value is finite (clients can send NaN; the arm must never take it)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, tuple):
        return all(finite(v) for v in value)
    return True
