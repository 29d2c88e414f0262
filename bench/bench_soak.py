"""Benchmark: a shift on the bench. The whole emulated world runs for `--minutes`, and every figure is printed per
window, so what grows or drifts over hours shows.

The world of `hil demo` (`hil.scenarios.world`: the UR emulator, ur_rtde's link, six radar modules riding the arm,
the safety path, both stop channels) plays chunks of `--chunk-s` seconds back to back: a person stepping into
slot 0's view and out again every 2 s (`cell_intrusions`, each entry a stop; unlock delay 0.3 s as in
`bench_stop_latency.py`), and every `--fault-every`-th chunk a fault scenario of the catalog instead (a data stall,
a garbage burst, in turn). Each chunk is judged while the next one plays, in a worker process of its own at low
priority: the analysis never runs in the path's process (its allocations would make the path's collections long)
and streams the logs one window at a time, so its memory does not grow with the run.

Printed per window of `--window-min` minutes: each process's resident memory at the window's end and its slope
over the window (MB/min, least squares of samples every `--sample-s`), the stop latency (frame's last byte ->
first stop at the UR) and every frame's arrival -> commands handed, p50/p99/max (`hil.quantiles`, within 0.5 %),
the collector's pauses in the path's process by generation (count, longest), the log bytes written, violations
against ground truth. At the end, per window, a frame's time split in two: waiting to be decided (the decoder held
it for its ambiguous tail, `hil.radar.reader.LINE_IDLE_S`, or another decision was under way) and deciding; the
slopes after `--warmup-min`, and whether every figure held (slope < 0.1
MB/min, longest pause < 2 ms, stop p99 <= 10 ms and every-frame p99 <= 5 ms in every window, no violation, the
analysis's peak memory within twice its first chunk's).

    .venv/bin/python bench/bench_soak.py [--minutes N] [--window-min M] [--chunk-s S] [--sample-s S]
        [--warmup-min W] [--fault-every K] [--out DIR]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import gc
import json
import multiprocessing
import os
import resource
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.logfiles import log_parts
from hil.quantiles import Quantiles
from hil.rig import load_rig
from hil.safety.config import SafetyConfig, safety_config_from_text
from hil.scenarios.catalog import SCENARIOS, Scenario
from hil.scenarios.world import World

QUICK_UNLOCK = "[modes]\nunlock_delay_s = 0.3\nclear_hold_s = 0.3\n\n[person]\nvanish_hold_s = 0.3\n"
FAULTS = ("data_stall", "garbage_burst")
SLOPE_LIMIT = 0.1           # MB/min
PAUSE_LIMIT_MS = 2.0
STOP_P99_MS, FRAME_P99_MS = 10.0, 5.0


def rss_mb(pid: int | None) -> float | None:
    """Resident memory of `pid` (MB), None once it is gone."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def slope_mb_per_min(samples: list[tuple[float, float]]) -> float | None:
    """Least-squares slope of (monotonic s, MB) samples, MB/min; None with fewer than 3 distinct times."""
    if len({s[0] for s in samples}) < 3:
        return None
    t = np.array([s[0] for s in samples]) / 60.0
    m = np.array([s[1] for s in samples])
    return float(np.polyfit(t - t[0], m, 1)[0])


