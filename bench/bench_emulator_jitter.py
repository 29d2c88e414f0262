"""Benchmark: the radar emulator's frame timing with six modules streaming, at 10 and 30 frames/s.

Six emulated modules run in a child process (`ModuleProcess`, as the safety path runs them) on the default scene;
this process configures each over its CLI with the ring's cfg at the frame rate under test and drains every data port
with the unmodified `FrameReader`, as the host does. From the emulator's frame log it prints, per rate:

- jitter: |last byte written - last byte due| (due = frame start + chirps + processing + time on the wire),
- period deviation: the spacing of consecutive frames' last bytes minus the frame period, as the host sees it (it
  includes the frames' different sizes on the wire) and net of that (the change of lateness from frame to frame),
- host arrival: the reader's arrival time of a frame's last byte minus the time the emulator wrote it (pty + reader),
- the child process's CPU use (share of one core) while six modules stream.

The child runs with the scheduling the scenario world gives the emulators (the safety config's `[realtime]
emulators`, `--realtime POLICY` for another); `--hogs N` starts N CPU-bound processes beside it.
Target: jitter p99 <= 2 ms.

    .venv/bin/python bench/bench_emulator_jitter.py [--seconds S] [--rates 10,30] [--local] [--hogs N] [--realtime P]
"""

from __future__ import annotations

import argparse
import os
import queue
import time

import numpy as np
from procstat import cpu_seconds, start_hogs

from hil.board import PROFILES_DIR
from hil.radar.console import RadarCli
from hil.radar.emulator.host import LocalModules, ModuleProcess
from hil.radar.reader import FrameReader
from hil.safety.config import load_safety_config
from hil.scenes.catalog import make_scene

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
SLOTS = range(6)


def cfg_at(rate_hz: float) -> str:
    period_ms = 1000.0 / rate_hz
    lines = []
    for line in RING_CFG.read_text().splitlines():
        lines.append(f"frameCfg 0 2 64 0 {period_ms:.3f} 1 0" if line.startswith("frameCfg") else line)
    return "\n".join(lines) + "\n"


def stats_ms(values: np.ndarray) -> str:
    a = np.abs(values) * 1e3
    p50, p99 = np.percentile(a, [50, 99])
    return f"p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  max {a.max():6.3f} ms  (n = {len(a)})"


def run_rate(rate_hz: float, seconds: float, local: bool, realtime: str) -> None:
    scene = make_scene("default")
    host = LocalModules(SLOTS, scene=scene) if local else ModuleProcess(SLOTS, scene=scene, realtime=realtime)
    clis, readers, arrivals = [], [], {s: queue.Queue() for s in SLOTS}
    try:
        for slot in SLOTS:
            host.set_power(slot, True)
        time.sleep(0.5)                                   # boot: banner after the boot delay
        cfg = cfg_at(rate_hz)
        for slot in SLOTS:
            cli_path, data_path = host.ports(slot)
            readers.append(FrameReader(data_path, frames=arrivals[slot]).start())
            clis.append(RadarCli(cli_path, timeout_s=10.0, start_timeout_s=10.0))
            clis[-1].configure(cfg, source=f"ring at {rate_hz:g} Hz")
        pid = os.getpid() if local else host.pid
        time.sleep(1.0)                                   # settle
        cpu0, wall0 = cpu_seconds(pid), time.monotonic()
        time.sleep(seconds)
        cpu = (cpu_seconds(pid) - cpu0) / (time.monotonic() - wall0)
        for cli in clis:
            cli.stop()
        time.sleep(0.3)
        jitter, period_dev, period_net, host_lag, frames, late = [], [], [], [], 0, 0
        period_s = 1.0 / rate_hz
        for slot in SLOTS:
            log = {r.frame_number: r for r in host.sent_frames(slot)}
            records = [log[k] for k in sorted(log)][2:]   # skip the first frames of the run
            last = np.array([r.last_byte_s for r in records])
            due = np.array([r.scheduled_s for r in records])
            jitter.append(last - due)
            period_dev.append(np.diff(last) - period_s * np.diff([r.frame_number for r in records]))
            period_net.append(np.diff(last - due))
            while not arrivals[slot].empty():
                f = arrivals[slot].get_nowait()
                if f.frame_number in log:
                    host_lag.append(f.arrival_time - log[f.frame_number].last_byte_s)
            frames += len(records)
            late += int(np.sum(last - due > 0.002))
        jitter_all = np.concatenate(jitter)
        load = os.getloadavg()[0]
        where = "threads here" if local else f"child process, {realtime}"
        print(f"-- six modules at {rate_hz:g} frames/s, {seconds:g} s, {where}: {frames} frames (machine load "
              f"average {load:.2f})")
        print(f"   jitter |last byte - due|       {stats_ms(jitter_all)}")
        print(f"   period deviation               {stats_ms(np.concatenate(period_dev))}")
        print(f"   ... net of frame sizes         {stats_ms(np.concatenate(period_net))}")
        print(f"   host arrival after last byte   {stats_ms(np.asarray(host_lag))}")
        print(f"   frames later than 2 ms         {late} of {frames} ({100.0 * late / max(frames, 1):.2f} %)")
        print(f"   emulator CPU                   {100.0 * cpu:5.1f} % of one core")
        p99 = float(np.percentile(np.abs(jitter_all), 99)) * 1e3
        print(f"   target p99 <= 2 ms: {'met' if p99 <= 2.0 else 'MISSED'} ({p99:.3f} ms)")
    finally:
        for r in readers:
            r.stop()
        for c in clis:
            c.close()
        host.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measured time per rate (default 20 s)")
    parser.add_argument("--rates", default="10,30", help="frame rates to measure, frames/s (default 10,30)")
    parser.add_argument("--local", action="store_true", help="run the modules as threads in this process")
    parser.add_argument("--hogs", type=int, default=0, help="CPU-bound processes beside the emulator (default 0)")
    parser.add_argument("--realtime", default=load_safety_config().realtime.emulators,
                        help="the child's scheduling (default: the safety config's, %(default)s)")
    args = parser.parse_args()
    hogs = start_hogs(args.hogs)
    try:
        for rate in (float(r) for r in args.rates.split(",")):
            run_rate(rate, args.seconds, args.local, args.realtime)
    finally:
        for hog in hogs:
            hog.kill()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
