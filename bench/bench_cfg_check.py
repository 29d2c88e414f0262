"""Validator figures: how long `hil cfg check` takes per file, and how fast the firmware model answers CLI lines.

    .venv/bin/python bench/bench_cfg_check.py [--rounds N]

Prints percentiles; asserts nothing. The per-line figure is what the radar emulator pays for each CLI line it
answers through the model (a real module takes milliseconds per line on its 115200-baud CLI).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hil.board import PROFILES_DIR
from hil.radar.check import check_file
from hil.radar.firmware import FirmwareModel
from hil.radar.grammar import Firmware

CORPUS = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "cfg"


def pct(values_s: list[float], unit: float = 1e3) -> str:
    a = np.asarray(values_s) * unit
    return f"p50 {np.percentile(a, 50):8.3f}  p99 {np.percentile(a, 99):8.3f}  max {a.max():8.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args()
    ring = PROFILES_DIR / "ring_ssm.cfg"
    files = [ring, *sorted(CORPUS.glob("*.cfg"))] if CORPUS.is_dir() else [ring]

    per_file = []
    for _ in range(args.rounds):
        for path in files:
            for firmware in Firmware:
                t = time.perf_counter()
                check_file(path, firmware=firmware, profile="ssm")
                per_file.append(time.perf_counter() - t)
    print(f"check_file, {len(files)} files x 2 images x {args.rounds} rounds [ms]: {pct(per_file)}")

    lines = ring.read_text().splitlines()
    per_line, per_start = [], []
    for _ in range(args.rounds * 10):
        model = FirmwareModel()
        for line in lines:
            t = time.perf_counter()
            model.execute(line)
            (per_start if line.startswith("sensorStart") else per_line).append(time.perf_counter() - t)
    print(f"FirmwareModel.execute, one CLI line [us]:        {pct(per_line, 1e6)}")
    print(f"FirmwareModel.execute, sensorStart (all rules) [us]: {pct(per_start, 1e6)}")


if __name__ == "__main__":
    main()