class LogMeter:
    """Bytes written to a rotating log since the last call (a rotation is seen as a new inode)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._inode, self._size = self._stat(path)

    @staticmethod
    def _stat(path: Path) -> tuple[int | None, int]:
        try:
            st = path.stat()
            return st.st_ino, st.st_size
        except FileNotFoundError:
            return None, 0

    def take(self) -> int:
        inode, size = self._stat(self.path)
        if inode == self._inode:
            written = size - self._size
        else:                                   # rotated: the rest of the old file (now .1) and the new one
            old = next((p for p in log_parts(self.path)[::-1] if p != self.path), None)
            old_inode, old_size = self._stat(old) if old is not None else (None, 0)
            written = (old_size - self._size if old_inode == self._inode else 0) + size
        self._inode, self._size = inode, size
        return max(0, written)


class GcPauses:
    """Collector pauses in this process (the path's), by generation, for the current window; and, of the longest,
    the CPU time the collecting thread spent in it (much less than the pause: the thread was preempted meanwhile,
    the collection itself was short)."""

    def __init__(self) -> None:
        self._started = self._cpu = 0.0
        self.lock = threading.Lock()
        self.by_gen: dict[int, tuple[int, float]] = {}
        self.longest_cpu_ms: dict[int, float] = {}

    def reset(self) -> dict[int, tuple[int, float]]:
        """Start a new window; returns the last one's {generation: (count, longest ms)}."""
        with self.lock:
            last, self.by_gen = self.by_gen, {}
            self.last_cpu_ms, self.longest_cpu_ms = self.longest_cpu_ms, {}
        return last

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._started, self._cpu = time.perf_counter(), time.thread_time()
            return
        ms = (time.perf_counter() - self._started) * 1000.0
        cpu_ms = (time.thread_time() - self._cpu) * 1000.0
        g = info["generation"]
        with self.lock:
            n, worst = self.by_gen.get(g, (0, 0.0))
            self.by_gen[g] = (n + 1, max(worst, ms))
            if ms >= worst:
                self.longest_cpu_ms[g] = cpu_ms


# -- the analysis, in its own process ---------------------------------------------------------------------------

def _analysis_init() -> None:
    os.nice(10)


def analyse(rig_path: str, series: str, config: SafetyConfig, rec: dict[str, Any]) -> dict[str, Any]:
    """Judge one chunk and measure its latencies; runs in the analysis worker."""
    from hil.robot.kinematics import arm_for_series
    from hil.safety.distance import radar_figures
    from hil.scenarios import logs
    from hil.scenarios.judge import Judge
    from hil.scenarios.latency import first_arrivals, stop_latencies
    from hil.scenarios.world import InjectedFault, Recording
    from hil.scenes.catalog import make_scene

    board = load_rig(rig_path).board
    scenario: Scenario = rec["scenario"]
    recording_ = Recording(scenario, make_scene(scenario.scene, t0=rec["t0"]), rec["t0"], rec["t_end"],
                           Path(rec["decision_log"]), Path(rec["ur_log"]), Path(rec["frame_log"]),
                           [InjectedFault(f, t) for f, t in rec["faults"]], rec["frames"],
                           None if rec["can_log"] is None else Path(rec["can_log"]))
    logs.wait_for_decisions(recording_.decision_log, recording_.t_end)
    verdict = Judge(board, arm_for_series(series), config, radar_figures(board, config)).judge(recording_)
    stops = first_arrivals(stop_latencies(recording_.decision_log, recording_.frame_log, recording_.ur_log,
                                          recording_.t0, recording_.t_end))
    every, wait, decide = Quantiles(), Quantiles(), Quantiles()
    for r in logs.iter_window(recording_.decision_log, "t", recording_.t0, recording_.t_end):
        if r.get("kind") == "decision" and "latency_s" in r:
            every.add(float(r["latency_s"]) * 1000.0)
            arrival, decided = r.get("inputs", {}).get("arrival_time"), r.get("decided_at")
            if isinstance(arrival, (int, float)) and isinstance(decided, (int, float)):
                wait.add(max(0.0, r["t"] - arrival) * 1000.0)
                decide.add(max(0.0, decided - r["t"]) * 1000.0)
    return {"scenario": scenario.name, "violations": len(verdict.violations), "passed": verdict.passed,
            "problems": verdict.problems()[:3], "stops_ms": [s.latency_s * 1000.0 for s in stops],
            "every_ms": every, "wait_ms": wait, "decide_ms": decide,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


# -- the run ----------------------------------------------------------------------------------------------------

@dataclass
class Window:
    index: int
    t_start: float
    stop_ms: Quantiles = field(default_factory=Quantiles)
    every_ms: Quantiles = field(default_factory=Quantiles)
    wait_ms: Quantiles = field(default_factory=Quantiles)      # a frame's last byte -> its decision began
    decide_ms: Quantiles = field(default_factory=Quantiles)    # the decision itself
    violations: int = 0
    chunks: int = 0
    failed: list[str] = field(default_factory=list)
    log_bytes: int = 0
    gc: dict[int, tuple[int, float]] = field(default_factory=dict)
    gc_cpu_ms: dict[int, float] = field(default_factory=dict)      # the longest pause's CPU time, by generation


def fmt(v: float | None, spec: str = "6.2f") -> str:
    return "   -  " if v is None else format(v, spec)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="how long the world runs (default 60)")
    parser.add_argument("--window-min", type=float, default=10.0, help="minutes per printed window (default 10)")
    parser.add_argument("--chunk-s", type=float, default=60.0, help="seconds per played chunk (default 60)")
    parser.add_argument("--sample-s", type=float, default=60.0, help="resident memory sampled every S (default 60)")
    parser.add_argument("--warmup-min", type=float, default=10.0, help="slopes judged after this (default 10)")
    parser.add_argument("--fault-every", type=int, default=5, help="every K-th chunk a fault scenario (default 5)")
    parser.add_argument("--out", metavar="DIR", help="keep the logs there (default: a temporary directory)")
    args = parser.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_soak_"))
    rig = load_rig()
    config = safety_config_from_text(QUICK_UNLOCK, "bench: unlock 0.3 s")
    world = World(rig, out, config=config, unlock_after_s=0.3, stop_channel="both")
    intrusions = Scenario("intrusions", "repeated intrusions", "cell_intrusions", args.chunk_s, ("NORMAL", "STOP"),
                          "a person stepping into view and out again every 2 s")
    pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                                  initializer=_analysis_init)
    worker_pid = pool.submit(os.getpid).result()
    pauses = GcPauses()
    samples: dict[str, list[tuple[float, float]]] = {}
    windows: list[Window] = []
    peaks: list[float] = []
    pending: list[concurrent.futures.Future] = []
    started = time.monotonic()
    load_before = os.getloadavg()
    try:
        world.start()
        assert world.emulator is not None and world.modules is not None and world.link is not None
        boot_s = time.monotonic() - started
        meters = {p.name: LogMeter(p) for p in (world.decision_log, world.ur_log, world.frame_log)}

        def pids() -> dict[str, int | None]:
            assert world.emulator is not None and world.modules is not None and world.link is not None
            return {"path": os.getpid(), "UR emulator": world.emulator.pid, "ur_rtde child": world.link.child_pid,
                    "radar emulator": world.modules.pid, "analysis": worker_pid}

        gc.callbacks.append(pauses)
        t_begin = time.monotonic()
        end = t_begin + args.minutes * 60.0
        next_sample = t_begin
        print(f"world up in {boot_s:.1f} s; {args.minutes:g} min in windows of {args.window_min:g} min, chunks of "
              f"{args.chunk_s:g} s, memory every {args.sample_s:g} s; load {load_before[0]:.2f}, "
              f"{os.cpu_count()} cores; logs in {out}", flush=True)
        print("scheduling: " + ", ".join(f"{role.replace('_', ' ')} {policy}"
                                         for role, policy in world.realtime().items()), flush=True)
        print(f"{'win':>3} {'min':>5}  " + "  ".join(f"{n[:14]:>14} MB  /min" for n in pids()) +
              "   stop p50/p99/max ms     frame p50/p99/max ms  gc gen0/1/2 n (max ms)  logs MB  viol", flush=True)
        chunk = 0
        window = Window(0, t_begin)

        def collect(done_only: bool) -> None:
            for f in [f for f in pending if f.done() or not done_only]:
                pending.remove(f)
                result = f.result()
                i = future_window.pop(f)
                w = windows[i] if i < len(windows) else window
                w.stop_ms.extend(result["stops_ms"])
                w.every_ms.merge(result["every_ms"])
                w.wait_ms.merge(result["wait_ms"])
                w.decide_ms.merge(result["decide_ms"])
                w.violations += result["violations"]
                w.chunks += 1
                if not result["passed"]:
                    w.failed.append(f"{result['scenario']}: {'; '.join(result['problems'])}")
                peaks.append(result["peak_mb"])

        def close_window(now: float) -> None:
            nonlocal window
            window.gc = pauses.reset()
            window.gc_cpu_ms = pauses.last_cpu_ms
            window.log_bytes = sum(m.take() for m in meters.values())
            windows.append(window)
            window = Window(len(windows), now)

        while time.monotonic() < end:
            chunk += 1
            scenario = (SCENARIOS[FAULTS[(chunk // args.fault_every) % len(FAULTS)]]
                        if args.fault_every and chunk % args.fault_every == 0 else intrusions)
            rec = world.play(scenario, progress=lambda _: None)
            job = {"scenario": scenario, "t0": rec.t0, "t_end": rec.t_end, "decision_log": str(rec.decision_log),
                   "ur_log": str(rec.ur_log), "frame_log": str(rec.frame_log),
                   "faults": [(f.fault, f.t) for f in rec.faults], "frames": rec.frames,
                   "can_log": None if rec.can_log is None else str(rec.can_log)}
            future = pool.submit(analyse, str(rig.path), world.series, world.config, job)
            pending.append(future)
            future_window[future] = window.index
            collect(done_only=True)
            now = time.monotonic()
            if now >= next_sample:                 # once, however many were due while the chunk played
                for name, pid in pids().items():
                    mb = rss_mb(pid)
                    if mb is not None:
                        samples.setdefault(name, []).append((now, mb))
                next_sample = max(next_sample + args.sample_s, now)
            if now - window.t_start >= args.window_min * 60.0 or now >= end:
                collect(done_only=False)            # the window's last chunk judged (the world runs on meanwhile)
                w = window
                close_window(now)
                print_row(w, samples, pids())
        gc.callbacks.remove(pauses)
        collect(done_only=False)
    finally:
        if pauses in gc.callbacks:
            gc.callbacks.remove(pauses)
        world.close()
        pool.shutdown(cancel_futures=True)
    return summary(args, windows, samples, peaks, os.getloadavg())


future_window: dict[concurrent.futures.Future, int] = {}


def print_row(w: Window, samples: dict[str, list[tuple[float, float]]], pids: dict[str, int | None]) -> None:
    t_end = time.monotonic()
    cells = []
    for name in pids:
        mine = [s for s in samples.get(name, []) if w.t_start <= s[0] <= t_end]
        cells.append(f"{fmt(mine[-1][1] if mine else None, '14.1f')} {fmt(slope_mb_per_min(mine), '+5.2f')}")
    s, e = w.stop_ms, w.every_ms
    g = "/".join(f"{w.gc.get(k, (0, 0.0))[0]}" for k in (0, 1, 2))
    worst = max((v[1] for v in w.gc.values()), default=0.0)
    print(f"{w.index:>3} {(t_end - w.t_start) / 60:5.1f}  " + "  ".join(cells) +
          f"   {fmt(s.quantile(.5))}/{fmt(s.quantile(.99))}/{fmt(s.max if s.count else None)}"
          f"  {fmt(e.quantile(.5))}/{fmt(e.quantile(.99))}/{fmt(e.max if e.count else None)}"
          f"  {g} ({worst:.2f})  {w.log_bytes / 1e6:7.1f}  {w.violations:4d}", flush=True)


def summary(args: argparse.Namespace, windows: list[Window], samples: dict[str, list[tuple[float, float]]],
            peaks: list[float], load_after: tuple[float, float, float]) -> int:
    print("\nper window (stop and frame counts, violations, chunks not passed):")
    for w in windows:
        print(f"  window {w.index}: stop p99 {fmt(w.stop_ms.quantile(.99))} ms (n = {w.stop_ms.count}), every "
              f"frame p99 {fmt(w.every_ms.quantile(.99))} ms (n = {w.every_ms.count}), violations {w.violations}, "
              f"{w.chunks} chunks judged" + (f"; not passed: {w.failed[:2]}" if w.failed else ""))
        print(f"    a frame's time: waiting to be decided p50/p90/p99 {fmt(w.wait_ms.quantile(.5))}/"
              f"{fmt(w.wait_ms.quantile(.9))}/{fmt(w.wait_ms.quantile(.99))} ms (held for its tail, or behind another "
              f"decision), deciding {fmt(w.decide_ms.quantile(.5))}/{fmt(w.decide_ms.quantile(.9))}/"
              f"{fmt(w.decide_ms.quantile(.99))} ms")
    t0 = min((s[0][0] for s in samples.values() if s), default=0.0)
    slopes = {name: slope_mb_per_min([x for x in s if x[0] - t0 >= args.warmup_min * 60.0])
              for name, s in samples.items()}
    print(f"slopes after {args.warmup_min:g} min (MB/min): " +
          ", ".join(f"{n} {fmt(v, '+.3f')}" for n, v in slopes.items()))
    worst_pause = max((v[1] for w in windows for v in w.gc.values()), default=0.0)
    by_gen = {g: (sum(w.gc.get(g, (0, 0.0))[0] for w in windows),
                  max((w.gc.get(g, (0, 0.0))[1] for w in windows), default=0.0)) for g in (0, 1, 2)}
    print("collector pauses in the path's process: " +
          ", ".join(f"generation {g}: {n} (longest {m:.2f} ms)" for g, (n, m) in by_gen.items()))
    print("  the longest pause of each window, and the CPU time its thread spent in it: " +
          ", ".join(f"{max(w.gc.values(), key=lambda v: v[1])[1]:.2f} ms ("
                    f"{w.gc_cpu_ms.get(max(w.gc, key=lambda k: w.gc[k][1]), 0.0):.2f} ms CPU)"
                    for w in windows if w.gc))
    if peaks:
        print(f"analysis worker's peak memory: {peaks[0]:.0f} MB after the first chunk, {max(peaks):.0f} MB at the end")
    checks = {
        f"memory slopes < {SLOPE_LIMIT} MB/min after warm-up": all(v is not None and v < SLOPE_LIMIT
                                                                   for n, v in slopes.items() if n != "analysis"),
        f"longest collector pause < {PAUSE_LIMIT_MS} ms": worst_pause < PAUSE_LIMIT_MS,
        f"stop p99 <= {STOP_P99_MS} ms in every window": all((w.stop_ms.quantile(.99) or 0.0) <= STOP_P99_MS
                                                             for w in windows),
        f"every-frame p99 <= {FRAME_P99_MS} ms in every window": all((w.every_ms.quantile(.99) or 0.0) <= FRAME_P99_MS
                                                                     for w in windows),
        "0 violations": sum(w.violations for w in windows) == 0,
        "analysis peak within 2x its first chunk's": bool(peaks) and max(peaks) <= 2 * peaks[0],
    }
    for what, ok in checks.items():
        print(f"  {'held' if ok else 'NOT held'}: {what}")
    print(f"load average after: {load_after[0]:.2f} (1 min), {load_after[1]:.2f} (5 min)")
    with open(Path(args.out or tempfile.gettempdir()) / "bench_soak.json", "w") as f:
        json.dump({"slopes_mb_per_min": slopes, "checks": checks, "gc_by_generation": by_gen,
                   "windows": [{"stop_p99_ms": w.stop_ms.quantile(.99), "every_p99_ms": w.every_ms.quantile(.99),
                                "wait_p99_ms": w.wait_ms.quantile(.99), "decide_p99_ms": w.decide_ms.quantile(.99),
                                "violations": w.violations, "log_bytes": w.log_bytes} for w in windows],
                   "samples": samples}, f, indent=1)
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
