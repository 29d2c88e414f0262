"""Benchmark: the stop path end to end, from the last byte of the frame that shows an intrusion to the stop's
arrival at the UR emulator, with six radars streaming on this machine, and every frame's latency on the way.

The whole emulated world of the scenarios (`hil.scenarios.world`: the UR emulator and ur_rtde's link, six radar
modules riding the arm, booted through the sequencer, the safety path, the arm at work) and a person who steps into
slot 0's view 4.2 m out and out of reach again every 2 s (`cell_intrusions`), so each entry is an intrusion and a
stop. To get many stops in a minute or two the robot's unlock delay is shortened to 0.3 s in both the UR emulator
(`unlock_after_s`) and the path (`modes.unlock_delay_s`, with a 0.3 s clear hold; the person steps out of sight,
so the path's memory of a vanished person, `person.vanish_hold_s`, is 0.3 s too): UR's real rule is 5 s. Nothing
else differs from `hil demo`.

Prints, with the machine's load beside them:
- the stop latency p50 / p99 / max (target p99 <= 10 ms): each stop's first arrival over the stop channels
  the world runs (`--stop-channel`, default both), and its two parts (last byte -> the path's decision, decision ->
  arrival); then each channel's own: on RTDE a protective stop's or the slider's 0 (the link's child process and
  RTDE), on CAN the Safeguard Stop input going low (the sender thread, the SRDO on the emulated bus, the module and
  its 5 ms response time), side by side over the same stops;
- every frame's arrival -> commands handed (target p99 <= 5 ms), split where the time goes: the emulator's write
  -> the path reading it (the port, the scheduler, the interpreter lock), read -> decision started (frames and
  robot states ahead of it), the decision, the hand-over to the link; the path's overruns, kicks the link dropped as
  expired, watchdog stops and garbage-collector pauses in the path's process;
- T_r as the decisions stated it (median, max), and violations against ground truth;
- each process's CPU share (world = the path's process, the UR emulator, ur_rtde's child, the radar emulator, hogs).

The bench's own figures read the logs one record at a time (percentiles in `hil.quantiles` histograms, within
0.5 %); the judge's verdict on the run still reads its whole window (use `bench_soak.py` for long runs, which
judges a chunk at a time). `--hogs N` starts N CPU-bound processes at normal priority beside the world; `--no-realtime` runs every role at
normal scheduling (the safety config's `[realtime]` policies set to `normal`).

    .venv/bin/python bench/bench_stop_latency.py [--seconds S] [--hogs N] [--no-realtime] [--series e|cb3]
        [--stop-channel rtde|can|both] [--out DIR]
"""

from __future__ import annotations

import argparse
import bisect
import gc
import json
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np
from procstat import cpu_seconds, start_hogs

from hil.quantiles import Quantiles
from hil.rig import load_rig
from hil.safety.config import safety_config_from_text
from hil.scenarios import logs
from hil.scenarios.catalog import Scenario
from hil.scenarios.latency import (
    PROTECTIVE,
    SAFEGUARD,
    SLIDER,
    by_channel_ms,
    first_arrivals,
    stop_latencies,
    summary_ms,
)
from hil.scenarios.run import play
from hil.scenarios.world import World

QUICK_UNLOCK = "[modes]\nunlock_delay_s = 0.3\nclear_hold_s = 0.3\n\n[person]\nvanish_hold_s = 0.3\n"
NO_REALTIME = '\n[realtime]\npath = "normal"\nlink = "normal"\nemulators = "normal"\n'


def line(name: str, values_ms) -> str:
    if isinstance(values_ms, Quantiles):
        q = values_ms
        if not q.count:
            return f"{name:<46} no samples"
        return (f"{name:<46} p50 {q.quantile(0.5):7.2f} ms  p99 {q.quantile(0.99):7.2f} ms  max {q.max:7.2f} ms  "
                f"(n = {q.count})")
    a = np.asarray(values_ms, float)
    if not len(a):
        return f"{name:<46} no samples"
    p50, p99 = np.percentile(a, [50, 99])
    return f"{name:<46} p50 {p50:7.2f} ms  p99 {p99:7.2f} ms  max {a.max():7.2f} ms  (n = {len(a)})"


class GcPauses:
    """Garbage-collector pauses in this process (the path's), by generation."""

    def __init__(self) -> None:
        self.pauses: list[tuple[int, float]] = []
        self._started = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._started = time.perf_counter()
        else:
            self.pauses.append((info["generation"], time.perf_counter() - self._started))


@dataclass
class DecisionStats:
    """What the bench reads of the decision log, gathered in one pass over its window (constant memory: streaming
    percentiles, `hil.quantiles`, within 0.5 %)."""

    every_ms: Quantiles = field(default_factory=Quantiles)       # arrival -> commands handed
    split_ms: dict[str, Quantiles] = field(default_factory=lambda: {
        "written -> read (port, scheduler, GIL)": Quantiles(), "read -> decision started": Quantiles(),
        "decision": Quantiles(), "hand-over to the link": Quantiles()})
    t_r_ms: Quantiles = field(default_factory=Quantiles)
    overruns: int = 0


