"""`hil safety config [FILE] [--json]` and `hil safety log FILE [--replay] [--json]`.

`config` validates a safety configuration (the shipped defaults, or FILE over them, then the environment's
`HIL_SCENARIO_SAFETY` and `HIL_STOP_CHANNEL` and the options, as `hil.safety.config.resolve_safety_config` layers
them) and prints every value with where it came from (default, file, environment, option) and the protective
distances it gives on the default ring. `log` summarises a decision log (mode changes, stops, the closest
approach against S_p, frame latencies); with `--replay` it also runs the recorded events through a fresh supervisor
and fails (exit 1) if any decision comes out differently. Both read the log once, a record at a time, and keep only
counts, the first mode changes and stops, and streaming percentiles (`hil.quantiles`, within 0.5 %), so a log of
hours costs the memory of a log of a minute. Exit 2 for a file that cannot be read or is malformed.
"""

from __future__ import annotations

import argparse
import json

from hil.board import load_board
from hil.safety.config import STOP_CHANNELS, resolve_safety_config
from hil.safety.distance import (
    DistanceModel,
    position_uncertainty_m,
    radar_figures,
    reaction_time,
)

#: Reference ranges at which `hil safety config` shows S_p.
REFERENCE_RANGES_M = (1.0, 2.0, 3.0)


def register(tree) -> None:
    p = tree.add("safety config", None, run_config)
    p.add_argument("file", nargs="?", metavar="FILE", help="a safety config over the shipped defaults")
    p.add_argument("--stop-channel", choices=STOP_CHANNELS, help="[stop] channel, as `hil demo --stop-channel`")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p = tree.add("safety log", None, run_log)
    p.add_argument("file", metavar="FILE", help="a decision log (JSON lines)")
    p.add_argument("--replay", action="store_true", help="replay the recorded events and compare every decision")
    p.add_argument("--json", action="store_true", help="print one JSON document")


def run_config(args: argparse.Namespace) -> int:
    config = resolve_safety_config(args.file, options={"stop.channel": ("--stop-channel", args.stop_channel)})
    board = load_board()
    figures = radar_figures(board, config)[board.slots[0].index]
    model = DistanceModel(config)
    t_r = reaction_time(config, figures.frame_period_s, 0.0).total_s
    rows = []
    for r in REFERENCE_RANGES_M:
        z_d = position_uncertainty_m(r, figures, config.distance.sensor_cells, config.distance.angle_cells)
        grid = model.over_grid(approach_mps=0.0, separation_m=r, t_r_s=t_r, z_d_m=z_d)
        rows.append({"range_m": r, "z_d_m": round(z_d, 3), "s_p_slowest_m": round(float(grid[0]), 3),
                     "s_p_full_speed_m": round(float(grid[-1]), 3)})
    if args.json:
        print(json.dumps({"source": config.source, "config": config.as_dict(), "sources": dict(config.sources),
                          "t_r_s": round(t_r, 4), "protective_distance": rows}, indent=2))
        return 0
    print(f"safety config: {config.source}")
    for section, values in config.as_dict().items():
        print(f"[{section}]")
        for key, value in values.items():
            print(f"  {key:<26} {_toml(value):<12} {config.sources[f'{section}.{key}']}")
    print(f"\nS_p for a person walking at ISO 13855's speed, T_r {1000 * t_r:.0f} ms ({config.radar.lost_after_periods:g} "
          f"frame periods of {board.slots[0].cfg.name} + command + the longer of deadline and watchdog; the wire "
          f"time adds per frame):")
    print(f"  {'range':>7} {'Z_d':>7} {'slowest':>9} {'full speed':>11}")
    for row in rows:
        print(f"  {row['range_m']:>6.1f}m {row['z_d_m']:>6.2f}m {row['s_p_slowest_m']:>8.2f}m "
              f"{row['s_p_full_speed_m']:>10.2f}m")
    return 0


def _toml(value: object) -> str:
    """A value as the TOML file spells it (true, "rtde", 0.85), so a line can be copied into a file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return json.dumps(value) if isinstance(value, str) else str(value)


def run_log(args: argparse.Namespace) -> int:
    from hil.safety.decisions import LogSummary, iter_log, replay_stream  # the supervisor: scipy

    header, records = iter_log(args.file)
    summary = LogSummary()
    differing, first, replayed = 0, None, 0
    if args.replay:                     # one pass: each record summarised and replayed, none kept
        for record, decision in replay_stream(header, records, str(args.file)):
            summary.add(record)
            replayed += 1
            if not record.same_decision(decision):
                differing += 1
                if first is None:
                    first = {"line": record.line, "logged": record.reason, "replayed": decision.reason}
    else:
        for record in records:
            summary.add(record)
    lat = summary.latency_ms
    doc = {
        "file": str(args.file), "decisions": summary.decisions, "events": summary.events,
        "span_s": round(summary.t_last, 3),
        "modes": [{"t": round(t, 3), "mode": m, "reason": why} for t, m, why in summary.modes],
        "mode_changes": summary.mode_changes,
        "stops": [round(t, 3) for t in summary.stops], "stop_count": summary.stop_count,
        "unlocks": [round(t, 3) for t in summary.unlocks], "unlock_count": summary.unlock_count,
        "closest_approach": summary.closest,
        "latency_ms": ({"frames": lat.count, "p50": round(lat.quantile(0.5) or 0.0, 3),
                        "p99": round(lat.quantile(0.99) or 0.0, 3), "max": round(lat.max, 3),
                        "relative_error": round(lat.relative_error, 4)} if lat.count else None),
    }
    if args.replay:
        doc["replay"] = {"decisions": replayed, "differing": differing, "first": first}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        _print_log_summary(doc)
    return 1 if differing else 0


def _print_log_summary(s: dict) -> None:
    print(f"{s['file']}: {s['decisions']} decisions over {s['span_s']:.1f} s "
          f"({', '.join(f'{n} {e}' for e, n in sorted(s['events'].items()))})")
    print("mode changes:" + (f" (the first {len(s['modes'])} of {s['mode_changes']})"
                             if s["mode_changes"] > len(s["modes"]) else ""))
    for m in s["modes"]:
        print(f"  {m['t']:8.3f} s  {m['mode']:<8} {m['reason']}")
    print(f"protective stops: {s['stop_count']}   unlocks: {s['unlock_count']}")
    c = s["closest_approach"]
    if c is not None:
        margin = c["separation_m"] - c["s_p_m"]
        print(f"closest approach against S_p: {c['separation_m']:.2f} m vs S_p {c['s_p_m']:.2f} m "
              f"({'+' if margin >= 0 else ''}{margin:.2f} m) at {c['t']:.3f} s, mode {c['mode']}")
    lat = s["latency_ms"]
    if lat is not None:
        print(f"frame latency (last byte -> commands handed over): p50 {lat['p50']:.2f} ms  p99 {lat['p99']:.2f} ms"
              f"  max {lat['max']:.2f} ms over {lat['frames']} frames (percentiles within "
              f"{100 * lat['relative_error']:.1f} %)")
    if "replay" in s:
        r = s["replay"]
        verdict = "every decision reproduced" if not r["differing"] else (
            f"{r['differing']} decisions differ; first at line {r['first']['line']}: logged "
            f"{r['first']['logged']!r}, replayed {r['first']['replayed']!r}")
        print(f"replay: {r['decisions']} decisions, {verdict}")
