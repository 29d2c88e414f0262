"""Stop-path latency: from the last byte of the frame that showed the intrusion to the stop's arrival at the robot.

Three logs on the host's one monotonic clock give it without touching the path: the decision log names the frame
that made each stop (its slot, frame number and host arrival time), the radar emulator's frame log says
when that frame's last byte left the module (`last_byte_s`), and the UR emulator's log when the stop arrived: on
RTDE the next `triggerProtectiveStop` after a protective stop, the next slider write of 0 after a stop by speed
scaling; on CAN the first Safeguard Stop input line going low after STOP was demanded (the safety I/O module's
output at the controller: SRDO, module and its response time included). Each before the next stop decision: a stop
that was not sent (the arm still, its program already stopped) has no arrival and no latency. A stop on both
channels gives one sample on each. The emulator stamps a frame's last byte just after writing it,
and on a busy machine that stamp can come a millisecond after the host's reader already had the byte: the last
byte's time is then the earlier of the two stamps (the byte cannot arrive before it was sent), so the figure never
flatters the path. Only stops decided on a frame count (a stop for a fault is judged against its deadline instead). The path's own figure (frame arrival -> commands handed to the link) is a
part of this one; the difference is the port, the link's child process and RTDE.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.scenarios import logs

#: A frame log record is the decision's frame when it has its slot and number and left this close to its arrival
#: (numbers repeat only after a sensor restart, many seconds apart; a busy host can be late reading a frame).
MATCH_S = 1.0
PROTECTIVE, SLIDER, SAFEGUARD = "protective stop", "slider to 0", "safeguard stop"
#: The channel each kind of stop travels on.
CHANNEL = {PROTECTIVE: "rtde", SLIDER: "rtde", SAFEGUARD: "can"}


@dataclass(frozen=True)
class StopLatency:
    slot: int
    frame_number: int
    last_byte_t: float           # the frame's last byte written (monotonic s; see the module docstring)
    decided_t: float             # the path's decision
    arrived_t: float             # triggerProtectiveStop, the slider's 0, or the Safeguard Stop input low
    kind: str = PROTECTIVE       # PROTECTIVE, SLIDER or SAFEGUARD

    @property
    def latency_s(self) -> float:
        return self.arrived_t - self.last_byte_t

    @property
    def channel(self) -> str:
        return CHANNEL[self.kind]


def stop_latencies(decision_log: str | Path, frame_log: str | Path, ur_log: str | Path, t0: float,
                   t1: float) -> list[StopLatency]:
    """Every frame-decided stop in [t0, t1] (protective, the slider to 0, STOP on CAN) matched to its frame's last
    byte and its arrival."""
    stops = [(r, kind) for r in logs.iter_window(decision_log, "t", t0, t1)   # one record at a time: keep the stops
             if r.get("kind") == "decision" and r["event"] == "frame" for kind in _stop_kinds(r["commands"])]
    if not stops:
        return []
    frames = logs.frame_records(frame_log, t0 - 2.0, t1)
    arrivals = {PROTECTIVE: sorted(float(e["t"]) for e in logs.ur_events(ur_log, t0, t1 + 2.0, "command",
                                                                          name="triggerProtectiveStop")),
                SLIDER: sorted(float(e["t"]) for e in logs.ur_events(ur_log, t0, t1 + 2.0, "command",
                                                                      name="speed_slider")
                               if float(e.get("args", {}).get("fraction", 1.0)) <= 0.0),
                SAFEGUARD: sorted(float(e["t"]) for e in logs.ur_events(ur_log, t0, t1 + 2.0, "safety_input")
                                  if str(e.get("line", "")).startswith("safeguard") and not e.get("level", True))}
    out = []
    for i, (r, kind) in enumerate(stops):
        next_stop = next((q["t"] for q, k in stops[i + 1:] if k == kind and q["t"] > r["t"]), float("inf"))
        slot, number = int(r["inputs"]["slot"]), int(r["inputs"]["frame_number"])
        host_arrival = float(r["inputs"]["arrival_time"])
        sent = [f["last_byte_s"] for f in frames if f["slot"] == slot and f["frame_number"] == number
                and abs(f["last_byte_s"] - host_arrival) < MATCH_S]
        after = [t for t in arrivals[kind] if r["t"] <= t < next_stop]   # none: not sent (the arm was still)
        if sent and after:
            last_byte = min(min(sent, key=lambda t: abs(t - host_arrival)), host_arrival)
            out.append(StopLatency(slot, number, last_byte, float(r["t"]), after[0], kind))
    return out


def _stop_kinds(commands: list[dict]) -> list[str]:
    """The stops a decision sends: PROTECTIVE (a protective stop) or else SLIDER (the speed scaled to 0) on RTDE,
    SAFEGUARD (STOP demanded) on CAN."""
    kinds = {c["kind"] for c in commands}
    out = []
    if "protective_stop" in kinds:
        out.append(PROTECTIVE)
    elif any(c["kind"] == "set_speed_fraction" and c["value"] == 0.0 for c in commands):
        out.append(SLIDER)
    if any(c["kind"] == "demand" and c["value"] == "STOP" for c in commands):
        out.append(SAFEGUARD)
    return out


def first_arrivals(samples: list[StopLatency]) -> list[StopLatency]:
    """Per stop decision, the channel's sample that reached the robot first (the stop the arm obeyed)."""
    first: dict[tuple[int, int, float], StopLatency] = {}
    for s in samples:
        key = (s.slot, s.frame_number, s.decided_t)
        if key not in first or s.arrived_t < first[key].arrived_t:
            first[key] = s
    return sorted(first.values(), key=lambda s: s.decided_t)


def by_channel_ms(samples: list[StopLatency]) -> dict[str, dict[str, float | None]]:
    """`summary_ms` of each channel's samples: {"rtde": {...}, "can": {...}}."""
    return {channel: summary_ms([s for s in samples if s.channel == channel]) for channel in ("rtde", "can")}


def summary_ms(samples: list[StopLatency] | np.ndarray) -> dict[str, float | None]:
    """p50, p99 and max (ms) of the samples (None each when there are none), and their count."""
    values = np.array([s.latency_s for s in samples] if len(samples) and isinstance(samples[0], StopLatency)
                      else samples, float) * 1000.0
    if not len(values):
        return {"p50": None, "p99": None, "max": None, "n": 0}
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": round(float(p50), 3), "p99": round(float(p99), 3), "max": round(float(values.max()), 3),
            "n": int(len(values))}
