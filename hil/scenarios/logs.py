"""Windows of a run's three logs, read back for judging: the UR emulator's events, the radar frame log, decisions.

All three are JSON lines stamped with the host's monotonic clock, so one time window cuts all three: the UR
emulator's `t` (a command's arrival, an arm state), the radar emulator's `last_byte_s` (a frame's last byte written)
and the decision log's `t`. The files can be long (a world runs many scenarios) and are still being written, so a
window is found by reading each line's time with a regular expression and parsing only the lines inside it; an
unfinished last line is skipped. Formats: `hil.robot.emulator.log`, `hil.radar.emulator.framelog`,
`hil.safety.decisions`.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.errors import HilError
from hil.logfiles import log_parts

_NUMBER = r"(-?[0-9.]+(?:[eE][-+]?[0-9]+)?)"


def read_window(path: str | Path, key: str, t0: float, t1: float) -> list[dict[str, Any]]:
    """The JSON-lines records of `path` whose number `key` lies in [t0, t1], in file order."""
    return list(iter_window(path, key, t0, t1))


def iter_window(path: str | Path, key: str, t0: float, t1: float) -> Iterator[dict[str, Any]]:
    """`read_window` one record at a time (constant memory), over the log's rotated parts first
    (`hil.logfiles.log_parts`); a part whose records all lie before `t0` is skipped after reading its last line."""
    pattern = re.compile(rf'"{re.escape(key)}"\s*:\s*{_NUMBER}')
    parts = log_parts(path)
    for i, part in enumerate(parts):
        if i < len(parts) - 1 and (last := _last_value(part, pattern)) is not None and last < t0:
            continue                           # a rotated part, wholly before the window
        try:
            with open(part, encoding="utf-8") as f:
                for line in f:
                    m = pattern.search(line)
                    if m is None or not t0 <= float(m.group(1)) <= t1:
                        continue
                    try:
                        yield json.loads(line)
                    except json.JSONDecodeError:
                        continue               # the line being written
        except FileNotFoundError:              # rotated away meanwhile
            continue


def _last_value(path: Path, pattern: re.Pattern[str], tail_bytes: int = 1 << 16) -> float | None:
    """The number `pattern` finds last in the file's last `tail_bytes` (None: none there, or no file)."""
    try:
        with open(path, "rb") as f:
            f.seek(max(0, f.seek(0, 2) - tail_bytes))
            tail = f.read().decode("utf-8", errors="replace")
    except FileNotFoundError:
        return None
    found = pattern.findall(tail)
    return float(found[-1]) if found else None


@dataclass(frozen=True)
class ArmStates:
    """The arm as the UR emulator logged it: one row per logged controller period."""

    t: np.ndarray             # (N,) host monotonic s
    timestamp: np.ndarray     # (N,) controller time s (exact period steps)
    q: np.ndarray             # (N, 6)
    safety_mode: np.ndarray   # (N,) int
    speed_fraction: np.ndarray
    qd: np.ndarray | None = None   # (N, 6) when the log has it

    def __len__(self) -> int:
        return len(self.t)


def arm_states(ur_log: str | Path, t0: float, t1: float) -> ArmStates:
    rows = [e for e in read_window(ur_log, "t", t0, t1) if e.get("event") == "state"]
    if not rows:
        return ArmStates(np.empty(0), np.empty(0), np.empty((0, 6)), np.empty(0, int), np.empty(0), np.empty((0, 6)))
    qd = np.array([r.get("qd", [0.0] * 6) for r in rows], float)
    return ArmStates(np.array([r["t"] for r in rows]), np.array([r["timestamp"] for r in rows]),
                     np.array([r["q"] for r in rows], float), np.array([r["safety_mode"] for r in rows], int),
                     np.array([r["speed_fraction"] for r in rows], float), qd)


def ur_events(ur_log: str | Path, t0: float, t1: float, event: str | None = None,
              **match: Any) -> list[dict[str, Any]]:
    """UR emulator events in the window (one kind, with fields equal to `match`), state lines left out."""
    out = []
    for e in read_window(ur_log, "t", t0, t1):
        if e.get("event") == "state" or (event is not None and e.get("event") != event):
            continue
        if all(e.get(k) == v for k, v in match.items()):
            out.append(e)
    return out


#: What `stop_arrivals` calls a Safeguard Stop input line going low (the CAN channel's stop at the controller).
SAFEGUARD_STOP = "safeguard stop"


def stop_arrivals(ur_log: str | Path, t0: float, t1: float) -> list[tuple[float, str]]:
    """(time, what) of every stop the controller received in the window, oldest first: the UR emulator's events
    after which the arm brakes by itself (the protective stop the path commands, any program stop: the RTDE
    watchdog, stopScript, the dashboard's stop; the Safeguard Stop input's first channel going low: either channel
    stops the arm, so its twin following is the same stop)."""
    out = []
    low: set[str] = set()                  # the Safeguard Stop channels low (both high before the window)
    for e in ur_events(ur_log, t0, t1):
        if e.get("event") == "command" and e.get("name") == "triggerProtectiveStop":
            out.append((float(e["t"]), "protective stop"))
        elif e.get("event") == "program" and e.get("action") == "stopped":
            out.append((float(e["t"]), f"program stopped ({e.get('reason', '?')})"))
        elif e.get("event") == "safety_input" and str(line := e.get("line", "")).startswith("safeguard"):
            if e.get("level", True):
                low.discard(line)
                continue
            if not low:
                out.append((float(e["t"]), SAFEGUARD_STOP))
            low.add(line)
    return sorted(out)


def decisions(decision_log: str | Path, t0: float, t1: float) -> list[dict[str, Any]]:
    """Decision records (`kind` decision) with `t` in the window."""
    return [r for r in read_window(decision_log, "t", t0, t1) if r.get("kind") == "decision"]


def wait_for_decisions(decision_log: str | Path, after: float, timeout_s: float = 5.0) -> None:
    """Wait until the log holds a decision made after `after` (its writer thread is behind the path)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if decisions(decision_log, after, float("inf")):
            return
        time.sleep(0.05)
    raise HilError(f"no decision after t={after:.3f} in the log within {timeout_s:.0f} s", where=str(decision_log))


def frame_records(frame_log: str | Path, t0: float, t1: float) -> list[dict[str, Any]]:
    """Radar frame log records whose last byte left in the window."""
    return read_window(frame_log, "last_byte_s", t0, t1)
