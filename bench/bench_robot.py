"""Robot-side figures: RTDE codec speed, the emulator's stream timing, RobotLink's command latency and state age.

    .venv/bin/python bench/bench_robot.py [--series e|cb3] [--seconds S] [--commands N]

Prints figures; asserts nothing. All times are host `time.monotonic()`, shared by the processes:
- codec: packing and unpacking ur_rtde's 58-field receive recipe (what the emulator does at 500 Hz per client);
- stream: gaps between data packages as a pure-Python subscriber receives them (nominal 2 ms / 8 ms);
- link commands: `RobotLink` call in this process -> the command's arrival at the emulator (its log), for the
  slider (IO interface), stopJ and watchdog kicks (control interface);
- link state age: a snapshot's controller period logged by the emulator -> the same period readable in this process;
- caller cost: what `state()` and a command call cost the caller.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hil.robot import rtde
from hil.robot.emulator.config import EmulatorConfig
from hil.robot.emulator.controller import Controller
from hil.robot.emulator.log import read_events
from hil.robot.emulator.process import EmulatorProcess
from hil.robot.link import RobotLink
from hil.robot.subscriber import RtdeSubscriber

RECEIVE_RECIPE = (
    "timestamp target_q target_qd target_qdd target_current target_moment actual_q actual_qd actual_current "
    "joint_control_output actual_TCP_pose actual_TCP_speed actual_TCP_force target_TCP_pose target_TCP_speed "
    "actual_digital_input_bits joint_temperatures actual_execution_time robot_mode joint_mode safety_mode "
    "actual_tool_accelerometer speed_scaling target_speed_fraction actual_momentum actual_main_voltage "
    "actual_robot_voltage actual_robot_current actual_joint_voltage actual_digital_output_bits runtime_state "
    "standard_analog_input0 standard_analog_input1 standard_analog_output0 standard_analog_output1 "
    "robot_status_bits safety_status_bits ft_raw_wrench payload payload_cog payload_inertia").split() + [
    f"output_int_register_{i}" for i in (2, *range(12, 20))] + [f"output_double_register_{i}" for i in range(12, 20)]


def pct(values: list[float] | np.ndarray, unit: float = 1e3, label: str = "ms") -> str:
    a = np.asarray(values, dtype=float) * unit
    if a.size == 0:
        return "no samples"
    return (f"p50 {np.percentile(a, 50):8.3f}  p99 {np.percentile(a, 99):8.3f}  max {a.max():8.3f} {label}"
            f"  (n={a.size})")


def codec() -> None:
    types = tuple(rtde.output_type(n) for n in RECEIVE_RECIPE)
    recipe = rtde.Recipe(1, tuple(RECEIVE_RECIPE), types)           # type: ignore[arg-type]
    values = Controller(EmulatorConfig())._values()
    n = 20000
    start = time.perf_counter()
    for _ in range(n):
        package = rtde.encode_data(recipe, values)
    encode_s = (time.perf_counter() - start) / n
    reader = rtde.PackageReader()
    stream = package * 1000
    start = time.perf_counter()
    for _ in range(n // 1000):
        for _, payload in reader.feed(stream):
            rtde.decode_data(payload, {1: recipe})
    decode_s = (time.perf_counter() - start) / n
    print(f"codec: {len(RECEIVE_RECIPE)}-field recipe, {len(package)} bytes: encode {encode_s * 1e6:.1f} us, "
          f"split+decode {decode_s * 1e6:.1f} us per package ({len(package) / decode_s / 1e6:.1f} MB/s)")


def stream(host: str, seconds: float, period_s: float) -> None:
    gaps: list[float] = []
    with RtdeSubscriber(host) as sub:
        sub.wait_for_sample(5.0)
        last = sub.latest()
        end = time.monotonic() + seconds
        stamps = []
        while time.monotonic() < end:
            sample = sub.latest()
            if sample is not last and sample is not None:
                gaps.append(sample.received_at - last.received_at)
                stamps.append(sample.timestamp)
                last = sample
            time.sleep(period_s / 8)
        received = sub.samples_received
    expected = seconds / period_s
    print(f"stream: nominal {period_s * 1e3:.0f} ms; newest-sample gaps {pct(gaps)}; "
          f"{received} packages in {seconds:.0f} s (~{expected:.0f} expected)")


def link_figures(emulator: EmulatorProcess, series: str, n: int) -> None:
    log = emulator.log_path
    assert log is not None
    with RobotLink(emulator.host, series=series, remote_control_check=False) as link:
        link.wait_for_state(30.0)
        deadline = time.monotonic() + 20.0
        while not (link.state() and link.state().program_running) and time.monotonic() < deadline:
            time.sleep(0.01)
        call_costs, state_costs = [], []
        for i in range(n):
            start = time.perf_counter()
            link.set_speed_fraction(0.5 + 0.4 * (i % 2))
            call_costs.append(time.perf_counter() - start)
            time.sleep(0.02)
            link.stop(4.0)
            time.sleep(0.02)
            link.kick_watchdog()
            time.sleep(0.02)
            start = time.perf_counter()
            link.state()
            state_costs.append(time.perf_counter() - start)
        time.sleep(0.5)
        events = [e for e in link.events() if e.kind == "command"]
        arrivals = {name: [e["t"] for e in read_events(log, "command", name=name)]
                    for name in ("speed_slider", "stopJ", "clear")}
        for label, ours, theirs in (("slider (IO)", "set_speed_fraction", "speed_slider"),
                                    ("stopJ (control)", "stop", "stopJ"), ("kick (control)", "kick_watchdog", "clear")):
            latencies = []
            for e in events:
                if e.detail["name"] != ours or not e.detail.get("ok") or e.detail.get("t_sent") is None:
                    continue
                after = [t for t in arrivals[theirs] if e.detail["t_sent"] <= t <= e.detail["t_done"] + 0.05]
                if after:
                    latencies.append(after[0] - e.detail["t_enqueued"])
            print(f"link command {label:16s} call -> arrival at the emulator: {pct(latencies)}")
        print(f"caller cost: set_speed_fraction {pct(call_costs, 1e6, 'us')}")
        print(f"caller cost: state()            {pct(state_costs, 1e6, 'us')}")
        ages, seen = [], {}
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            s = link.state()
            if s is not None and s.timestamp not in seen:
                seen[s.timestamp] = time.monotonic()
            time.sleep(0.0005)
        logged = {round(e["timestamp"], 6): e["t"] for e in read_events(log, "state")}
        for stamp, seen_at in seen.items():
            if round(stamp, 6) in logged:
                ages.append(seen_at - logged[round(stamp, 6)])
        print(f"link state age: emulator period -> readable here: {pct(ages)}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--series", choices=("e", "cb3"), default="e")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--commands", type=int, default=100)
    args = parser.parse_args()
    codec()
    with tempfile.TemporaryDirectory() as tmp:
        with EmulatorProcess(series=args.series, log_path=Path(tmp) / "ur.jsonl") as emulator:
            stream(emulator.host, args.seconds, 0.002 if args.series == "e" else 0.008)
            link_figures(emulator, args.series, args.commands)
    return 0


if __name__ == "__main__":
    sys.exit(main())
