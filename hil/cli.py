"""The `hil` command: a tree of subcommands, each living in `hil.commands.<area>`.

This module only builds the tree and turns the suite's errors into one line on stderr and an exit code:
0 fine, 1 the check or run failed, 2 bad usage or unreadable input. Never a traceback for bad input.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from hil.errors import HilError

Runner = Callable[[argparse.Namespace], int]

#: Modules whose `register(tree)` adds their subcommands, in the order `hil --help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "hil.commands.cfg",
    "hil.commands.radar_capture",
    "hil.commands.radar_emulate",
    "hil.commands.rig",
    "hil.commands.safety",
    "hil.commands.robot",
    "hil.commands.demo",
    "hil.commands.can",
)


class CommandTree:
    """Subcommands addressed by their path ("cfg check", "emulate radar"); groups are made as paths need them."""

    def __init__(self, prog: str, description: str) -> None:
        self.parser = argparse.ArgumentParser(prog=prog, description=description)
        self._subparsers = {(): self.parser.add_subparsers(dest="command", metavar="COMMAND", required=True)}
        self._prog = prog

    def add(self, path: str, help: str, run: Runner, description: str | None = None) -> argparse.ArgumentParser:
        """Add the command at `path`; returns its parser for the caller's options."""
        words = tuple(path.split())
        parent = self._group(words[:-1])
        parser = parent.add_parser(words[-1], help=help, description=description or help)
        parser.set_defaults(run=run)
        return parser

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
            return int(args.run(args))
        except HilError as err:
            print(f"{self._prog}: {err}", file=sys.stderr)
            return err.exit_code
        except KeyboardInterrupt:
            return 130
        except BrokenPipeError:
            return 0


def build_tree() -> CommandTree:
    tree = CommandTree("hil", "Radar-ring HIL suite: validate radar configurations, run emulators, bring up the rig.")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(tree)
    return tree


def main(argv: Sequence[str] | None = None) -> int:
    return build_tree().main(argv)


if __name__ == "__main__":
    sys.exit(main())
