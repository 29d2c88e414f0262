"""Log files of a long run, sized so a disk does not fill: a JSON-lines file that rotates at a size.

`RotatingFile(path, limits)` is a text file opened for appending that, once a write takes it past
`limits.max_bytes`, is renamed `<path>.1` (an older `.1` becomes `.2`, and so on; the one past `limits.keep` is
deleted) and started afresh, so a log never holds more than `(keep + 1) * max_bytes` on disk. Lines are never
split between files. `on_rotate` writes what each new file must begin with (the decision log's header).
`log_parts(path)` names the files of a log oldest first (`.N` ... `.1`, then the current one), so a reader
reads a rotated log as one. The limits come from the rig file's `[logging]` table (`hil.rig`); without one a file
grows as before (`LogLimits()` is unlimited).
"""

from __future__ import annotations

import argparse
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from hil.errors import InputError


@dataclass(frozen=True)
class LogLimits:
    """How big a log may grow: rotated at `max_bytes` (None: never), `keep` rotated files kept beside it."""

    max_bytes: int | None = None
    keep: int = 4

    def __post_init__(self) -> None:
        if self.max_bytes is not None and self.max_bytes <= 0:
            raise ValueError(f"max_bytes must be greater than 0, got {self.max_bytes}")
        if self.keep < 0:
            raise ValueError(f"keep must be 0 or more, got {self.keep}")

    def args(self) -> list[str]:
        """The command-line options that hand these limits to an emulator's process (`add_log_arguments`)."""
        if self.max_bytes is None:
            return []
        return ["--log-max-bytes", str(self.max_bytes), "--log-keep", str(self.keep)]


#: Logs that never rotate (a rig without `[logging]`).
UNLIMITED = LogLimits()


class RotatingFile:
    """A text file that rotates at `limits.max_bytes`; `write` whole lines (one call, one or more lines)."""

    def __init__(self, path: str | Path, limits: LogLimits = UNLIMITED, *, mode: str = "a",
                 on_rotate: Callable[[RotatingFile], object] | None = None) -> None:
        self.path = Path(path)
        self.limits = limits
        self.on_rotate = on_rotate
        self.rotations = 0
        self.written_bytes = 0                    # every byte written, over every file
        self._file: IO[str] = self.path.open(mode, encoding="utf-8")
        self._size = self._file.tell()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def write(self, text: str) -> int:
        n = len(text.encode("utf-8")) if not text.isascii() else len(text)
        if self.limits.max_bytes is not None and self._size > 0 and self._size + n > self.limits.max_bytes:
            self._rotate()
        self._file.write(text)
        self._size += n
        self.written_bytes += n
        return n

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def _rotate(self) -> None:
        self._file.close()
        keep = self.limits.keep
        for k in range(keep, 0, -1):              # .keep is dropped, .k-1 -> .k, ..., the current -> .1
            older = _part(self.path, k)
            if k == keep:
                older.unlink(missing_ok=True)
            newer = _part(self.path, k - 1)
            if newer.exists():
                os.replace(newer, older)
        if keep == 0:
            self.path.unlink(missing_ok=True)
        self._file = self.path.open("w", encoding="utf-8")
        self._size = 0
        self.rotations += 1
        if self.on_rotate is not None:
            self.on_rotate(self)


def add_log_arguments(parser: argparse.ArgumentParser) -> None:
    """`--log-max-bytes N --log-keep K`: the options `LogLimits.args` gives an emulator's process."""
    parser.add_argument("--log-max-bytes", type=int, default=None, metavar="N",
                        help="rotate each log at N bytes (default: never)")
    parser.add_argument("--log-keep", type=int, default=LogLimits.keep, metavar="K",
                        help="rotated files kept of each log (default %(default)s)")


def limits_from_args(args: argparse.Namespace) -> LogLimits:
    """The limits `add_log_arguments` parsed; bad values are an `InputError` naming the option."""
    try:
        return LogLimits(getattr(args, "log_max_bytes", None), getattr(args, "log_keep", LogLimits.keep))
    except ValueError as err:
        raise InputError(f"--log-max-bytes / --log-keep: {err}") from None


def _part(path: Path, k: int) -> Path:
    return path if k == 0 else path.with_name(f"{path.name}.{k}")


def log_parts(path: str | Path) -> list[Path]:
    """The files of the log at `path`, oldest first: its rotated parts `.N` ... `.1`, then itself (those that
    exist)."""
    path = Path(path)
    pattern = re.compile(rf"{re.escape(path.name)}\.([0-9]+)$")
    try:
        names = os.listdir(path.parent)
    except FileNotFoundError:
        return []
    rotated = sorted(((int(m.group(1)), path.parent / n) for n in names if (m := pattern.match(n))), reverse=True)
    return [p for _, p in rotated] + ([path] if path.exists() else [])


def remove_log(path: str | Path) -> None:
    """Delete a log and its rotated parts (a fresh run's logs start empty)."""
    for p in log_parts(path):
        p.unlink(missing_ok=True)


def log_bytes(path: str | Path) -> int:
    """Bytes on disk of a log and its rotated parts."""
    total = 0
    for p in log_parts(path):
        try:
            total += p.stat().st_size
        except FileNotFoundError:
            pass
    return total
