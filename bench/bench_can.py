"""Safety channel on CAN: figures, printed (never asserted).

1. lost SRDO stream -> Safeguard Stop at the UR emulator (the module in the emulator's process, `--can`),
2. demand -> module output latency (host `demand(STOP)` to the module's output lines low, in one process),
3. bus load at the default refresh time.
Run: `.venv/bin/python bench/bench_can.py` (prints the machine's load average beside the figures).
"""

from __future__ import annotations

import os
import statistics
import time

from hil.can.emulator.network import CanNetwork
from hil.can.host import SafetyChannel, open_bus
from hil.can.params import ChannelParams
from hil.can.resource import CanResource
from hil.can.srdo import State
from hil.robot.emulator.process import EmulatorProcess
from hil.robot.modes import SafetyMode

RES = CanResource("slcan", "emulated", sleep_after_open_s=0.0)


def pct(values: list[float]) -> str:
    v = sorted(values)
    p99 = v[min(len(v) - 1, int(round(0.99 * (len(v) - 1))))]
    return f"p50 {statistics.median(v):.1f} ms  p99 {p99:.1f} ms  max {v[-1]:.1f} ms  (n={len(v)})"


def demand_latency(n: int = 60) -> list[float]:
    lows: list[float] = []
    world = CanNetwork(RES.params, on_outputs=lambda o, t: lows.append(t) if int(o) == 0 else None)
    ch = SafetyChannel(open_bus(RES, world.channel), RES)
    ch.bring_up(5.0)
    out = []
    for _ in range(n):
        if world.module.latched:                  # a trip (the machine starved a thread): reset and go on
            ch.request_reset()
            end = time.monotonic() + 2.0
            while not ch.reset_done() and time.monotonic() < end:
                time.sleep(0.005)
        ch.demand(State.RUN)
        time.sleep(0.06)
        if world.module.outputs != 0xF:
            continue
        lows.clear()
        t0 = time.monotonic()
        ch.demand(State.STOP)
        while not lows and time.monotonic() - t0 < 1.0:
            time.sleep(0.0005)
        if lows:
            out.append((lows[0] - t0) * 1000)
        time.sleep(0.03)
    time.sleep(1.0)
    load = world.bus.load()
    trips = [e.detail for e in world.module.faults() if not e.detail.startswith("BOOT")]
    ch.close()
    world.close()
    return out, load, trips


def loss_to_safeguard(n: int = 10) -> tuple[list[float], list[float]]:
    """(injection -> input lines low, injection -> SAFEGUARD_STOP), from the emulator's own clock stamps."""
    lines, stops = [], []
    for _ in range(n):
        with EmulatorProcess(can=True) as emu:
            ch = SafetyChannel(open_bus(RES, emu.can_channel), RES)
            ch.bring_up(5.0)
            ch.demand(State.RUN)
            time.sleep(0.3)
            t0 = emu.can_fault("loss").t
            end = time.monotonic() + 2.0
            while emu.state()["safety_mode"] != SafetyMode.SAFEGUARD_STOP and time.monotonic() < end:
                time.sleep(0.005)
            s = emu.safety_state()
            if s["safeguard_low_at"] is not None and s["safeguard_stopped_at"] is not None:
                lines.append((s["safeguard_low_at"] - t0) * 1000)
                stops.append((s["safeguard_stopped_at"] - t0) * 1000)
            ch.close()
    return lines, stops


def main() -> None:
    p = ChannelParams()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; refresh {p.refresh_ms} ms, "
          f"SCT {p.sct_ms} ms, SRVT {p.srvt_ms} ms, response {p.response_ms} ms, {p.bitrate // 1000} kbit/s")
    lat, load, trips = demand_latency()
    print(f"demand(STOP) -> module outputs low: {pct(lat)}  (includes the {p.response_ms} ms response time)")
    print(f"module trips with the host healthy (the machine starved a thread past SRVT/SCT): {len(trips)}"
          + (f", first: {trips[0]}" if trips else ""))
    print(f"bus load at the defaults (host + module SRDOs, heartbeat): {load * 100:.2f} %")
    lines, stops = loss_to_safeguard()
    print(f"lost SRDO stream -> safeguard input lines low: {pct(lines)}  "
          f"(SCT + response = {p.stop_deadline_s * 1000:.0f} ms after the last valid pair, <= one refresh before the loss)")
    print(f"lost SRDO stream -> SAFEGUARD_STOP in the UR emulator: {pct(stops)}  (+ up to one controller period)")


if __name__ == "__main__":
    main()
