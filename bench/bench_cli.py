"""Benchmark: how fast every `hil` and `pcb-tools` command answers, beside the interpreter's own start.

Each command line runs as a fresh process, as a user types it, `--repeat` times; prints the median and the slowest
run in seconds, with their targets (`hil --help` <= 0.2 s, `hil cfg check FILE` <= 0.4 s) and the
machine's load. Every command imports only what it runs (`hil.cli.COMMANDS`), so `--help` of a group costs its
own modules and nothing else.

    .venv/bin/python bench/bench_cli.py [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
RING_CFG = Path(__file__).resolve().parents[1] / "hil" / "radar" / "profiles" / "ring_ssm.cfg"
TARGETS_S = {"hil --help": 0.2, "hil cfg check ring_ssm.cfg": 0.4}


def command_lines() -> dict[str, list[str]]:
    hil, pcb = str(BIN / "hil"), str(BIN / "pcb-tools")
    lines = {"python -c pass": [sys.executable, "-c", "pass"],
             "hil --help": [hil, "--help"],
             "hil cfg check ring_ssm.cfg": [hil, "cfg", "check", str(RING_CFG)]}
    for sub in ("cfg check", "capture record", "capture decode", "emulate radar", "emulate ur", "rig boot",
                "safety config", "safety log", "demo"):
        lines[f"hil {sub} --help"] = [hil, *sub.split(), "--help"]
    lines["hil demo --list"] = [hil, "demo", "--list"]
    lines["pcb-tools --help"] = [pcb, "--help"]
    lines["pcb-tools check"] = [pcb, "check"]
    return lines


def timed(argv: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="runs per command line (default 7)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}; median and slowest of {args.repeat} runs")
    missed = 0
    for name, argv in command_lines().items():
        runs = [timed(argv) for _ in range(args.repeat)]
        median = statistics.median(runs)
        target = TARGETS_S.get(name)
        verdict = "" if target is None else f"  target {target:.1f} s: {'met' if median <= target else 'NOT met'}"
        missed += target is not None and median > target
        print(f"{name:<34} {median:6.3f} s  (max {max(runs):.3f} s){verdict}")
    return 0 if not missed else 1


if __name__ == "__main__":
    raise SystemExit(main())
