"""The decision log: one JSON line per decision, with the inputs it was made from, so a run can be replayed and plotted.

Format (one JSON object per line, UTF-8):
- line 1, the header: `{"kind": "header", "version": 1, "board": path, "arm": "UR10e", "data_baud": 921600,
  "radars": {"0": {"frame_period_s": ..., ...}, ...}, "config": {section: {key: value}}}`;
- then `{"kind": "decision", "t": s, "event": "start"|"frame"|"robot"|"rejections"|"tick"|"overrun"|"reset", "mode": "NORMAL"|
  "REDUCED"|"STOP", "speed_fraction": f, "commands": [{"kind": ..., "value": ...}], "reason": str, "inputs": {...}}`
  with, for a frame, the frame's points and side info, its wire time, the decoder's rejection count, the latest robot
  state and (when it was another) the one the frame was stitched with; for a tick, when it was due (and
  `kick_only: true` when only the watchdog kick was due: no assessment, so no persons); arrays (points,
  side info) as `{"dtype": "<f4", "shape": [n, 4], "base64": ...}`, their bytes exactly (a list of rows is read
  too); when the path wrote it, `handed_at` (when it handed the commands to the link), for a frame `decided_at`
  (when the decision was made: `t` to it is the decision, from it to `handed_at` the hand-over) and `latency_s`
  (`handed_at` minus the frame's arrival time).

`DecisionLog` writes from its own thread (the supervisor's thread only enqueues); `read_log` reads a file back,
refusing malformed lines with an `InputError` naming the file, the line and the rule; `replay` runs the recorded
events through a fresh supervisor built from the header, which reproduces the recorded decisions exactly.
"""

from __future__ import annotations

import base64
import binascii
import enum
import json
import math
import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from hil.board import load_board
from hil.errors import InputError
from hil.logfiles import UNLIMITED, LogLimits, RotatingFile, remove_log
from hil.quantiles import Quantiles
from hil.radar.frames import Frame
from hil.robot.kinematics import SERIES
from hil.safety.commands import SAFE_STATES, Command, CommandKind, Decision, Mode
from hil.safety.config import safety_config_from_dict
from hil.safety.distance import RadarFigures
from hil.safety.supervisor import Supervisor
from hil.textfile import read_text

LOG_VERSION = 1
EVENTS = ("start", "frame", "robot", "rejections", "tick", "overrun", "reset")


def log_header(supervisor: Supervisor) -> dict[str, Any]:
    """What a replay needs to rebuild `supervisor`."""
    return {
        "kind": "header", "version": LOG_VERSION, "board": str(supervisor.board.path), "arm": supervisor.arm.name,
        "data_baud": supervisor.data_baud,
        "radars": {str(s): r.figures.as_dict() for s, r in supervisor.radars.items()},
        "config": supervisor.config.as_dict(),
    }


def decision_record(decision: Decision, **extra: Any) -> dict[str, Any]:
    record = {"kind": "decision", "t": decision.t, "event": decision.event, "mode": decision.mode.value,
              "speed_fraction": decision.speed_fraction, "commands": [c.as_dict() for c in decision.commands],
              "reason": decision.reason, "inputs": decision.inputs}
    record.update(extra)
    return record


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):        # raw bytes: exact, and a hundred times cheaper than a list of rows
        data = np.ascontiguousarray(value)
        return {"dtype": data.dtype.str, "shape": list(data.shape), "base64": base64.b64encode(data.data).decode()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, enum.Enum):
        return value.value
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def dumps(record: dict[str, Any]) -> str:
    return json.dumps(record, default=_jsonable, separators=(",", ":"), allow_nan=False)


