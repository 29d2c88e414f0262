"""`hil rig boot [--rig PATH] [--json] [--fail-slot K]... [--retries N]`

Powers the ring one module at a time and reports where each enumerated: a progress line per slot, or with `--json`
one document `{"slots": [{"slot", "hub_port", "cli", "data", "serial", "state", "reason", "powered_t",
"enumerated_t", ...}], "power_events": [{"t", "slot", "on"}], "boot_s"}` (times in seconds from the start).
`--fail-slot K` makes emulated module K dead (it enumerates but never boots), to walk the failure path.
Exit 0 when every slot is ok, 1 when any is not (or the sequencer does not answer), 2 for bad usage.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from hil.bringup import SlotReport
from hil.commands.progress import Ticker
from hil.emulation.rig import EmulatedRig
from hil.errors import InputError
from hil.lab.place import held_rig
from hil.rig import RigDescription
from hil.rigs import open_rig


def register(tree) -> None:
    parser = tree.add("rig boot", None, run,
        description="All channels off, then per slot: power on through the sequencer, wait for its CP2105 at its "
                    "hub port, read the banner and version on its CLI, next slot. Works on the emulated rig by "
                    "default and on a bench with --rig.",
    )
    parser.add_argument("--rig", metavar="PATH|PLACE",
                        help="rig description (default: rigs/emulated.toml) or a labgrid place (labgrid://HOST:PORT/"
                             "PLACE, place:NAME), held while the ring boots")
    parser.add_argument("--json", action="store_true", help="print one JSON document instead of progress lines")
    parser.add_argument("--fail-slot", type=int, action="append", default=[], metavar="K",
                        help="emulated rigs only: module K is dead (enumerates, never banners); repeatable")
    parser.add_argument("--retries", type=int, default=1, metavar="N",
                        help="power-cycle a failed slot up to N times before giving up (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    if args.retries < 0:
        raise InputError(f"--retries: must be 0 or more, got {args.retries}")
    with held_rig(args.rig) as description:
        return _boot(args, description)


def _boot(args: argparse.Namespace, description: RigDescription) -> int:
    if args.fail_slot and (not description.emulated or description.remote is not None):
        raise InputError("--fail-slot needs an emulated rig: a bench module cannot be made dead on demand",
                         path=str(description.path))
    for k in args.fail_slot:
        if not 0 <= k < len(description.board.slots):
            raise InputError(f"--fail-slot {k}: the board has slots 0..{len(description.board.slots) - 1}")
    with open_rig(description) as rig:
        if args.fail_slot and isinstance(rig.emulator, EmulatedRig):
            for k in args.fail_slot:
                rig.emulator.inject("dead", slot=k, power_ons=None)
        slots = [s.index for s in description.board.slots]
        done: list[int] = []
        started = [time.monotonic()]

        def waiting() -> str:
            left = [k for k in slots if k not in done]
            if not left:
                return "the ring is up; closing"
            return f"slot {left[0]}: still booting, {time.monotonic() - started[0]:.1f} s since its turn came"

        with Ticker(waiting) as ticker:       # a failed slot waits out its timeouts on every attempt: seconds

            def slot_done(r: SlotReport) -> None:
                done.append(r.slot)
                started[0] = time.monotonic()
                if not args.json:
                    print(r.line(), flush=True)
                ticker.said()

            def retrying(r: SlotReport, attempt: int) -> None:
                print(f"hil: slot {r.slot}: {r.state}: {r.reason}; power-cycling it, attempt {attempt} of "
                      f"{1 + args.retries}", file=sys.stderr, flush=True)
                ticker.said()

            report = rig.boot(retries=args.retries, on_slot=slot_done, on_retry=retrying)
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        good = sum(s.ok for s in report.slots)
        print(f"{good}/{len(report.slots)} slots ok in {report.boot_s:.2f} s"
              + (f" (sequencer {report.sequencer})" if report.sequencer else ""))
    return 0 if report.ok else 1
