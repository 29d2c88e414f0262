"""Reading a user's text file (a cfg, a board or rig file, a decision log) with one clear error when it is not one.

Missing, unreadable, a directory, binary (a NUL byte) or not UTF-8: each is an `InputError` naming the file and
what is wrong with it, so every command reports unreadable input the same way (exit 2, one line).
"""

from __future__ import annotations

import sys
from pathlib import Path

from hil.errors import InputError


def read_text(path: str | Path, kind: str = "text") -> str:
    """The UTF-8 text of `path`; `kind` names what the file should be in the messages ("cfg", "TOML", ...)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except IsADirectoryError:
        raise InputError(f"is a directory, not a {kind} file", path=str(path)) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror or err}", path=str(path)) from None
    if b"\x00" in raw:
        raise InputError(f"binary data (NUL byte at offset {raw.index(0)}), not a {kind} file", path=str(path))
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text (byte 0x{raw[err.start]:02x} at offset {err.start})",
                         path=str(path)) from None


def write_output(text: str, path: str | None) -> None:
    """`text` to the file at `path` (a command's `-o FILE`), or to stdout when there is none."""
    if not path:
        sys.stdout.write(text)
        return
    try:
        Path(path).write_text(text)
    except OSError as err:
        raise InputError(f"cannot write: {err.strerror or err}", path=path) from None
