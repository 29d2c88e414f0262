"""`hil capture record|decode|stats|export`: record a radar data port to a file; decode, measure or export a capture.

    hil capture record --port P [--baud B] [--seconds S] [--frames N] OUT    P: a device path, a pty or a pyserial URL
    hil capture record --rig PATH --slot K [--seconds S] [--frames N] OUT    the slot's data port in the rig file
    hil capture decode [--json] [--format F] FILE                FILE: a recording or a raw dump (cat /dev/ttyUSB1)
    hil capture stats [--json] [--format F] [--height M] [--tilt DEG] [--period-ms MS] FILE
    hil capture export --jsonl [--format F] FILE                 one JSON line per frame: t, frame, points
    hil capture export --mcap OUT [--slot K] [--format F] FILE   ROS 2 point clouds in an MCAP (rosbag2's format)

F is sdk3, pplcount or tracking3d; without --format it is read from the first frames (`sniff_format`), and a file
with no frame of any is bad input. `decode --json` prints one object: {"frames", "points", "rejected",
"bytes_skipped", "bytes", "rejected_by_reason", "tlv_types", "frame_number_gaps", "kind", "format", "sniffed", ...},
counting only accepted frames and their points. `stats` gives the reference's figures (`hil.radar.capture_stats`).
Exit codes: 0 fine; 1 a recording ended by a disconnect or holding no frame, or no frame in a capture of a forced
--format; 2 bad usage, or a file unreadable, broken or of no known format (one line naming it and why). A recording
longer than a few seconds prints its progress on stderr every `hil.radar.capture.PROGRESS_EVERY_S`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from hil.errors import InputError
from hil.radar.capture import FORMATS, decode_file, record
from hil.radar.port import DATA_BAUD
from hil.rig import load_rig

_FORMAT_HELP = ("sdk3: the out-of-box demo; pplcount: the 3D People Counting lab; tracking3d: the 3D People "
                "Tracking demo (default: read from the first frames)")


def register(tree) -> None:
    p = tree.add("capture record", None, run_record)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", metavar="P", help="the data port: a device path, a pty or a pyserial URL")
    where.add_argument("--slot", type=int, metavar="K", help="the data port of slot K in the rig description")
    p.add_argument("--rig", metavar="PATH", help="rig description for --slot (default: rigs/emulated.toml)")
    p.add_argument("--baud", type=int, metavar="B", help=f"baud (default: the board's data baud, {DATA_BAUD})")
    p.add_argument("--seconds", type=float, default=10.0, metavar="S", help="how long to record (default 10)")
    p.add_argument("--frames", type=int, metavar="N", help="stop once N frames came, if before --seconds")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("out", metavar="OUT", help="the recording to write")

    p = tree.add("capture decode", None, run_decode)
    p.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    p.add_argument("--format", choices=FORMATS, help=_FORMAT_HELP)
    p.add_argument("file", metavar="FILE", help="a recording (hil capture record) or a raw dump")

    p = tree.add("capture stats", None, run_stats)
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--format", choices=FORMATS, help=_FORMAT_HELP)
    p.add_argument("--height", type=float, metavar="M",
                   help="sensor height above the floor (default 2.0: the reference recording's cfg)")
    p.add_argument("--tilt", type=float, metavar="DEG",
                   help="sensor tilt down from level (default 15: the reference recording's cfg)")
    p.add_argument("--period-ms", type=float, metavar="MS", help="frame period (default: the median interval)")
    p.add_argument("file", metavar="FILE", help="a recording (hil capture record) or a raw dump")

    p = tree.add("capture export", None, run_export)
    to = p.add_mutually_exclusive_group(required=True)
    to.add_argument("--jsonl", action="store_true",
                    help="one JSON object per frame: t (s, recordings only), frame, points [x, y, z, v, snr_db]")
    to.add_argument("--mcap", metavar="OUT", help="an MCAP of ROS 2 sensor_msgs/PointCloud2, one per frame "
                                                  "(hil.recordings.capture)")
    p.add_argument("--slot", type=int, metavar="K", help="with --mcap: the board slot the capture came from (frame "
                   "radar_K, placed on the ring by /tf; default: frame radar)")
    p.add_argument("--period-ms", type=float, metavar="MS", help="with --mcap: the period a raw dump's frames are "
                   "stamped at (a dump has no arrival times; default 100)")
    p.add_argument("--format", choices=FORMATS, help=_FORMAT_HELP)
    p.add_argument("file", metavar="FILE", help="a recording (hil capture record) or a raw dump")


def run_record(args: argparse.Namespace) -> int:
    if not 0 < args.seconds < math.inf:            # nan and inf too: a recording must end
        raise InputError(f"--seconds {args.seconds}: give a positive, finite duration")
    if args.frames is not None and args.frames <= 0:
        raise InputError(f"--frames {args.frames}: give a positive count")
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

    def progress(elapsed_s: float, size: int, frames: int) -> None:
        print(f"hil: recording {port}: {elapsed_s:.0f} s of {args.seconds:g}, {size} bytes, {frames} frames",
              file=sys.stderr, flush=True)

    summary = record(port, args.seconds, args.out, baud=baud, label=label, frames=args.frames, progress=progress)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        print(f"{summary.path}: {summary.bytes} bytes in {summary.chunks} chunks, {summary.frames} frames, "
              f"{summary.seconds:.1f} s from {summary.port} at {summary.baud} baud")
    if summary.disconnected:
        print(f"hil: {summary.disconnected}; the recording up to then is in {summary.path}", file=sys.stderr)
        return 1
    if not summary.frames:
        print(f"hil: {summary.path}: no frame recorded in {summary.seconds:.1f} s from {summary.port} "
              f"({summary.bytes} bytes: {'silent' if not summary.bytes else 'none of them a frame'} at {baud} baud)",
              file=sys.stderr)
        return 1
    return 0


def run_decode(args: argparse.Namespace) -> int:
    summary = decode_file(args.file, format=args.format)
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        s = summary
        print(f"{s.path}: {s.kind}, {s.format} frames" + (" (format read from the stream)" if s.sniffed else ""))
        print(f"  frames {s.frames} (numbers {s.first_frame}..{s.last_frame}, {s.frame_number_gaps} missing), "
              f"points {s.points}")
        print(f"  bytes {s.bytes}, skipped {s.bytes_skipped}, rejected {s.rejected}"
              + (f" ({', '.join(f'{k} {v}' for k, v in s.rejected_by_reason.items())})" if s.rejected else ""))
        print(f"  TLV types: {', '.join(f'{k} x{v}' for k, v in s.tlv_types.items()) or 'none'}")
        if s.kind == "recording":
            print(f"  recorded from {s.port} at {s.baud} baud, {s.duration_s:.3f} s in {s.chunks} chunks"
                  + (" (cut short)" if s.truncated else ""))
    return 0 if summary.frames else 1


def run_stats(args: argparse.Namespace) -> int:
    # scipy (the linkage) is imported by this command only
    from hil.radar.capture_stats import CloudStats, Mounting
    from hil.radar.cloud import cloud
    if args.height is not None and not 0 < args.height < 20:
        raise InputError(f"--height {args.height}: give the sensor's height above the floor in metres (0-20)")
    if args.tilt is not None and not -90 <= args.tilt <= 90:
        raise InputError(f"--tilt {args.tilt}: give the tilt down from level in degrees (-90..90)")
    if args.period_ms is not None and not args.period_ms > 0:
        raise InputError(f"--period-ms {args.period_ms}: give a positive frame period")
    given = args.height is not None or args.tilt is not None
    mounting = Mounting(2.0 if args.height is None else args.height, 15.0 if args.tilt is None else args.tilt, given)
    stats = CloudStats(mounting, args.period_ms)
    summary = decode_file(args.file, format=args.format, on_frame=lambda f: stats.add(cloud(f), f.arrival_time))
    figures = {"path": summary.path, "kind": summary.kind, "format": summary.format, "sniffed": summary.sniffed,
               **stats.figures()}
    if args.json:
        print(json.dumps(figures))
    else:
        print("\n".join(_stats_lines(figures)))
    return 0 if summary.frames else 1


def run_export(args: argparse.Namespace) -> int:
    if args.mcap is not None:
        return _export_mcap(args)
    if args.slot is not None or args.period_ms is not None:
        raise InputError("--slot and --period-ms go with --mcap (a JSON line has the sensor's frame, no stamp)")
    from hil.radar.cloud import frame_record

    def write(frame: Any) -> None:
        sys.stdout.write(json.dumps(frame_record(frame)) + "\n")

    summary = decode_file(args.file, format=args.format, on_frame=write)
    return 0 if summary.frames else 1


def _export_mcap(args: argparse.Namespace) -> int:
    from hil.board import load_board
    from hil.recordings.capture import RAW_PERIOD_S, export_capture
    if args.period_ms is not None and not args.period_ms > 0:
        raise InputError(f"--period-ms {args.period_ms}: give a positive frame period")
    board = load_board() if args.slot is not None else None
    if board is not None and args.slot not in {s.index for s in board.slots}:
        raise InputError(f"--slot {args.slot}: the board has slots {', '.join(str(s.index) for s in board.slots)}",
                         path=str(board.path))
    written = export_capture(args.file, args.mcap, format=args.format, slot=args.slot, board=board,
                             raw_period_s=RAW_PERIOD_S if args.period_ms is None else args.period_ms / 1000.0)
    print(written.line())
    return 0 if written.frames else 1


def _stats_lines(f: dict[str, Any]) -> list[str]:
    """The figures as the reference tabulates them, a line per group."""
    m, pp, ps, st, iv = f["mounting"], f["person"], f["points_per_frame"], f["stray"], f["intervals"]
    where = (f"sensor {m['height_m']:g} m up, tilted {m['tilt_deg']:g}° down"
             + ("" if m["given"] else " (⚠ the reference recording's mounting: give --height and --tilt)"))
    lines = [
        f"{f['path']}: {f['kind']}, {f['format']} frames{' (format read from the stream)' if f['sniffed'] else ''},"
        f" {f['frames']} frames; {where}",
        f"  points per frame p5/p25/p50/p75/p95 {_qs(ps, (5, 25, 50, 75, 95))} (mean {_n(ps['mean'])}); "
        f"frames < 10 points {_pc(f['frames_under_10_points'])}, < 5 {_pc(f['frames_under_5_points'])}; "
        f"count CV {_n(f['count_cv'])}, mean change {_pc(f['count_mean_change'])} of the mean",
        f"  near field (< 0.4 m) {_n(f['near_field_per_frame'])} per frame; below the floor or above 2.6 m "
        f"{_n(f['below_floor_or_above_2_6_m_per_frame'])} per frame; |v| < 0.08 m/s {_pc(f['slow_share'])}; "
        f"Doppler p90-p10 {_n(f['doppler_spread_mps'])} m/s; SNR p5/p50/p95 {_qs(f['snr_db'], (5, 50, 95))} dB",
        f"  person (single linkage 0.5 m, range >= 0.4 m, >= 5 points) in {_pc(pp['frames_share'])} of frames: "
        f"points p5/p50/p95 {_qs(pp['points_per_frame'], (5, 50, 95))} (mean {_n(pp['points_per_frame']['mean'])}); "
        f"< 10 {_pc(pp['frames_under_10_points'])}, < 5 {_pc(pp['frames_under_5_points'])}; "
        f"CV {_n(pp['count_cv'])}, mean change {_pc(pp['count_mean_change'])}",
        f"    by range {', '.join(f'{k} m {_n(v)}' for k, v in pp['points_by_range_m'].items())}",
        f"    height span {_n(pp['height_span_m']['p50'])} m ({_n(pp['height_span_m']['p25'])}-"
        f"{_n(pp['height_span_m']['p75'])}), x + y span {_n(pp['xy_span_m_p50'])} m; Doppler spread "
        f"{' / '.join(_n(v) for v in pp['doppler_spread_mps_by_speed'].values())} m/s at "
        f"{' / '.join(pp['doppler_spread_mps_by_speed'])} m/s; SNR p5/p50/p95 {_qs(pp['snr_db'], (5, 50, 95))} dB",
        f"  stray points {_n(st['per_frame_with_person']['mean'])} per frame with the person (p50 "
        f"{_n(st['per_frame_with_person']['p50'])}, p95 {_n(st['per_frame_with_person']['p95'])}), "
        f"{_n(st['per_frame_without_person'])} without; {_pc(st['near_person_doppler_share'])} within 0.15 m/s of "
        f"the person's Doppler; SNR p50 {_n(st['snr_db_p50'])} dB",
    ]
    if iv is None:
        lines.append("  frame intervals: no arrival times (a raw dump)")
    else:
        period = f"{iv['period_ms']:g} ms" + ("" if iv["period_given"] else ", ⚠ the median interval")
        lines.append(f"  frame intervals p1/p5/p50/p95/p99 {_qs(iv, (1, 5, 50, 95, 99), '_ms')} ms, std "
                     f"{_n(iv['std_ms'])} ms; over 1.5 periods {_pc(iv['over_1_5_periods'])}, under half a period "
                     f"{_pc(iv['under_half_period'])} (period {period})")
    if f["non_finite_points"]:
        lines.append(f"  {f['non_finite_points']} points with non-finite coordinates left out of the geometry")
    return lines


def _n(v: float | None) -> str:
    return "-" if v is None else f"{v:.3g}"


def _pc(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.3g} %"


def _qs(d: dict[str, float | None], qs: tuple[int, ...], suffix: str = "") -> str:
    return "/".join(_n(d[f"p{q}{suffix}"]) for q in qs)