def decision_stats(rec, frames_by_key: dict) -> DecisionStats:
    """Per decision in the window: its latency and, for a frame, where the latency went (ms)."""
    out = DecisionStats()
    split = out.split_ms
    for r in logs.iter_window(rec.decision_log, "t", rec.t0, rec.t_end):
        if r.get("kind") != "decision":
            continue
        if "latency_s" in r:
            out.every_ms.add(r["latency_s"] * 1000)
        if (r["event"] in ("frame", "tick", "overrun") and "overran" in r["reason"] and r["mode"] == "STOP"
                and not r["inputs"].get("kick_only")):
            out.overruns += 1
        if isinstance(r["inputs"].get("t_r"), dict):
            out.t_r_ms.add(r["inputs"]["t_r"]["total_s"] * 1000)
        if r["event"] != "frame" or "decided_at" not in r:
            continue
        inputs = r["inputs"]
        written = frames_by_key.get((inputs["slot"], inputs["frame_number"]))
        arrival = float(inputs["arrival_time"])
        if written is not None and abs(written - arrival) < 1.0:
            split["written -> read (port, scheduler, GIL)"].add(max(0.0, arrival - written) * 1000)
        split["read -> decision started"].add((r["t"] - arrival) * 1000)
        split["decision"].add((r["decided_at"] - r["t"]) * 1000)
        split["hand-over to the link"].add((r["handed_at"] - r["decided_at"]) * 1000)
    return out


