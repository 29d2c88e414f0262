"""The rules a command's path options follow, checked before the command starts anything.

A path a user gives is one of four things: a file the command reads (`READ`), a file it writes or appends to
(`WRITE`: its directory must exist, it must not be a directory), a directory it writes into (`DIR`: made if
missing, so its nearest existing ancestor must be a directory it can write), or a serial port (`PORT`: a character
device, or a pyserial URL such as `rfc2217://host:port`). `check_path` holds a value to its rule and raises one
`InputError` naming the option, the path and the rule broken (a NUL byte, a name over the system's limit, a missing
directory, a file where a directory is wanted or the reverse, a parent that is a file), so every command reports a
bad path the same way: one line, exit 2, and nothing started.
"""

from __future__ import annotations

import errno
import os
import stat
from enum import Enum
from pathlib import Path

from hil.errors import InputError


class PathRule(Enum):
    """What a path option's value must be; the value is the rule as a message states it."""

    READ = "a file to read"
    WRITE = "a file to write, in an existing directory"
    CREATE = "a file to write, its directory made if missing"
    DIR = "a directory to write into, made if missing"
    PORT = "a serial port: a character device or a pyserial URL"


class PathOption:
    """One path-taking option of a command: its rule, and what the rule leaves to others.

    `suffixes`: the endings the value may have (a writer chosen by the file's suffix). `passes`: prefixes that mark a
    value as not a path (a labgrid place). `each`: the command checks every value itself and reports each bad one
    while it goes on with the rest (`hil cfg check FILE...`), so the up-front check leaves it alone. A plain class,
    not a dataclass: `hil.cli` imports this module, and `hil --help` must not pay for `dataclasses`."""

    __slots__ = ("each", "passes", "rule", "suffixes")

    def __init__(self, rule: PathRule, suffixes: tuple[str, ...] = (), passes: tuple[str, ...] = (),
                 each: bool = False) -> None:
        self.rule, self.suffixes, self.passes, self.each = rule, suffixes, passes, each

    def __repr__(self) -> str:
        return f"PathOption({self.rule}, suffixes={self.suffixes}, passes={self.passes}, each={self.each})"


#: Longest path shown whole in a message; longer ones keep their start and end.
_SHOWN_CHARS = 160


def shown(path: str) -> str:
    """`path` as a message prints it: on one line (control characters escaped), long ones cut in the middle."""
    text = path if path.isprintable() else repr(path)[1:-1]
    if len(text) > _SHOWN_CHARS:
        text = f"{text[:100]}...{text[-40:]} ({len(path)} characters)"
    return text


def check_path(value: str, option: str, spec: PathOption | PathRule) -> None:
    """Hold `value` (the text given to `option`) to its rule; `InputError` naming both and the rule when it breaks."""
    spec = spec if isinstance(spec, PathOption) else PathOption(spec)
    if spec.passes and value.startswith(spec.passes):
        return
    rule = spec.rule
    if rule is PathRule.PORT and "://" in value:
        return

    def bad(why: str) -> InputError:
        return InputError(f"{why} ({option} wants {rule.value})", path=shown(value))

    if value == "":
        raise bad("an empty path")
    if "\x00" in value:
        raise bad(f"a NUL byte at character {value.index(chr(0))}: no file can have that name")
    if spec.suffixes and not value.endswith(spec.suffixes):
        raise bad(f"the name must end in {', '.join(spec.suffixes)}, which chooses the format")
    _check_lengths(value, bad)
    try:
        info: os.stat_result | None = os.stat(value)
    except FileNotFoundError:
        info = None
    except OSError as err:
        raise bad(_why(err, value)) from None
    if rule is PathRule.READ:
        if info is None:
            raise bad(_missing(value))
        if stat.S_ISDIR(info.st_mode):
            raise bad("a directory, where a file is wanted")
        if not os.access(value, os.R_OK):
            raise bad("not readable")
    elif rule is PathRule.PORT:
        if info is None:
            raise bad(_missing(value))
        if not stat.S_ISCHR(info.st_mode):
            raise bad("a directory, not a port" if stat.S_ISDIR(info.st_mode) else "not a character device")
    elif rule in (PathRule.WRITE, PathRule.CREATE):
        if info is not None:
            if stat.S_ISDIR(info.st_mode):
                raise bad("a directory, where a file is wanted")
            if not os.access(value, os.W_OK):
                raise bad("not writable")
            return
        if rule is PathRule.CREATE:
            _check_creatable(value, bad)
            return
        parent = os.path.dirname(value) or "."
        if not os.path.isdir(parent):
            raise bad(_missing(value) if not os.path.exists(parent) else f"{shown(parent)} is a file, not a directory")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise bad(f"cannot create files in {shown(parent)}")
    else:
        if info is not None:
            if not stat.S_ISDIR(info.st_mode):
                raise bad("a file, where a directory is wanted")
            if not os.access(value, os.W_OK | os.X_OK):
                raise bad("a directory that cannot be written")
            return
        _check_creatable(value, bad)


def _check_lengths(value: str, bad) -> None:
    name_max, path_max = _limits(value)
    longest = max((p for p in value.split(os.sep)), key=lambda p: len(os.fsencode(p)))
    if len(os.fsencode(longest)) > name_max:
        raise bad(f"a name of {len(os.fsencode(longest))} bytes, over the limit of {name_max}")
    if len(os.fsencode(value)) >= path_max:
        raise bad(f"{len(os.fsencode(value))} bytes long, over the limit of {path_max - 1}")


def _limits(value: str) -> tuple[int, int]:
    """NAME_MAX and PATH_MAX where `value` would live (POSIX's 255 and 4096 where the system will not say)."""
    probe = Path(os.path.abspath(value))
    while not os.path.exists(probe) and probe != probe.parent:
        probe = probe.parent
    try:
        return os.pathconf(probe, "PC_NAME_MAX"), os.pathconf(probe, "PC_PATH_MAX")
    except (OSError, ValueError):
        return 255, 4096


def _check_creatable(value: str, bad) -> None:
    """A missing directory: its nearest existing ancestor must be a directory this process can create entries in."""
    ancestor = Path(os.path.abspath(value)).parent
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise bad(f"{shown(str(ancestor))} is a file, so no directory can be made under it")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise bad(f"cannot create a directory in {shown(str(ancestor))}")


def _missing(value: str) -> str:
    parent = os.path.dirname(os.path.abspath(value))
    return "no such file" if os.path.isdir(parent) else f"no such file (no directory {shown(parent)})"


def _why(err: OSError, value: str) -> str:
    if err.errno == errno.ENOTDIR:
        below = Path(value)
        while below != below.parent and not below.parent.is_file():
            below = below.parent
        return f"{shown(str(below.parent))} is a file, not a directory"
    if err.errno == errno.ENAMETOOLONG:
        return "a name over the system's limit"
    if err.errno == errno.ELOOP:
        return "a loop of symbolic links"
    return err.strerror or str(err)
