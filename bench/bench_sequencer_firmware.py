"""Sequencer firmware figures: flash and RAM, enumeration, simulated MHz, USB round trips beside the model's, and
`hil rig boot` with each sequencer.

    .venv/bin/python bench/bench_sequencer_firmware.py [--requests N] [--boots N]

Prints figures; asserts nothing. Needs `make firmware`.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import time

import numpy as np

from hil.board import load_board
from hil.rig import DEFAULT_RIG, RIGS_DIR, load_rig
from hil.rigs import open_rig
from hil.sequencer.driver import Sequencer
from hil.sequencer.emulator import simavr as firmware
from hil.sequencer.emulator.model import SequencerEmulator


def pct(values_s: list[float], unit: float = 1e3) -> str:
    a = np.asarray(values_s) * unit
    return f"p50 {np.percentile(a, 50):7.3f}  p99 {np.percentile(a, 99):7.3f}  max {a.max():7.3f}"


def sizes() -> None:
    out = subprocess.run(["avr-size", "--format=avr", "--mcu=atmega32u4", str(firmware.ELF)], capture_output=True,
                         text=True, check=True).stdout
    for line in out.splitlines():
        if line.startswith(("Program", "Data", "EEPROM")):
            print(f"  {line.strip()}")
    print("  (of 32768 B flash, 4096 of them the factory DFU bootloader's; 2560 B SRAM; 1024 B EEPROM)")


def round_trips(factory, n: int) -> list[float]:
    seq_id = load_board().sequencer.id
    seq = Sequencer.open(factory, vid=seq_id.vid, pid=seq_id.pid)
    seq.status()
    out = []
    for _ in range(n):
        t = time.perf_counter()
        seq.status()
        out.append(time.perf_counter() - t)
    seq.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=300)
    ap.add_argument("--boots", type=int, default=2)
    args = ap.parse_args()
    if reason := firmware.unavailable():
        raise SystemExit(reason)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("firmware size (avr-size):")
    sizes()

    starts, enums, walls = [], [], []
    for _ in range(5):
        t = time.perf_counter()
        with firmware.FirmwareSequencer(speed=0) as mcu:
            starts.append(time.perf_counter() - t)
            enums.append(mcu.enumeration.cycles)
            walls.append(mcu.enumeration.wall_s)
    print(f"enumeration (USB reset to the report descriptor): {np.median(enums):.0f} cycles = "
          f"{np.median(enums) / firmware.F_CPU * 1e3:.2f} ms simulated, {np.median(walls) * 1e3:.2f} ms wall; "
          f"harness start to enumerated {np.median(starts) * 1e3:.1f} ms wall")

    with firmware.FirmwareSequencer(speed=0) as mcu:
        t, c = time.perf_counter(), mcu.cycle
        mcu.advance(2000)
        idle = firmware.sim_mhz(mcu.cycle - c, time.perf_counter() - t)
        seq = Sequencer.open(mcu.device, vid=mcu.vid, pid=mcu.pid)
        t, c = time.perf_counter(), mcu.cycle
        for _ in range(200):
            seq.status()
        busy = firmware.sim_mhz(mcu.cycle - c, time.perf_counter() - t)
        seq.close()
    print(f"simulated MHz at speed 0 (16 MHz = real time): idle, sleeping between 1 ms ticks {idle:.0f}; "
          f"answering status requests back to back {busy:.0f}")

    for speed in (1.0, 0.0):
        with firmware.FirmwareSequencer(speed=speed) as mcu:
            rt = round_trips(mcu.device, args.requests)
        print(f"round trip GET_STATUS, firmware over simulated USB, speed {speed:g} [ms]: {pct(rt)}")
    for delay in (0.001, 0.0):
        model = SequencerEmulator(6, reply_delay_s=delay)
        rt = round_trips(model.device, args.requests)
        model.close()
        print(f"round trip GET_STATUS, Python model, reply delay {delay * 1e3:g} ms [ms]: {pct(rt)}")

    for name, path in (("model", DEFAULT_RIG), ("firmware", RIGS_DIR / "emulated-firmware.toml")):
        times, opens = [], []
        for _ in range(args.boots):
            t = time.perf_counter()
            ring = open_rig(load_rig(path))
            opens.append(time.perf_counter() - t)
            try:
                t = time.perf_counter()
                report = ring.boot()
                times.append(time.perf_counter() - t)
                assert report.ok, [s.line() for s in report.slots if not s.ok]
            finally:
                ring.close()
        print(f"hil rig boot with the {name}: boot {np.median(times):.2f} s (rig open {np.median(opens) * 1e3:.0f} ms)")


if __name__ == "__main__":
    main()
