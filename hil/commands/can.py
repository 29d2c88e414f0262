"""`hil can log FILE [--json] [--summary] [--node-id N]`: decode a CAN log (candump .log, ASC, BLF) as the safety channel.

Prints every frame named (NMT, GFC, demand and status SRDOs, heartbeat, SDO, EMCY, error frames), the channel's
timing it judged with (the module's own SCT, SRVT and COB-IDs where the log holds its SDO answers), the faults the
log shows (a broken pair, a counter that repeats or jumps, a gap longer than the SCT, the module's own fault, error
frames, a reset in the run) and, as notes, what a healthy run's start-up and teardown show (the boot-up, the latch
before the first reset, the SCT once the host has gone); `--json` prints one document. `--summary` leaves out the
frames (a demo's log holds thousands) and keeps the counts, the timing, the faults and the notes. Exit 0 with no fault, 1 with
faults, 2 for a file that cannot be read or holds no CAN frame (a binary or non-candump file). The decoder is
imported only when the command runs.
"""

from __future__ import annotations

import argparse
import json


def register(tree) -> None:
    p = tree.add("can log", None, run_log)
    p.add_argument("file", metavar="FILE", help="a python-can log file (candump .log, .asc, .blf, .csv)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--summary", action="store_true",
                   help="counts by kind, timing, faults and notes, without a line (or a record) per frame")
    p.add_argument("--node-id", type=int, default=None, metavar="N", help="the safety module's node id (default 16)")


def run_log(args: argparse.Namespace) -> int:
    from hil.can.params import ChannelParams
    from hil.can.records import decode_log, format_table
    from hil.errors import InputError

    try:
        params = ChannelParams() if args.node_id is None else ChannelParams(module_node_id=args.node_id)
    except Exception as err:
        raise InputError(f"--node-id: {err}") from None
    decoded = decode_log(args.file, params)
    if args.json:
        print(json.dumps(decoded.as_json(frames=not args.summary)))
    else:
        print(format_table(decoded, frames=not args.summary))
    return 1 if decoded.faults else 0
