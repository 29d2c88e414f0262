"""`hil cfg check [--firmware xwr64xx-aop|xwr68xx] [--json] [--require EXPR]... [--profile NAME] FILE...`

Exit 0 when every file is accepted, 1 when any is not, 2 for bad usage or a file that cannot be read (one line on
stderr naming it; the other files are still checked and reported).
"""

from __future__ import annotations

import argparse
import sys

from hil.errors import InputError
from hil.paths import PathRule, check_path
from hil.radar.check import (
    PROFILES,
    check_file,
    parse_requirement,
    render_json,
    render_table,
)
from hil.radar.grammar import Firmware


def register(tree) -> None:
    parser = tree.add("cfg check", None, run,
        description="Run each radar .cfg through a model of the mmWave SDK 3.5 out-of-box firmware, line by line "
                    "from a fresh boot, and report what the firmware would refuse (at the line that causes it), "
                    "what it accepts but cannot do, and the derived radar parameters.",
    )
    parser.add_argument("--firmware", choices=[f.value for f in Firmware], default=Firmware.XWR64XX_AOP.value,
                        help="the image on the module (default: %(default)s, the IWR6843AOPEVM out-of-box image)")
    parser.add_argument("--json", action="store_true", help="print one JSON document instead of tables")
    parser.add_argument("--require", action="append", default=[], metavar="EXPR",
                        help="an application requirement on a derived value, FIELD>=X or FIELD<=X "
                             "(e.g. max_velocity_mps>=2.0); repeatable")
    parser.add_argument("--profile", choices=sorted(PROFILES),
                        help="a bundle of application requirements (ssm: the ring's speed-and-separation needs)")
    parser.add_argument("files", nargs="+", metavar="FILE", help="cfg files to check")


def run(args: argparse.Namespace) -> int:
    for expression in args.require:
        parse_requirement(expression)          # bad expressions are usage errors before any file is read
    results, unreadable = [], False
    for path in args.files:
        try:
            check_path(path, "FILE", PathRule.READ)
            results.append(check_file(path, firmware=Firmware(args.firmware), requires=args.require,
                                      profile=args.profile))
        except InputError as err:
            print(f"hil: {err}", file=sys.stderr)
            unreadable = True
    if args.json:
        print(render_json(results))
    elif results:
        print("\n\n".join(render_table(r) for r in results))
    if unreadable:
        return 2
    return 0 if all(r.accepted for r in results) else 1