class DecisionLog:
    """A JSON-lines file written by a background thread; `write` never blocks on the disk. With `limits` it
    rotates (`hil.logfiles`), and every file of it starts with the header, so each one replays on its own."""

    def __init__(self, path: str | Path, header: dict[str, Any], limits: LogLimits = UNLIMITED) -> None:
        self.path = Path(path)
        remove_log(self.path)
        header_line = dumps(header) + "\n"
        self._file = RotatingFile(self.path, limits, mode="w", on_rotate=lambda f: f.write(header_line))
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.written = 0
        self.error: BaseException | None = None
        self._file.write(header_line)
        self._thread = threading.Thread(target=self._run, name=f"decision-log {self.path.name}", daemon=True)
        self._thread.start()

    def write(self, decision: Decision, **extra: Any) -> None:
        """Enqueue `decision` (and extra top-level fields such as `handed_at`) for the writer thread."""
        self._queue.put((decision, extra))

    def close(self) -> None:
        """Write what is queued, then close the file."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> DecisionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                break
            try:
                self._file.write(dumps(decision_record(item[0], **item[1])) + "\n")
                self.written += 1
            except (OSError, TypeError, ValueError) as err:   # the log must never take the safety path down
                self.error = err
        self._file.flush()


@dataclass(frozen=True)
class DecisionRecord:
    """One logged decision as read back."""

    line: int
    t: float
    event: str
    mode: Mode
    speed_fraction: float
    commands: tuple[Command, ...]
    reason: str
    inputs: dict[str, Any]
    extra: dict[str, Any]

    def same_decision(self, decision: Decision) -> bool:
        """Whether `decision` concluded what this record did (mode, slider, commands, reason)."""
        return (self.mode is decision.mode and self.speed_fraction == decision.speed_fraction
                and self.commands == decision.commands and self.reason == decision.reason)


@dataclass(frozen=True)
class DecisionLogContents:
    path: str
    header: dict[str, Any]
    records: tuple[DecisionRecord, ...]


def read_log(path: str | Path) -> DecisionLogContents:
    """Read a decision log; a malformed line is an `InputError` naming the file, the line and the rule."""
    return parse_log(read_text(path, "decision log"), str(path))


def parse_log(text: str, source: str) -> DecisionLogContents:
    lines = iter_lines(text, source)
    first = next(lines, None)
    if first is None:
        raise InputError("empty: a decision log starts with its header line", path=source)
    header = _header(*first, source)
    records = tuple(_record(n, obj, source) for n, obj in lines)
    return DecisionLogContents(source, header, records)


def iter_lines(text: str, source: str, first_line: int = 1) -> Iterator[tuple[int, dict[str, Any]]]:
    for n, line in enumerate(text.splitlines(), first_line):
        if not line.strip():
            continue
        try:
            obj = json.loads(line, parse_constant=_refuse_constant)
        except (json.JSONDecodeError, RecursionError, ValueError) as err:
            raise InputError(f"not a JSON line: {err}", path=source, line=n) from None
        if not isinstance(obj, dict):
            raise InputError("must be a JSON object", path=source, line=n)
        yield n, obj


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def _field(obj: dict[str, Any], key: str, kinds: type | tuple[type, ...], source: str, line: int) -> Any:
    if key not in obj:
        raise InputError(f"{key}: is required", path=source, line=line)
    value = obj[key]
    if isinstance(value, bool) and bool not in (kinds if isinstance(kinds, tuple) else (kinds,)):
        raise InputError(f"{key}: must be {_kind_names(kinds)}, got {value!r}", path=source, line=line)
    if not isinstance(value, kinds):
        raise InputError(f"{key}: must be {_kind_names(kinds)}, got {_short(value)}", path=source, line=line)
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(f"{key}: must be finite, got {value!r}", path=source, line=line)
    return value


def _kind_names(kinds: type | tuple[type, ...]) -> str:
    names = {int: "an integer", float: "a number", str: "a string", dict: "an object", list: "a list",
             bool: "true or false"}
    seq = kinds if isinstance(kinds, tuple) else (kinds,)
    return " or ".join(names.get(k, k.__name__) for k in seq if not (k is int and float in seq))


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _header(line: int, obj: dict[str, Any], source: str) -> dict[str, Any]:
    if obj.get("kind") != "header":
        raise InputError('the first line must be the header ({"kind": "header", ...})', path=source, line=line)
    version = _field(obj, "version", int, source, line)
    if version != LOG_VERSION:
        raise InputError(f"version: must be {LOG_VERSION}, got {version}", path=source, line=line)
    for key, kinds in (("board", str), ("arm", str), ("data_baud", int), ("radars", dict), ("config", dict)):
        _field(obj, key, kinds, source, line)
    if obj["arm"] not in {a.name for a in SERIES.values()}:
        raise InputError(f"arm: must be one of {sorted(a.name for a in SERIES.values())}, got {obj['arm']!r}",
                         path=source, line=line)
    for slot, fig in obj["radars"].items():
        if not slot.isdigit() or not isinstance(fig, dict):
            raise InputError(f"radars.{slot}: must map a slot number to its figures", path=source, line=line)
        for key in ("frame_period_s", "range_resolution_m", "azimuth_resolution_rad", "elevation_resolution_rad"):
            value = _field(fig, key, (int, float), f"{source}", line)
            if value <= 0:
                raise InputError(f"radars.{slot}.{key}: must be greater than 0, got {value!r}", path=source,
                                 line=line)
    return obj


def _record(line: int, obj: dict[str, Any], source: str) -> DecisionRecord:
    if obj.get("kind") != "decision":
        raise InputError(f'kind: must be "decision", got {_short(obj.get("kind"))}', path=source, line=line)
    t = float(_field(obj, "t", (int, float), source, line))
    event = _field(obj, "event", str, source, line)
    if event not in EVENTS:
        raise InputError(f"event: must be one of {', '.join(EVENTS)}, got {event!r}", path=source, line=line)
    mode_name = _field(obj, "mode", str, source, line)
    if mode_name not in Mode.__members__:
        raise InputError(f"mode: must be NORMAL, REDUCED or STOP, got {mode_name!r}", path=source, line=line)
    fraction = float(_field(obj, "speed_fraction", (int, float), source, line))
    if not 0.0 <= fraction <= 1.0:
        raise InputError(f"speed_fraction: must be in 0..1, got {fraction!r}", path=source, line=line)
    commands = []
    for c in _field(obj, "commands", list, source, line):
        if not isinstance(c, dict) or c.get("kind") not in {k.value for k in CommandKind}:
            raise InputError(f"commands: each must be {{\"kind\": one of {', '.join(k.value for k in CommandKind)}"
                             f", \"value\": number, safe state or null}}, got {_short(c)}", path=source, line=line)
        value = c.get("value")
        kind = CommandKind(c["kind"])
        if kind is CommandKind.SAFETY_DEMAND:
            if value not in SAFE_STATES:
                raise InputError(f"commands: a demand's value must be one of {', '.join(SAFE_STATES)}, got "
                                 f"{_short(value)}", path=source, line=line)
        elif value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise InputError(f"commands: value must be a number or null, got {_short(value)}", path=source,
                             line=line)
        else:
            value = None if value is None else float(value)
        commands.append(Command(kind, value))
    reason = _field(obj, "reason", str, source, line)
    inputs = _field(obj, "inputs", dict, source, line)
    extra = {k: v for k, v in obj.items()
             if k not in ("kind", "t", "event", "mode", "speed_fraction", "commands", "reason", "inputs")}
    return DecisionRecord(line, t, event, Mode(mode_name), fraction, tuple(commands), reason, inputs, extra)


# replay ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RecordedRobotState:
    """A robot state as a decision record carries it (the fields the supervisor reads)."""

    received_at: float
    q: tuple[float, ...]
    qd: tuple[float, ...]
    safety_mode: int
    speed_fraction: float
    speed_scaling: float
    timestamp: float | None = None


def supervisor_from_header(header: dict[str, Any], source: str = "<log>") -> Supervisor:
    """A fresh supervisor configured as the logged one was."""
    config = safety_config_from_dict(header["config"], f"{source}: header config")
    arm = next(a for a in SERIES.values() if a.name == header["arm"])
    radars = {int(s): RadarFigures(**{k: float(v) for k, v in f.items()}) for s, f in header["radars"].items()}
    return Supervisor(load_board(header["board"]), arm, config, radars, data_baud=header["data_baud"])


def replay(log: DecisionLogContents) -> list[tuple[DecisionRecord, Decision]]:
    """Run every recorded event through a fresh supervisor; pairs of (record, the decision the replay made)."""
    supervisor = supervisor_from_header(log.header, log.path)
    out = []
    for record in log.records:
        try:
            decision = _replay_one(supervisor, record)
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"inputs of a {record.event} decision cannot be replayed: {err}", path=log.path,
                             line=record.line) from None
        out.append((record, decision))
    return out


def _replay_one(supervisor: Supervisor, record: DecisionRecord) -> Decision:
    inputs, now = record.inputs, record.t
    if record.event == "start":
        return supervisor.start(now)
    state = _robot_state(inputs.get("robot"))
    if record.event == "robot":
        assert state is not None
        decision = supervisor.on_robot_state(state, now)
        if decision is None:
            raise ValueError("the robot state changes nothing on replay")
        return decision
    if record.event == "frame" and (sampled := _robot_state(inputs.get("robot_at_sample"))) is not None:
        supervisor.on_robot_state(sampled, now)
    if state is not None:
        supervisor.on_robot_state(state, now)
    if record.event == "frame":
        frame = Frame(
            int(inputs["frame_number"]),
            points=logged_array(inputs["points"], np.float32, 4),
            side_info=logged_array(inputs["side_info"], np.int16, 2),
            arrival_time=float(inputs["arrival_time"]),
        )
        return supervisor.on_frame(int(inputs["slot"]), frame, now, wire_s=float(inputs["wire_s"]),
                                   rejected_total=inputs["rejected_total"])
    if record.event == "rejections":
        return supervisor.on_rejections(int(inputs["slot"]), int(inputs["rejected_total"]), now)
    if record.event == "overrun":
        return supervisor.on_overrun(str(inputs["what"]), float(inputs["latency_s"]), now)
    if record.event == "reset":
        return supervisor.on_reset(now, str(inputs["source"]))
    due = inputs.get("due")
    return supervisor.on_tick(now, None if due is None else float(due))


def logged_array(value: Any, dtype: type, width: int) -> np.ndarray | None:
    """An array as the log holds it (`_jsonable`'s form, or a list of rows) as (n, width) of `dtype`; ValueError
    when it is neither."""
    if value is None:
        return None
    if isinstance(value, dict):
        try:
            raw = base64.b64decode(value["base64"], validate=True)
            array = np.frombuffer(raw, dtype=np.dtype(value["dtype"])).reshape(value["shape"])
        except (KeyError, TypeError, binascii.Error) as err:
            raise ValueError(f"not a logged array: {err}") from None
        return array.astype(dtype).reshape(-1, width)
    return np.asarray(value, dtype=dtype).reshape(-1, width)


def _robot_state(data: dict[str, Any] | None) -> RecordedRobotState | None:
    if data is None:
        return None
    return RecordedRobotState(
        received_at=float(data["received_at"]), q=tuple(map(float, data["q"])), qd=tuple(map(float, data["qd"])),
        safety_mode=int(data["safety_mode"]), speed_fraction=float(data["speed_fraction"]),
        speed_scaling=float(data["speed_scaling"]), timestamp=data.get("timestamp"))


# plotting and summaries ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Timeline:
    """A log as arrays for plots and reports, one entry per decision (times relative to the first decision)."""

    t: np.ndarray                  # s
    mode: np.ndarray               # "NORMAL" / "REDUCED" / "STOP"
    speed_fraction: np.ndarray
    separation_m: np.ndarray       # the most constraining person's separation (NaN: nobody, or not a judged event)
    s_p_m: np.ndarray              # that person's S_p at the arm's speed then
    latency_s: np.ndarray          # frame's last byte -> commands handed over (NaN where not measured)
    mode_changes: tuple[tuple[float, str, str], ...]      # (t, mode, reason)
    stops: np.ndarray              # times of protective stops
    unlocks: np.ndarray            # times of unlocks


def timeline(log: DecisionLogContents) -> Timeline:
    records = log.records
    t0 = records[0].t if records else 0.0
    n = len(records)
    t, frac = np.empty(n), np.empty(n)
    sep, s_p, lat = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    mode = np.empty(n, dtype=object)
    changes: list[tuple[float, str, str]] = []
    stops, unlocks = [], []
    for i, r in enumerate(records):
        t[i], frac[i], mode[i] = r.t - t0, r.speed_fraction, r.mode.value
        persons = r.inputs.get("persons") or []
        if persons:
            worst = min(persons, key=lambda p: p["separation_m"] - p["s_p"]["s_p_m"])
            sep[i], s_p[i] = worst["separation_m"], worst["s_p"]["s_p_m"]
        latency = r.extra.get("latency_s")
        if isinstance(latency, (int, float)) and not isinstance(latency, bool):
            lat[i] = latency
        if not changes or changes[-1][1] != r.mode.value:
            changes.append((t[i], r.mode.value, r.reason))
        for c in r.commands:
            if c.kind is CommandKind.PROTECTIVE_STOP:
                stops.append(t[i])
            elif c.kind is CommandKind.UNLOCK_PROTECTIVE_STOP:
                unlocks.append(t[i])
    return Timeline(t, mode, frac, sep, s_p, lat, tuple(changes), np.array(stops), np.array(unlocks))


# streaming: one pass, bounded state -----------------------------------------------------------------------------

#: Mode changes, stops and unlocks a `LogSummary` lists (the first ones; it counts them all).
LISTED = 200


def iter_log(path: str | Path) -> tuple[dict[str, Any], Iterator[DecisionRecord]]:
    """The header of the decision log at `path` and its records one at a time (a log of hours in the memory of one
    line); a malformed line is an `InputError` when the iteration reaches it."""
    source = str(path)
    try:
        f = open(path, "rb")
    except OSError:
        read_text(path, "decision log")               # its one-line error for a file that cannot be read
        raise
    lines = _file_lines(f, source)
    first = next(lines, None)
    if first is None:
        f.close()
        raise InputError("empty: a decision log starts with its header line", path=source)
    header = _header(*first, source)
    return header, (_record(n, obj, source) for n, obj in lines)


def _file_lines(f: IO[bytes], source: str) -> Iterator[tuple[int, dict[str, Any]]]:
    with f:
        for n, raw in enumerate(f, 1):
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as err:
                raise InputError(f"not UTF-8 text (byte 0x{raw[err.start]:02x})", path=source, line=n) from None
            yield from iter_lines(text, source, first_line=n)


def replay_stream(header: dict[str, Any], records: Iterator[DecisionRecord],
                  source: str = "<log>") -> Iterator[tuple[DecisionRecord, Decision]]:
    """`replay` one record at a time."""
    supervisor = supervisor_from_header(header, source)
    for record in records:
        try:
            decision = _replay_one(supervisor, record)
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"inputs of a {record.event} decision cannot be replayed: {err}", path=source,
                             line=record.line) from None
        yield record, decision


@dataclass
class LogSummary:
    """What `hil safety log` says of a log, gathered one record at a time: counts, the first `LISTED` mode
    changes, stops and unlocks, the closest approach against S_p, frame latencies as streaming percentiles
    (`hil.quantiles`: within 0.5 %)."""

    decisions: int = 0
    events: dict[str, int] = field(default_factory=dict)
    t_first: float | None = None
    t_last: float = 0.0
    modes: list[tuple[float, str, str]] = field(default_factory=list)
    mode_changes: int = 0
    stops: list[float] = field(default_factory=list)
    stop_count: int = 0
    unlocks: list[float] = field(default_factory=list)
    unlock_count: int = 0
    closest: dict[str, Any] | None = None
    latency_ms: Quantiles = field(default_factory=Quantiles)
    _mode: str | None = None
    _margin: float = math.inf

    def add(self, r: DecisionRecord) -> None:
        if self.t_first is None:
            self.t_first = r.t
        t = r.t - self.t_first
        self.t_last = t
        self.decisions += 1
        self.events[r.event] = self.events.get(r.event, 0) + 1
        if r.mode.value != self._mode:
            self._mode = r.mode.value
            self.mode_changes += 1
            if len(self.modes) < LISTED:
                self.modes.append((t, r.mode.value, r.reason))
        for c in r.commands:
            if c.kind is CommandKind.PROTECTIVE_STOP:
                self.stop_count += 1
                if len(self.stops) < LISTED:
                    self.stops.append(t)
            elif c.kind is CommandKind.UNLOCK_PROTECTIVE_STOP:
                self.unlock_count += 1
                if len(self.unlocks) < LISTED:
                    self.unlocks.append(t)
        persons = r.inputs.get("persons") or []
        if persons:
            worst = min(persons, key=lambda p: p["separation_m"] - p["s_p"]["s_p_m"])
            margin = worst["separation_m"] - worst["s_p"]["s_p_m"]
            if margin < self._margin:
                self._margin = margin
                self.closest = {"t": round(t, 3), "separation_m": round(float(worst["separation_m"]), 3),
                                "s_p_m": round(float(worst["s_p"]["s_p_m"]), 3), "mode": r.mode.value}
        latency = r.extra.get("latency_s")
        if isinstance(latency, (int, float)) and not isinstance(latency, bool):
            self.latency_ms.add(float(latency) * 1000.0)
