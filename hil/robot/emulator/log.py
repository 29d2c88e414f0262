"""The emulator's log: one JSON object per line, each with `t` (the host's `time.monotonic()`) and `event`.

The clock is the host's monotonic clock, shared by every process on the machine, so a test can put a radar frame's
last byte (stamped in the test process) and the stop command's arrival (stamped here) on one time line.

Events (names and fields are stable; new fields may be added):

| event | fields | when |
| --- | --- | --- |
| `listening` | host, series, ports {rtde, dashboard, script, secondary}, frequency_hz | servers are up |
| `connect` / `disconnect` | source (rtde, dashboard, script), peer, connection | a client came or went |
| `protocol_error` | source, connection, message | a malformed package or line; that connection is closed |
| `command` | source (rtde, dashboard), name, args; RTDE: timestamp (controller time it was applied at) | every |
|  |  | command received, stamped at arrival |
| `state` | timestamp, q, qd, tcp, tcp_speed, safety_mode, robot_mode, runtime_state, | the arm, every |
|  | speed_fraction, speed_scaling | `decimation` periods |
| `program` | action (started, stopped, refused), kind, reason | a program started or ended |
| `safety` | safety_mode, robot_mode | a safety or robot mode change |
| `fault` | name, args | a fault injected (`inject`), or `clear` |
| `operation` | name (set_q, release_emergency_stop), args | a control-channel operation that changed the arm |
| `text` | source, level, text | a text message a client sent |
| `error` | where, message | an internal fault the emulator survived (a bug: please report) |

A `state` line's `t` is when it was written, which on a busy host can be after a later command's arrival: order
states and commands by `timestamp`, the controller's own clock.

`command` names: for an RTDE package that writes the command register of ur_rtde's control script, the client call
(speedJ, stopJ, triggerProtectiveStop, setWatchdog, stopScript, ...; `clear` for id 0, which is also what
kickWatchdog sends); for other RTDE inputs the field written (speed_slider, standard_digital_output,
configurable_digital_output, tool_digital_output, standard_analog_output, input_registers); for the dashboard the
command as sent (e.g. "unlock protective stop").
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hil.logfiles import UNLIMITED, LogLimits, RotatingFile, log_parts


class EventLog:
    """Appends events to a JSON-lines file (or nowhere); safe to call from any thread. Every event is on disk at
    once except `state` lines, which are flushed at least every `STATE_FLUSH_S` (they come at the controller rate)."""

    STATE_FLUSH_S = 0.02

    def __init__(self, path: str | Path | None, limits: LogLimits = UNLIMITED) -> None:
        self._file: RotatingFile | None = RotatingFile(path, limits) if path else None
        self._lock = threading.Lock()
        self._flushed_at = 0.0

    @property
    def enabled(self) -> bool:
        return self._file is not None

    def write(self, event: str, t: float | None = None, **fields: Any) -> None:
        if self._file is None:
            return
        now = time.monotonic()
        line = json.dumps({"t": now if t is None else t, "event": event, **fields},
                          separators=(",", ":"), default=_plain)
        with self._lock:
            if self._file is not None:
                self._file.write(line + "\n")
                if event != "state" or now - self._flushed_at >= self.STATE_FLUSH_S:
                    self._file.flush()
                    self._flushed_at = now

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    raise TypeError(f"cannot log {type(value).__name__}")


def read_events(path: str | Path, event: str | None = None, **match: Any) -> list[dict[str, Any]]:
    """The log's events, its rotated parts' first (optionally one kind, and fields equal to `match`); an unfinished
    last line is skipped."""
    out = []
    for line in _lines(path):
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue
        if event is not None and item.get("event") != event:
            continue
        if all(item.get(k) == v for k, v in match.items()):
            out.append(item)
    return out


def _lines(path: str | Path) -> Iterator[str]:
    for part in log_parts(path):
        try:
            with open(part, encoding="utf-8") as f:
                yield from f
        except FileNotFoundError:               # rotated away meanwhile
            continue
