"""The `hil` command: a tree of subcommands, each living in `hil.commands.<area>`.

This module only builds the tree and turns the suite's errors into one line on stderr and an exit code:
0 fine, 1 the check or run failed, 2 bad usage or unreadable input. Never a traceback for bad input.

`COMMANDS` names every subcommand, its module and its one-line help, so the tree imports only the module of the
command being run (`hil cfg check` never imports the safety path or scipy); `hil --help` imports none of them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Mapping, Sequence

from hil.errors import HilError
from hil.paths import PathOption, PathRule, check_path

Runner = Callable[[argparse.Namespace], int]

#: Every subcommand: its path, the module whose `register(tree)` adds it, its help; in `hil --help` order.
COMMANDS: dict[str, tuple[str, str]] = {
    "cfg check": ("hil.commands.cfg",
                  "the firmware's verdict on radar .cfg files, errors at the causing line, derived parameters"),
    "capture record": ("hil.commands.radar_capture", "record a radar data port (arrival times included) to a file"),
    "capture decode": ("hil.commands.radar_capture", "decode a recording or a raw byte dump of a data port"),
    "capture stats": ("hil.commands.radar_capture",
                      "a capture's point-cloud and timing figures, as the reference measured real recordings"),
    "capture export": ("hil.commands.radar_capture", "a capture's frames as JSON lines or ROS 2 point clouds (MCAP)"),
    "emulate radar": ("hil.commands.radar_emulate", "run emulated radar modules on pseudo-terminals"),
    "rig boot": ("hil.commands.rig", "power the ring one module at a time and report where each enumerated"),
    "safety config": ("hil.commands.safety",
                      "validate a safety configuration and show its values and protective distances"),
    "safety log": ("hil.commands.safety", "summarise a decision log; --replay re-runs it through the supervisor"),
    "emulate ur": ("hil.commands.robot", "run the UR controller emulator (RTDE, dashboard, script ports)"),
    "demo": ("hil.commands.demo", "the main job: the emulated ring, a person and the arm, judged from ground truth"),
    "can log": ("hil.commands.can", "decode a CAN log into SRDOs, NMT, heartbeats, SDOs and the faults it shows"),
    "lab export": ("hil.commands.lab", "write a rig's labgrid exporter configuration: one place, a resource per device"),
    "lab serve": ("hil.commands.lab", "serve a rig's devices for its labgrid place (RFC 2217, hidtcp, portlist)"),
}


_READ, _WRITE, _DIR = PathOption(PathRule.READ), PathOption(PathRule.WRITE), PathOption(PathRule.DIR)
_CREATE = PathOption(PathRule.CREATE)
_RIG_OR_PLACE = PathOption(PathRule.READ, passes=("labgrid://", "place:"))     # hil.lab.spec's place forms
#: python-can's writers, chosen by the suffix (`can.Logger`)
_CAN_LOG = PathOption(PathRule.WRITE, suffixes=(".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc", ".txt"))

#: Every option of every command whose value is a path (by its argparse dest) and the rule it follows. The tree
#: checks them all before it runs the command (`check_paths`), so a bad path is one line and exit 2 before any
#: emulator or device is started; `tests/commands/test_paths.py` finds every option that looks like a path and
#: requires it here.
PATH_OPTIONS: dict[str, dict[str, PathOption]] = {
    "cfg check": {"files": PathOption(PathRule.READ, each=True)},
    "capture record": {"port": PathOption(PathRule.PORT), "rig": _READ, "out": _WRITE},
    "capture decode": {"file": _READ},
    "capture stats": {"file": _READ},
    "capture export": {"file": _READ, "mcap": _WRITE},
    "emulate radar": {"replay": _READ, "rig": _READ, "board": _READ, "frame_log": _WRITE},
    "rig boot": {"rig": _RIG_OR_PLACE},
    "safety config": {"file": _READ},
    "safety log": {"file": _READ},
    "emulate ur": {"log": _WRITE, "can_log": _CAN_LOG},
    "demo": {"out": _DIR, "rig": _READ, "safety": _READ, "mcap": _CREATE},
    "can log": {"file": _READ},
    "lab export": {"rig": _READ, "output": _WRITE},
    "lab serve": {"rig": _READ, "world": _DIR},
}


class CommandTree:
    """Subcommands addressed by their path ("cfg check", "emulate radar"); groups are made as paths need them.

    `commands` maps each path to (module, help); `load(argv)` registers the modules that `argv` needs and, for
    every other command, a parser that only carries its help (enough for listings and usage errors)."""

    def __init__(self, prog: str, description: str,
                 commands: Mapping[str, tuple[str, str]] | None = None) -> None:
        self.parser = argparse.ArgumentParser(prog=prog, description=description)
        self._subparsers: dict[tuple[str, ...], argparse._SubParsersAction] = {(): self.parser.add_subparsers(dest="command", metavar="COMMAND", required=True)}
        self._prog = prog
        self._commands = dict(commands or {})
        self.parsers: dict[str, argparse.ArgumentParser] = {}     # each registered command's own parser

    def add(self, path: str, help: str | None, run: Runner,
            description: str | None = None) -> argparse.ArgumentParser:
        """Add the command at `path` (help None: the one in the command table); returns its parser."""
        words = tuple(path.split())
        if help is None:
            help = self._commands[path][1]
        parent = self._group(words[:-1])
        parser = parent.add_parser(words[-1], help=help, description=description or help)
        parser.set_defaults(run=run, command_path=path)
        self.parsers[path] = parser
        return parser

    def load(self, argv: Sequence[str]) -> None:
        """Register the modules the command line asks for (all of a group for `hil GROUP --help`), and a bare
        parser for every other command."""
        words = tuple(a for a in argv if not a.startswith("-"))
        paths = {path: tuple(path.split()) for path in self._commands}
        chosen = [p for p, w in paths.items() if words[:len(w)] == w]
        if not chosen and words:
            chosen = [p for p, w in paths.items() if w[:len(words)] == words]
        modules = {self._commands[p][0] for p in chosen}
        for module in dict.fromkeys(self._commands[p][0] for p in self._commands):
            if module in modules:
                importlib.import_module(module).register(self)
        for path, (module, help) in self._commands.items():
            if module not in modules:
                words_ = paths[path]
                self._group(words_[:-1]).add_parser(words_[-1], help=help, description=help)

    def _group(self, words: tuple[str, ...]) -> argparse._SubParsersAction:
        if words not in self._subparsers:
            outer = self._group(words[:-1])
            group = outer.add_parser(words[-1], help=f"{' '.join(words)} commands")
            self._subparsers[words] = group.add_subparsers(
                dest="_".join(words), metavar="COMMAND", required=True
            )
        return self._subparsers[words]

    def main(self, argv: Sequence[str] | None = None) -> int:
        """Parse `argv`, run the command, and map errors to exit codes."""
        args = self.parser.parse_args(argv)
        try:
            self.check_paths(args)
            return int(args.run(args))
        except HilError as err:
            print(f"{self._prog}: {err}", file=sys.stderr)
            return err.exit_code
        except KeyboardInterrupt:
            return 130
        except BrokenPipeError:
            return 0


    def check_paths(self, args: argparse.Namespace) -> None:
        """Hold every path the command was given to its rule in `PATH_OPTIONS` (`InputError` at the first bad one)."""
        path = getattr(args, "command_path", None)
        parser = self.parsers.get(path) if isinstance(path, str) else None
        if path is None or parser is None:
            return
        options = PATH_OPTIONS.get(path, {})
        for action in parser._actions:
            spec = options.get(action.dest)
            value = getattr(args, action.dest, None)
            if spec is None or spec.each or value is None:
                continue
            name = action.option_strings[-1] if action.option_strings else str(action.metavar or action.dest)
            for item in value if isinstance(value, list) else [value]:
                check_path(str(item), name, spec)


def build_tree(argv: Sequence[str] | None = None) -> CommandTree:
    """The `hil` tree with the modules `argv` needs (every module when `argv` is None)."""
    tree = CommandTree("hil", "Radar-ring HIL suite: validate radar configurations, run emulators, bring up the rig.",
                       COMMANDS)
    if argv is None:
        for module in dict.fromkeys(m for m, _ in COMMANDS.values()):
            importlib.import_module(module).register(tree)
    else:
        tree.load(argv)
    return tree


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return build_tree(argv).main(argv)


if __name__ == "__main__":
    sys.exit(main())
