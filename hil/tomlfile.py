"""TOML description files (board, rig, safety) read against what each key must be.

Every error is an `InputError` whose one line names the file, the key's path and the rule it broke, e.g.
`ring6.toml: slot[3].hub_port: must be an integer in 1..6, got 9`. Unknown keys are errors too: a misspelt key in a
safety file must not silently fall back to a default.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, overload

from hil.errors import InputError
from hil.textfile import read_text

T = TypeVar("T")
_MISSING: Any = object()


def load_toml(path: str | Path) -> TomlTable:
    """Read a TOML file; unreadable or malformed files raise `InputError` naming the file (and line when known)."""
    return parse_toml(read_text(path, "TOML"), str(path))


def parse_toml(text: str, source: str) -> TomlTable:
    """Parse TOML text from `source` (a file name used in messages)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"not valid TOML: {err}", path=source) from None
    return TomlTable(data, source, "")


class TomlTable:
    """One table of a TOML file; keys are taken with their type and rule, and `finish()` refuses leftovers."""

    def __init__(self, data: dict[str, Any], source: str, prefix: str) -> None:
        self.data = data
        self.source = source
        self.prefix = prefix
        self._used: set[str] = set()

    def error(self, key: str, rule: str) -> InputError:
        return InputError(f"{self._path(key)}: {rule}", path=self.source)

    def _path(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def has(self, key: str) -> bool:
        return key in self.data

    @overload
    def get(self, key: str, kind: type[T], default: None, check: Callable[[T], bool] | None = ...,
            rule: str = ...) -> T | None: ...

    @overload
    def get(self, key: str, kind: type[T], default: T = ..., check: Callable[[T], bool] | None = ...,
            rule: str = ...) -> T: ...

    def get(
        self,
        key: str,
        kind: type[T],
        default: T | None = _MISSING,
        check: Callable[[T], bool] | None = None,
        rule: str = "",
    ) -> T | None:
        """The value at `key`, of type `kind` (int accepted for float), passing `check` (described by `rule`)."""
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.error(key, "is required")
            return default
        value = self.data[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            if not _finite(value):
                raise self.error(key, f"must be a finite number, got {value!r}")
            value = float(value)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise self.error(key, f"must be {_kind_name(kind)}, got {value!r}")
        if kind is float and isinstance(value, float) and not math.isfinite(value):
            raise self.error(key, f"must be a finite number, got {value!r}")
        if check is not None and not check(value):
            raise self.error(key, f"must be {rule}, got {value!r}")
        return value

    def floats(self, key: str, length: int, default: list[float] | None = None) -> list[float]:
        """A list of exactly `length` finite numbers."""
        self._used.add(key)
        if key not in self.data and default is not None:
            return list(default)
        value = self.get(key, list)
        if len(value) != length or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v) for v in value
        ):
            raise self.error(key, f"must be a list of {length} numbers, got {value!r}")
        return [float(v) for v in value]

    def table(self, key: str, required: bool = True) -> TomlTable:
        self._used.add(key)
        value = self.data.get(key, _MISSING)
        if value is _MISSING:
            if required:
                raise self.error(key, "is required (a table)")
            value = {}
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table, got {value!r}")
        return TomlTable(value, self.source, self._path(key))

    def tables(self, key: str, required: bool = True) -> list[TomlTable]:
        """An array of tables (`[[key]]`)."""
        self._used.add(key)
        value = self.data.get(key, _MISSING)
        if value is _MISSING:
            if required:
                raise self.error(key, "is required (an array of tables)")
            return []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, "must be an array of tables")
        return [TomlTable(v, self.source, f"{self._path(key)}[{i}]") for i, v in enumerate(value)]

    def finish(self) -> None:
        """Refuse keys that were never asked for (misspellings, keys of another version)."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.error(unknown[0], "is not a known key")


def _finite(v: int | float) -> bool:
    """A number that is a finite float (TOML integers may be too large for one)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _kind_name(kind: type) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "a list"}.get(
        kind, kind.__name__
    )
