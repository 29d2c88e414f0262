"""The `pcb-tools` command: board checks and generators for a board description.

    pcb-tools check [BOARD] [--json] [--coverage-range-m R]
    pcb-tools udev-rules [BOARD] [--hub-location LOC] [--group NAME] [-o FILE]
    pcb-tools extrinsics [BOARD] [--json]

BOARD is a board file; the shipped default board when left out. Exit codes as for `hil`: 0 fine, 1 a check failed,
2 bad usage or an unreadable board file.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from hil.cli import CommandTree
from hil.errors import InputError
from hil.textfile import write_output

MARKS = {"pass": "ok  ", "warn": "WARN", "fail": "FAIL"}


def _board_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("board", nargs="?", metavar="BOARD", help="board file (default: the shipped ring6.toml)")


def _check(args: argparse.Namespace) -> int:
    if args.coverage_range_m is not None and not args.coverage_range_m > 0:
        raise InputError(f"--coverage-range-m: must be greater than 0, got {args.coverage_range_m:g}")
    from hil.board import load_board
    from pcb_tools.checks import run_checks

    board = load_board(args.board)
    checks = run_checks(board, coverage_range_m=args.coverage_range_m)
    failed = any(c.status == "fail" for c in checks)
    if args.json:
        print(json.dumps({"board": str(board.path), "checks": [c.to_json() for c in checks]}, indent=2))
    else:
        print(f"{board.path}: {board.name} revision {board.revision}")
        for c in checks:
            print(f"{MARKS[c.status]}  {c.name}: {c.detail}")
        counts = {s: sum(c.status == s for c in checks) for s in MARKS}
        print(f"{counts['pass']} passed, {counts['warn']} warnings, {counts['fail']} failed")
    return 1 if failed else 0


def _udev(args: argparse.Namespace) -> int:
    from hil.board import load_board
    from pcb_tools.udev import udev_rules

    text = udev_rules(load_board(args.board), hub_location=args.hub_location, group=args.group)
    write_output(text, args.output)
    return 0


def _extrinsics(args: argparse.Namespace) -> int:
    from hil.board import load_board
    from pcb_tools.extrinsics import extrinsics_json, extrinsics_text

    board = load_board(args.board)
    if args.json:
        print(json.dumps(extrinsics_json(board), indent=2))
    else:
        sys.stdout.write(extrinsics_text(board))
    return 0


def build_tree() -> CommandTree:
    tree = CommandTree("pcb-tools", "Board description checks and generators for the radar ring PCB.")
    p = tree.add("check", "check power, inrush, hub ports, port power, USB ids, crystal and coverage", _check)
    _board_argument(p)
    p.add_argument("--json", action="store_true", help='print {"checks": [{"name", "status", "detail", ...}]}')
    p.add_argument("--coverage-range-m", type=float, metavar="R",
                   help="judge coverage at R metres from the ring's centre (default: far from the ring)")
    p = tree.add("udev-rules", "print udev rules naming each slot's ports by USB path", _udev)
    _board_argument(p)
    p.add_argument("--hub-location", metavar="LOC", help='pin the hub to this host USB location, e.g. "1-2"')
    p.add_argument("--group", default="plugdev", help="group given the sequencer and hub port power (plugdev)")
    p.add_argument("-o", "--output", metavar="FILE", help="write the rules to FILE instead of stdout")
    p = tree.add("extrinsics", "print each slot's 4x4 module -> ring transform", _extrinsics)
    _board_argument(p)
    p.add_argument("--json", action="store_true", help="print the transforms as JSON")
    return tree


def main(argv: Sequence[str] | None = None) -> int:
    return build_tree().main(argv)


if __name__ == "__main__":
    sys.exit(main())