def rtde_split(samples, events) -> dict[str, list[float]]:
    """Per stop on RTDE (ms): from the decision to the link's child calling ur_rtde with its stop (the hand-over,
    the command queue, the child's wake-up), and from that call to the UR emulator logging the stop's arrival."""
    wanted = {PROTECTIVE: "protective_stop", SLIDER: "set_speed_fraction"}
    sends = {kind: sorted((e.detail["t_enqueued"], e.detail["t_sent"]) for e in events
                          if e.kind == "command" and e.detail.get("t_sent") is not None and e.detail["name"] == name
                          and (kind == PROTECTIVE or e.detail["args"] == [0.0]))
             for kind, name in wanted.items()}
    out: dict[str, list[float]] = {"decision -> the link's child sends it": [], "sent -> arrival at the UR": []}
    for s in samples:
        mine = sends.get(s.kind, [])
        i = bisect.bisect_left(mine, (s.decided_t,))     # the stop the path handed on with this decision
        if i < len(mine) and mine[i][1] <= s.arrived_t:
            out["decision -> the link's child sends it"].append((mine[i][1] - s.decided_t) * 1000)
            out["sent -> arrival at the UR"].append((s.arrived_t - mine[i][1]) * 1000)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="how long the intrusions go on (default 120 s)")
    parser.add_argument("--hogs", type=int, default=0, help="CPU-bound processes beside the world (default 0)")
    parser.add_argument("--no-realtime", action="store_true", help="every role at normal scheduling")
    parser.add_argument("--series", choices=("e", "cb3"), default=None, help="the controller (default: the rig's)")
    parser.add_argument("--stop-channel", choices=("rtde", "can", "both"), default="both",
                        help="what carries the stops (default both)")
    parser.add_argument("--out", metavar="DIR", help="keep the logs there (default: a temporary directory)")
    args = parser.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="bench_stop_latency_")
    text = QUICK_UNLOCK + (NO_REALTIME if args.no_realtime else "")
    config = safety_config_from_text(text, "bench: unlock 0.3 s" + (", no real-time" if args.no_realtime else ""))
    world = World(load_rig(), out, config=config, series=args.series, unlock_after_s=0.3,
                  stop_channel=args.stop_channel)
    scenario = Scenario("intrusions", "repeated intrusions", "cell_intrusions", args.seconds, ("NORMAL", "STOP"),
                        "a person stepping into view and out again every 2 s")
    gc_pauses = GcPauses()
    hogs: list[subprocess.Popen] = []
    started = time.monotonic()
    try:
        world.start()
        boot_s = time.monotonic() - started
        assert world.link is not None and world.emulator is not None and world.modules is not None
        pids = {"world (the path's process)": os.getpid(), "UR emulator": world.emulator.pid,
                "ur_rtde child (link)": world.link.child_pid, "radar emulator": world.modules.pid}
        hogs = start_hogs(args.hogs)
        for i, hog in enumerate(hogs):
            pids[f"hog {i + 1}"] = hog.pid
        realtime = world.realtime()
        cpu_before = {name: cpu_seconds(pid) for name, pid in pids.items()}
        gc.callbacks.append(gc_pauses)
        load_before = os.getloadavg()[0]
        t_cpu = time.monotonic()
        outcome = play(world, scenario, progress=lambda _: None)
        cpu = {name: (cpu_seconds(pid) - cpu_before[name]) / (time.monotonic() - t_cpu) for name, pid in pids.items()}
        gc.callbacks.remove(gc_pauses)
        load_after = os.getloadavg()[0]
        link_events = world.link.events()
        expired = sum(1 for e in link_events if e.kind == "command" and e.detail.get("note") == "expired")
    finally:
        for hog in hogs:
            hog.kill()
        world.close()
    rec = outcome.recording
    every_channel = stop_latencies(rec.decision_log, rec.frame_log, rec.ur_log, rec.t0, rec.t_end)
    samples = first_arrivals(every_channel)
    summary = summary_ms(samples)
    frames = {(f["slot"], f["frame_number"]): f["last_byte_s"] for f in logs.frame_records(rec.frame_log, rec.t0,
                                                                                           rec.t_end)}
    stats = decision_stats(rec, frames)          # the run's frames (not the bring-up's), one record at a time
    path_ms, overruns, t_r = stats.every_ms, stats.overruns, stats.t_r_ms
    watchdog = [s for s in logs.stop_arrivals(rec.ur_log, rec.t0, rec.t_end) if "watchdog" in s[1]]
    print(f"world up in {boot_s:.1f} s ({world.series}-series), {args.seconds:.0f} s of intrusions, {args.hogs} hogs, "
          f"load average {load_before:.2f} before / {load_after:.2f} after (1 min), {os.cpu_count()} cores")
    print("scheduling: " + ", ".join(f"{role.replace('_', ' ')} {policy}" for role, policy in realtime.items()))
    print(line(f"stop: frame's last byte -> stop at the UR (first of {args.stop_channel})",
               [s.latency_s * 1000 for s in samples]))
    print(line("  last byte -> the path's decision", [(s.decided_t - s.last_byte_t) * 1000 for s in samples]))
    print(line("  decision -> stop at the UR", [(s.arrived_t - s.decided_t) * 1000 for s in samples]))
    for channel, what in (("rtde", "link, RTDE"), ("can", "SRDO, module, Safeguard Stop input")):
        mine = [s for s in every_channel if s.channel == channel]
        if mine:
            print(line(f"  on {channel}: last byte -> stop", [s.latency_s * 1000 for s in mine]))
            print(line(f"    decision -> stop ({what})", [(s.arrived_t - s.decided_t) * 1000 for s in mine]))
            if channel == "rtde":
                for name, values in rtde_split(mine, link_events).items():
                    print(line(f"      {name}", values))
    print(line("every frame: arrival -> commands handed", path_ms))
    for name, values in stats.split_ms.items():
        print(line(f"  {name}", values))
    worst = max((p for _, p in gc_pauses.pauses), default=0.0) * 1000
    by_gen = {g: [p * 1000 for k, p in gc_pauses.pauses if k == g] for g in (0, 1, 2)}
    print(f"decisions stopping for an overrun: {overruns}; kicks dropped as expired: {expired}; "
          f"watchdog stops: {len(watchdog)}; GC pauses: {len(gc_pauses.pauses)} (longest {worst:.2f} ms)")
    print("  GC pauses by generation: " + ", ".join(
        f"{g}: {len(ms)}" + (f" (p99 {np.percentile(ms, 99):.2f} ms, longest {max(ms):.2f} ms)" if ms else "")
        for g, ms in by_gen.items()))
    if t_r.count:
        print(f"T_r as stated: median {t_r.quantile(0.5):.1f} ms, max {t_r.max:.1f} ms")
    print("CPU (share of one core): " + ", ".join(f"{name} {100 * share:.0f} %" for name, share in cpu.items()))
    emulated = sum(share for name, share in cpu.items() if name in ("UR emulator", "ur_rtde child (link)",
                                                                      "radar emulator"))
    print(f"  the emulated world (UR emulator + link child + radars): {100 * emulated:.0f} % of a core")
    v = outcome.verdict
    kinds = {k: sum(s.kind == k for s in every_channel) for k in (PROTECTIVE, SLIDER, SAFEGUARD)}
    print(f"stops decided on a frame: {summary['n']} (on RTDE {kinds[PROTECTIVE]} protective, {kinds[SLIDER]} by the "
          f"slider to 0; on CAN {kinds[SAFEGUARD]} Safeguard Stops); violations against ground truth: {len(v.violations)}; "
          f"frames per radar: {sorted(rec.frames.values())}")
    for x in v.violations[:5]:
        print(f"  violation at {x.t:.3f} s: separation {x.separation_m:.2f} m < S_p {x.s_p_m:.2f} m, arm at "
              f"{x.arm_speed_mps:.2f} m/s ({x.link})")
    every = path_ms.quantile(0.99) if path_ms.count else float("nan")
    print(f"targets: stop p99 <= 10 ms {'met' if summary['p99'] is not None and summary['p99'] <= 10 else 'NOT met'}"
          f", every-frame p99 <= 5 ms {'met' if every <= 5 else 'NOT met'}; logs in {out}")
    with open(os.path.join(out, "bench.json"), "w") as f:
        json.dump({"stop_ms": summary, "stop_ms_by_channel": by_channel_ms(every_channel),
                   "stop_channel": args.stop_channel, "every_frame_p99_ms": every, "overruns": overruns, "cpu": cpu,
                   "realtime": realtime, "violations": [x.__dict__ for x in v.violations], "hogs": args.hogs,
                   "t0": rec.t0}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
