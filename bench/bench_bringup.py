"""Ring bring-up figures on the emulated rig: sequencer round trips, hub and discovery calls, whole-ring boots.

    .venv/bin/python bench/bench_bringup.py [--boots N] [--requests N]

Prints percentiles; asserts nothing. The sequencer emulator answers after `reply_delay_s` (1 ms, about one USB
full-speed interrupt interval) by default, so the first line includes that wait; the second measures the driver
and the emulator alone.
"""

from __future__ import annotations

import argparse
import statistics
import time
from itertools import pairwise

import numpy as np

from hil.rig import load_rig
from hil.rigs import open_rig
from hil.sequencer.driver import Sequencer
from hil.sequencer.emulator.model import SequencerEmulator
from hil.usb.hub import UsbHub


def pct(values_s: list[float], unit: float = 1e3) -> str:
    a = np.asarray(values_s) * unit
    return f"p50 {np.percentile(a, 50):7.3f}  p99 {np.percentile(a, 99):7.3f}  max {a.max():7.3f}"


def sequencer_round_trips(n: int, reply_delay_s: float) -> list[float]:
    mcu = SequencerEmulator(6, reply_delay_s=reply_delay_s)
    seq = Sequencer.open(mcu.device, vid=mcu.vid, pid=mcu.pid)
    try:
        out = []
        for _ in range(n):
            t = time.perf_counter()
            seq.status()
            out.append(time.perf_counter() - t)
        return out
    finally:
        seq.close()
        mcu.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boots", type=int, default=3)
    parser.add_argument("--requests", type=int, default=1000)
    args = parser.parse_args()

    print(f"sequencer GET_STATUS round trip, 1 ms reply delay ({args.requests}x) ms: "
          f"{pct(sequencer_round_trips(args.requests, 0.001))}")
    print(f"sequencer GET_STATUS round trip, no reply delay   ({args.requests}x) ms: "
          f"{pct(sequencer_round_trips(args.requests, 0.0))}")

    description = load_rig()
    boot_s, enum_s, banner_s, gap_s = [], [], [], []
    for _ in range(args.boots):
        with open_rig(description) as rig:
            report = rig.boot()
            assert report.ok, [s.line() for s in report.slots if not s.ok]
            boot_s.append(report.boot_s)
            for s in report.slots:
                enum_s.append(s.enumerated_t - s.powered_t)
                if s.banner_t is not None:              # None: the banner went by before the port opened
                    banner_s.append(s.banner_t - s.enumerated_t)
            gap_s += [b.powered_t - a.ready_t for a, b in pairwise(report.slots)]
            hub = UsbHub.find(description.board.hub.id.vid, description.board.hub.id.pid,
                              backend=rig.devices.usb_backend)
            calls = []
            for _ in range(200):
                t = time.perf_counter()
                hub.port_status(3)
                calls.append(time.perf_counter() - t)
            finds = []
            for _ in range(200):
                t = time.perf_counter()
                rig.discover()
                finds.append(time.perf_counter() - t)
    e = description.emulation
    print(f"emulated ring boot, 6 slots ({args.boots}x) s: mean {statistics.mean(boot_s):.3f}  "
          f"min {min(boot_s):.3f}  max {max(boot_s):.3f}")
    print(f"  power-on -> CP2105 seen (emulated {e.enumeration_delay_s:g} s) ms: {pct(enum_s)}")
    print(f"  CP2105 seen -> banner read (emulated {e.boot_delay_s:g} s) ms: {pct(banner_s)}")
    print(f"  version answered -> next power-on (dwell {description.timing.dwell_s:g} s) ms: {pct(gap_s)}")
    print(f"hub GetPortStatus over the emulated pyusb backend us: {pct(calls, 1e6)}")
    print(f"discovery of all slots from the emulated port provider us: {pct(finds, 1e6)}")


if __name__ == "__main__":
    main()
