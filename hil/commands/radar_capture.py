"""`hil capture record` and `hil capture decode`: record a radar data port to a file; decode a recording or a dump.

    hil capture record --port P [--baud B] [--seconds S] OUT     P: a device path, a pty or a pyserial URL
    hil capture record --rig PATH --slot K [--seconds S] OUT     the slot's data port as the rig file names it
    hil capture decode [--json] [--format sdk3|pplcount] FILE    FILE: a recording or a raw dump (cat /dev/ttyUSB1)

`decode --json` prints one object: {"frames", "points", "rejected", "bytes_skipped", "bytes", "rejected_by_reason",
"tlv_types", "frame_number_gaps", "kind", "format", ...}, counting only accepted frames and their points. Exit codes:
0 fine; 1 a recording ended by a disconnect, or a capture with no frame in it; 2 bad usage or unreadable input.
"""

from __future__ import annotations

import argparse
import json
import sys

from hil.errors import InputError
from hil.radar.capture import FORMATS, decode_file, record
from hil.radar.port import DATA_BAUD
from hil.rig import load_rig


def register(tree) -> None:
    p = tree.add("capture record", None, run_record)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", metavar="P", help="the data port: a device path, a pty or a pyserial URL")
    where.add_argument("--slot", type=int, metavar="K", help="the data port of slot K in the rig description")
    p.add_argument("--rig", metavar="PATH", help="rig description for --slot (default: rigs/emulated.toml)")
    p.add_argument("--baud", type=int, metavar="B", help=f"baud (default: the board's data baud, {DATA_BAUD})")
    p.add_argument("--seconds", type=float, default=10.0, metavar="S", help="how long to record (default 10)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("out", metavar="OUT", help="the recording to write")

    p = tree.add("capture decode", None, run_decode)
    p.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    p.add_argument("--format", choices=FORMATS, default="sdk3",
                   help="sdk3: the out-of-box demo (default); pplcount: the 3D People Counting lab")
    p.add_argument("file", metavar="FILE", help="a recording (hil capture record) or a raw dump")


def run_record(args: argparse.Namespace) -> int:
    if args.seconds <= 0:
        raise InputError(f"--seconds {args.seconds}: give a positive duration")
    port, baud, label = args.port, args.baud, "radar data"
    if args.slot is not None:
        rig = load_rig(args.rig)
        if not 0 <= args.slot < len(rig.board.slots):
            raise InputError(f"--slot {args.slot}: the board has slots 0..{len(rig.board.slots) - 1}")
        port = rig.ports(args.slot).data
        if port is None:
            raise InputError(f"the rig names no data port for slot {args.slot} (an emulated rig's ports come from "
                             f"`hil emulate radar`: pass --port)", path=str(rig.path))
        baud = baud or rig.board.radar_usb.data_baud
        label = f"slot {args.slot} data"
    baud = baud or DATA_BAUD
    if baud <= 0:
        raise InputError(f"--baud {baud}: give a positive baud")
    summary = record(port, args.seconds, args.out, baud=baud, label=label)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        print(f"{summary.path}: {summary.bytes} bytes in {summary.chunks} chunks, {summary.frames} frames, "
              f"{summary.seconds:.1f} s from {summary.port} at {summary.baud} baud")
    if summary.disconnected:
        print(f"hil: {summary.disconnected}; the recording up to then is in {summary.path}", file=sys.stderr)
        return 1
    return 0


def run_decode(args: argparse.Namespace) -> int:
    summary = decode_file(args.file, format=args.format)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        s = summary
        print(f"{s.path}: {s.kind}, {s.format} frames")
        print(f"  frames {s.frames} (numbers {s.first_frame}..{s.last_frame}, {s.frame_number_gaps} missing), "
              f"points {s.points}")
        print(f"  bytes {s.bytes}, skipped {s.bytes_skipped}, rejected {s.rejected}"
              + (f" ({', '.join(f'{k} {v}' for k, v in s.rejected_by_reason.items())})" if s.rejected else ""))
        print(f"  TLV types: {', '.join(f'{k} x{v}' for k, v in s.tlv_types.items()) or 'none'}")
        if s.kind == "recording":
            print(f"  recorded from {s.port} at {s.baud} baud, {s.duration_s:.3f} s in {s.chunks} chunks"
                  + (" (cut short)" if s.truncated else ""))
    return 0 if summary.frames else 1
