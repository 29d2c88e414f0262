"""The safety I/O module's object dictionary: its EDS file (shipped as `hil/can/safety_io.eds`), read with canopen.

`load_module_od(path)` reads an EDS and checks that it holds what the channel needs (identity, heartbeat, the two
SRDOs' communication and mapping parameters, the configuration valid flag and signatures, the module's own
objects); a file that cannot be read or lacks one gives one `InputError` naming the file and the object.
"""

from __future__ import annotations

import configparser
from importlib import resources
from pathlib import Path

import canopen
from canopen.objectdictionary import ObjectDictionary, ODArray, ODRecord, ODVariable

from hil.errors import InputError

DEFAULT_EDS = Path(str(resources.files("hil.can") / "safety_io.eds"))

#: (index, subindex or None, what it is): the objects the module's emulator and the host use.
REQUIRED = (
    (0x1000, None, "device type"),
    (0x1017, None, "producer heartbeat time"),
    (0x1018, 1, "identity: vendor id"), (0x1018, 2, "identity: product code"),
    (0x1018, 3, "identity: revision"), (0x1018, 4, "identity: serial number"),
    *((0x1301, s, f"SRDO 1 communication sub {s}") for s in range(1, 7)),
    *((0x1302, s, f"SRDO 2 communication sub {s}") for s in range(1, 7)),
    (0x1381, 1, "SRDO 1 mapping"), (0x1382, 1, "SRDO 2 mapping"),
    (0x13FE, None, "configuration valid"),
    (0x13FF, 1, "signature of SRDO 1"), (0x13FF, 2, "signature of SRDO 2"),
    (0x2000, None, "output response time"), (0x2001, None, "reset source"),
    (0x2002, None, "fault code"), (0x2003, None, "outputs"),
)


def load_module_od(path: str | Path | None = None, node_id: int = 0x10) -> ObjectDictionary:
    """The module's object dictionary from `path` (the shipped EDS when None), checked."""
    path = Path(path) if path is not None else DEFAULT_EDS
    where = str(path)
    if not path.is_file():
        raise InputError("no such EDS file", path=where)
    try:
        od = canopen.import_od(str(path), node_id=node_id)
    except (configparser.Error, KeyError, ValueError, TypeError, IndexError, UnicodeDecodeError, OSError) as err:
        raise InputError(f"not a readable EDS file ({type(err).__name__}: {str(err).splitlines()[0][:160]})",
                         path=where) from None
    for index, sub, what in REQUIRED:
        obj = find(od, index, sub)
        if obj is None:
            name = f"0x{index:04X}" + ("" if sub is None else f"sub{sub}")
            raise InputError(f"object {name} ({what}) is missing: the safety I/O module needs it", path=where)
        if obj.default is None and obj.value is None:
            raise InputError(f"object 0x{index:04X} ({what}) has no DefaultValue", path=where)
    return od


def find(od: ObjectDictionary, index: int, sub: int | None) -> ODVariable | None:
    try:
        obj = od[index]
    except KeyError:
        return None
    if isinstance(obj, ODVariable):
        return obj if sub is None else None
    if sub is None or not isinstance(obj, (ODRecord, ODArray)):
        return None
    try:
        return obj[sub]
    except KeyError:
        return None
