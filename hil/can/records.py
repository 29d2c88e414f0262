"""CAN traffic records: a python-can log writer for a bus, and a decoder that reads such a file back as the channel.

`CanRecorder(port, path)` writes every frame (and error frame) a port receives with python-can's `can.Logger`
(candump `.log`, `.asc`, `.blf`, `.csv` by the suffix). `decode_log(path, params)` reads a file back
(candump `.log` line by line, so a damaged line is reported and the next one read; other formats through
`can.LogReader`; a file with no frame at all is an `InputError`) and names each frame: NMT, GFC, the demand and
status SRDOs (each pair checked: inversion, SRVT, counter, addresses), heartbeat, SDO, EMCY, error frames.

The channel's timing and COB-IDs are the module's own where the log holds its SDO answers for them (the host reads
0x1301/0x1302 at bring-up), else `params`. `faults` lists what broke a rule, with its time; `notes` lists what a
healthy run shows at its ends and is no fault:
- start-up, until the module first reports its latch clear: boot-ups, and the module reporting BOOT or NMT (its
  latch from the reset, or from an NMT command before the start);
- teardown, after the last demand frame: the module reporting SCT or SRVT (the stream ended: the host went away),
  and, after an NMT stop, pre-operational or reset command, its boot-up and its BOOT or NMT report.
A host that dies for good looks like a teardown in the log alone: the note says when the stream ended. A module
that reports its status but never its latch clear while demands come is the fault `no-run`.
"""

from __future__ import annotations

import dataclasses
import re
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.can.params import GFC_COB_ID, ChannelParams
from hil.can.srdo import (
    DEMAND_LENGTH,
    STATUS_LENGTH,
    Fault,
    PairChecker,
    Status,
    StatusFlags,
    decode_demand,
    state_code,
)
from hil.errors import ConfigurationError, InputError

NMT_COMMANDS = {0x01: "start", 0x02: "stop", 0x80: "pre-operational", 0x81: "reset node", 0x82: "reset communication"}
HEARTBEAT_STATES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}
SDO_CLIENT = {0x40: "upload request", 0x20: "download request", 0x60: "segment upload request"}
NMT_ENDING = (0x02, 0x80, 0x81, 0x82)         # stop, pre-operational, reset node, reset communication
START_UP_REPORTS = (Fault.BOOT, Fault.NMT)
TEARDOWN_TIMEOUTS = (Fault.SCT, Fault.SRVT)
_CANDUMP = re.compile(r"^\((\d+(?:\.\d+)?)\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})#(R\d?|[0-9A-Fa-f]*)(?:\s+[RT])?\s*$")


class CanRecorder:
    """Writes what one bus port receives to a python-can log file until `close()`."""

    def __init__(self, port: can.BusABC, path: str | Path) -> None:
        self.path = Path(path)
        self.port = port
        if hasattr(port, "error_frames"):
            port.error_frames = True
        self.writer = can.Logger(str(self.path))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="can-recorder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.port.recv(timeout=0.05)
            except can.CanError:
                return
            if msg is not None:
                self.writer.on_message_received(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.writer.stop()
        self.port.shutdown()


@dataclass
class Record:
    t: float
    can_id: int
    kind: str              # nmt, gfc, demand, demand-inverted, status, status-inverted, heartbeat, sdo, emcy, error, other
    text: str
    data: str = ""


@dataclass
class Decoded:
    path: str
    records: list[Record] = field(default_factory=list)
    faults: list[dict[str, Any]] = field(default_factory=list)
    notes: list[dict[str, Any]] = field(default_factory=list)     # start-up and teardown: no fault
    unreadable: list[str] = field(default_factory=list)
    timing: dict[str, Any] = field(default_factory=dict)           # the channel the log was judged with

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.records:
            out[r.kind] = out.get(r.kind, 0) + 1
        return out

    def as_json(self, frames: bool = True) -> dict[str, Any]:
        """The decoded log as plain data; `frames` False leaves out the records (the rest is the same)."""
        doc = {"file": self.path, "counts": self.counts(), "timing": self.timing, "faults": self.faults,
               "notes": self.notes, "unreadable": self.unreadable}
        if frames:
            doc["records"] = [asdict(r) for r in self.records]
        return doc


def read_messages(path: str | Path) -> tuple[list[can.Message], list[str]]:
    """The messages in a log file and the lines that could not be read; InputError if the file cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such CAN log file", path=str(path))
    messages: list[can.Message] = []
    bad: list[str] = []
    if path.suffix.lower() == ".log":
        try:
            text = path.read_bytes().decode("utf-8", errors="replace")
        except OSError as err:
            raise InputError(f"cannot read: {err.strerror}", path=str(path)) from None
        first_bad: tuple[int, str] | None = None
        for number, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            msg = _candump_line(line)
            if msg is None:
                first_bad = first_bad or (number, line)
                bad.append(f"{path}:{number}: not a candump line: {line[:80]!r}")
            else:
                messages.append(msg)
        if not messages and first_bad is not None:
            shown = "binary data" if "\ufffd" in first_bad[1] or "\x00" in first_bad[1] else repr(first_bad[1][:60])
            raise InputError(f"not a candump log: no line reads as '(time) channel id#data'; the first holds {shown}",
                             path=str(path), line=first_bad[0])
        if not messages:
            raise InputError("no CAN frames in the file", path=str(path))
        return messages, bad
    try:
        for msg in can.LogReader(str(path)):
            messages.append(msg)
    except (ValueError, KeyError, IndexError, OSError, EOFError, TypeError) as err:
        if not messages:
            raise InputError(f"not a readable CAN log ({type(err).__name__}: {err})", path=str(path)) from None
        bad.append(f"{path}: stopped after {len(messages)} frames: {type(err).__name__}: {err}")
    except Exception as err:  # the readers of binary formats raise their own errors on damaged files
        if not messages:
            raise InputError(f"not a readable CAN log ({type(err).__name__}: {err})", path=str(path)) from None
        bad.append(f"{path}: stopped after {len(messages)} frames: {type(err).__name__}: {err}")
    if not messages:
        raise InputError(f"no CAN frames in the file (read as a {path.suffix} log)", path=str(path))
    return messages, bad


def _candump_line(line: str) -> can.Message | None:
    m = _CANDUMP.match(line.strip())
    if not m:
        return None
    stamp, channel, ident, body = m.groups()
    can_id = int(ident, 16)
    extended = len(ident) > 3
    if extended and can_id & 0x20000000:
        return can.Message(timestamp=float(stamp), is_error_frame=True, arbitration_id=can_id & 0x1FFFFFFF,
                           channel=channel)
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        return None
    if body.startswith("R"):
        dlc = int(body[1:]) if len(body) > 1 else 0
        return can.Message(timestamp=float(stamp), arbitration_id=can_id, is_extended_id=extended,
                           is_remote_frame=True, dlc=min(dlc, 8), channel=channel)
    if len(body) % 2 or len(body) > 16:
        return None
    return can.Message(timestamp=float(stamp), arbitration_id=can_id, is_extended_id=extended,
                       data=bytes.fromhex(body), channel=channel)


def _sdo_upload_answers(messages: list[can.Message], node: int) -> dict[tuple[int, int], int]:
    """The first value of each object in the node's expedited SDO upload answers, by (index, sub)."""
    found: dict[tuple[int, int], int] = {}
    for msg in messages:
        data = bytes(msg.data)
        if (msg.arbitration_id != 0x580 + node or msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id
                or len(data) != 8 or data[0] & 0xE2 != 0x42):
            continue
        size = 4 - ((data[0] >> 2) & 3) if data[0] & 0x01 else 4
        found.setdefault((int.from_bytes(data[1:3], "little"), data[3]), int.from_bytes(data[4:4 + size], "little"))
    return found


def channel_in_log(messages: list[can.Message], params: ChannelParams) -> tuple[ChannelParams, str]:
    """`params` with the SCT, SRVT and COB-IDs the module's SDO answers in the log give (what the module checks the
    stream with), and where the values came from."""
    found = _sdo_upload_answers(messages, params.module_node_id)
    changes: dict[str, Any] = {}
    for key, name in (((0x1301, 2), "sct_ms"), ((0x1301, 3), "srvt_ms")):
        if key in found:
            changes[name] = found[key]
    for index, name in ((0x1301, "demand_cob_ids"), (0x1302, "status_cob_ids")):
        if (index, 5) in found and (index, 6) in found:
            changes[name] = (found[(index, 5)], found[(index, 6)])
    if not changes:
        return params, "the defaults (no SDO answer for 0x1301/0x1302 in the log)"
    try:
        return dataclasses.replace(params, **changes), "the module's SDO answers in the log"
    except ConfigurationError as err:
        return params, f"the defaults (the module's SDO answers in the log give no valid channel: {err})"


def decode_log(path: str | Path, params: ChannelParams | None = None) -> Decoded:
    """Every frame of a CAN log named, judged as the safety channel (see the module's docstring)."""
    messages, bad = read_messages(path)
    p, source = channel_in_log(messages, params or ChannelParams())
    out = Decoded(str(path), unreadable=bad, timing={
        "node_id": p.module_node_id, "sct_ms": p.sct_ms, "srvt_ms": p.srvt_ms,
        "demand_cob_ids": list(p.demand_cob_ids), "status_cob_ids": list(p.status_cob_ids), "from": source})
    judge = _ChannelJudge(p, out, messages)
    for i, msg in enumerate(messages):
        judge.frame(msg, ended=judge.last_demand is not None and i > judge.last_demand)
    judge.finish(float(messages[-1].timestamp))
    out.notes.sort(key=lambda n: n["t"])
    return out


def _is_demand(msg: can.Message, p: ChannelParams) -> bool:
    return (msg.arbitration_id in p.demand_cob_ids and not msg.is_error_frame and not msg.is_extended_id
            and not msg.is_remote_frame)


class _ChannelJudge:
    """A log's frames in order, named into `out.records` and judged as the safety channel into its faults and notes.

    A frame is `ended` when it comes after the log's last demand frame (the teardown)."""

    def __init__(self, p: ChannelParams, out: Decoded, messages: list[can.Message]) -> None:
        self.p = p
        self.out = out
        self.node = p.module_node_id
        self.demand_pairs = PairChecker(p.demand_cob_ids, DEMAND_LENGTH, p.srvt_ms / 1000.0)
        self.status_pairs = PairChecker(p.status_cob_ids, STATUS_LENGTH, p.srvt_ms / 1000.0)
        self.last_counter: int | None = None
        self.last_valid: float | None = None
        self.last_status_fault = Fault.NONE
        self.last_demand = max((i for i, msg in enumerate(messages) if _is_demand(msg, p)), default=None)
        self.started = False                 # the module has reported its latch clear: the run began
        self.status_seen = False
        # the nodes (0: all) sent an NMT stop, pre-operational or reset after the last demand
        self.ending: set[int] = set()
        self.last_heartbeat: dict[int, int] = {}
        self.stream_end = float(messages[self.last_demand].timestamp) if self.last_demand is not None else None

    def fault(self, t: float, what: str, detail: str) -> None:
        self.out.faults.append({"t": t, "fault": what, "detail": detail})

    def note(self, t: float, phase: str, detail: str) -> None:
        self.out.notes.append({"t": t, "note": phase, "detail": detail})

    def frame(self, msg: can.Message, ended: bool) -> None:
        """One frame named by its COB-ID, and judged where it belongs to the channel."""
        t = float(msg.timestamp)
        data = bytes(msg.data)
        cid = msg.arbitration_id
        records = self.out.records
        if msg.is_error_frame:
            records.append(Record(t, cid, "error", "error frame"))
            self.fault(t, "error_frame", "a bit error on the bus (the frame is resent)")
        elif msg.is_extended_id or msg.is_remote_frame:
            records.append(Record(t, cid, "other", "remote frame" if msg.is_remote_frame else "extended frame",
                                  data.hex()))
        elif cid == 0x000:
            self.nmt(t, data, ended)
        elif cid == GFC_COB_ID:
            records.append(Record(t, cid, "gfc", "global fail-safe command", data.hex()))
            self.fault(t, "GFC", "global fail-safe command")
        elif cid in self.p.demand_cob_ids:
            self.demand(t, cid, data)
        elif cid in self.p.status_cob_ids:
            self.status(t, cid, data, ended)
        elif 0x701 <= cid <= 0x77F:
            self.heartbeat(t, cid, data)
        elif 0x581 <= cid <= 0x5FF or 0x601 <= cid <= 0x67F:
            records.append(Record(t, cid, "sdo", _sdo_text(cid, data), data.hex()))
        elif 0x081 <= cid <= 0x0FF:
            records.append(Record(t, cid, "emcy", f"EMCY node {cid - 0x80}", data.hex()))
        else:
            records.append(Record(t, cid, "other", f"0x{cid:03X}", data.hex()))

    def nmt(self, t: float, data: bytes, ended: bool) -> None:
        text = (f"NMT {NMT_COMMANDS.get(data[0], f'command 0x{data[0]:02X}')} node {data[1]}" if len(data) == 2
                else "NMT (malformed)")
        self.out.records.append(Record(t, 0x000, "nmt", text, data.hex()))
        if ended and len(data) == 2 and data[0] in NMT_ENDING:
            self.ending.add(data[1])

    def demand(self, t: float, cid: int, data: bytes) -> None:
        """One frame of the demand SRDO: the SCT since the last valid demand, then the pair."""
        p = self.p
        if self.last_valid is not None and t - self.last_valid > p.sct_ms / 1000.0:
            self.fault(t, "SCT", f"{(t - self.last_valid) * 1000:.1f} ms without a valid demand (SCT {p.sct_ms} ms)")
            self.last_counter, self.last_valid = None, t
        checked = self.demand_pairs.feed(cid, data, t)
        inverted = cid == p.demand_cob_ids[1]
        text = "demand (inverted)" if inverted else "demand"
        if isinstance(checked, Fault):
            self.fault(t, checked.name, f"demand pair at 0x{cid:03X}")
        elif checked is not None:
            text = self.demand_pair(t, checked, text)
        elif not inverted:
            state = state_code(data[0]) if data else None
            text = f"demand {state.name if state else '?'} (normal frame)"
        self.out.records.append(Record(t, cid, "demand-inverted" if inverted else "demand", text, data.hex()))

    def demand_pair(self, t: float, payload: bytes, text: str) -> str:
        """A complete demand pair's fields judged (address, source, counter); its text, `text` if the fields are bad."""
        demand = decode_demand(payload)
        if isinstance(demand, Fault):
            self.fault(t, demand.name, "demand fields")
            return text
        if demand.destination != self.node:
            self.fault(t, "ADDRESS", f"demand for node {demand.destination}")
        elif demand.source != self.p.host_address:
            self.fault(t, "SOURCE", f"demand from address {demand.source}")
        elif self.last_counter is not None and demand.counter == self.last_counter:
            self.fault(t, "REPETITION", f"counter {demand.counter} again")
        elif self.last_counter is not None and demand.counter != (self.last_counter + 1) & 0xFF:
            self.fault(t, "SEQUENCE", f"counter {self.last_counter} -> {demand.counter}")
        self.last_counter = demand.counter
        self.last_valid = t
        return (f"demand {demand.state.name} counter {demand.counter} to node {demand.destination} "
                f"from {demand.source}{' reset' if demand.reset else ''}")

    def status(self, t: float, cid: int, data: bytes, ended: bool) -> None:
        """One frame of the status SRDO."""
        checked = self.status_pairs.feed(cid, data, t)
        inverted = cid == self.p.status_cob_ids[1]
        text = "status (inverted)" if inverted else "status"
        if isinstance(checked, Fault):
            self.fault(t, checked.name, f"status pair at 0x{cid:03X}")
        elif checked is not None:
            text = self.status_pair(t, checked, text, ended)
        self.out.records.append(Record(t, cid, "status-inverted" if inverted else "status", text, data.hex()))

    def status_pair(self, t: float, payload: bytes, text: str, ended: bool) -> str:
        """A complete status pair: a change of the module's reported fault judged; its text, `text` if unreadable."""
        s = Status.from_payload(payload)
        if s is None:
            return text
        self.status_seen = True
        f = s.fault if isinstance(s.fault, Fault) else Fault.NONE
        text = (f"status outputs 0x{int(s.outputs):X} applied {s.applied.name} fault "
                f"{f.name} last counter {s.last_counter}")
        if f != self.last_status_fault and f not in (Fault.NONE,):
            self.module_report(t, f, ended)
        self.last_status_fault = f
        self.started = self.started or not s.flags & StatusFlags.LATCHED
        return text

    def module_report(self, t: float, f: Fault, ended: bool) -> None:
        """The module reporting its safe state: a note at start-up or teardown where a healthy run shows it, else a
        fault."""
        what = f"module:{f.name}"
        if not self.started and f in START_UP_REPORTS:
            self.note(t, "start-up", f"{what}: the module's latch before its first reset")
        elif ended and f in TEARDOWN_TIMEOUTS:
            self.note(t, "teardown", f"{what}: the module's safe state {(t - (self.stream_end or t)) * 1000:.1f}"
                                     f" ms after the demand stream ended (SCT {self.p.sct_ms} ms)")
        elif self.ending & {0, self.node} and f in START_UP_REPORTS:
            self.note(t, "teardown", f"{what}: the module stopped or reset after the demand stream ended")
        else:
            self.fault(t, what, "the module reports its safe state")

    def heartbeat(self, t: float, cid: int, data: bytes) -> None:
        """A heartbeat; a boot-up is a note at start-up or after a stop or reset at the end, else a fault."""
        nmt = HEARTBEAT_STATES.get(data[0] & 0x7F, f"0x{data[0]:02X}") if data else "?"
        self.out.records.append(Record(t, cid, "heartbeat", f"heartbeat node {cid - 0x700}: {nmt}", data.hex()))
        if data and data[0] == 0:
            booted = cid - 0x700
            again = " again, with no heartbeat between" if self.last_heartbeat.get(booted) == 0 else ""
            if not self.started:
                self.note(t, "start-up", f"node {booted} booted{again}")
            elif self.ending & {0, booted}:
                self.note(t, "teardown", f"node {booted} booted{again} after its stop or reset at the end")
            else:
                self.fault(t, "boot-up", f"node {booted} booted (reset){again}")
        if data:
            self.last_heartbeat[cid - 0x700] = data[0]

    def finish(self, last_t: float) -> None:
        """What the whole log shows at its end (`last_t`, its last frame): a run that never began, the teardown."""
        if self.status_seen and not self.started and self.last_demand is not None:
            self.fault(last_t, "no-run", "the module never reported its latch clear while demands came")
        after_s = last_t - self.stream_end if self.stream_end is not None else 0.0
        if self.started and self.stream_end is not None and after_s > 0.0:
            self.note(self.stream_end, "teardown", f"the demand stream ended; the log goes on {after_s:.3f} s after it")


def _sdo_text(cid: int, data: bytes) -> str:
    client = cid >= 0x600
    node = cid - (0x600 if client else 0x580)
    if len(data) < 4:
        return f"SDO {'request' if client else 'response'} node {node} (short)"
    cs = data[0] & 0xE0
    index = int.from_bytes(data[1:3], "little")
    sub = data[3]
    if client:
        what = SDO_CLIENT.get(cs, f"command 0x{data[0]:02X}")
    elif data[0] == 0x80:
        code = int.from_bytes(data[4:8], "little") if len(data) >= 8 else 0
        what = f"abort 0x{code:08X}"
    else:
        what = "upload response" if cs == 0x40 else "download response" if cs == 0x60 else f"command 0x{data[0]:02X}"
        if cs == 0x40 and data[0] & 0x02 and len(data) == 8:
            size = 4 - ((data[0] >> 2) & 3) if data[0] & 0x01 else 4
            what += f" = 0x{int.from_bytes(data[4:4 + size], 'little'):X}"
    return f"SDO {what} 0x{index:04X}sub{sub} node {node}"


def format_table(decoded: Decoded, frames: bool = True) -> str:
    """The decoded log as text: a header with the counts by kind, the channel's timing, every frame (`frames`
    False: only the span they cover), the faults and the notes."""
    lines = [f"{decoded.path}: {len(decoded.records)} frames " +
             " ".join(f"{k}={v}" for k, v in sorted(decoded.counts().items()))]
    c = decoded.timing
    if c:
        lines.append(f"channel: node {c['node_id']}, SCT {c['sct_ms']} ms, SRVT {c['srvt_ms']} ms, demand "
                     f"0x{c['demand_cob_ids'][0]:03X}/0x{c['demand_cob_ids'][1]:03X}, status "
                     f"0x{c['status_cob_ids'][0]:03X}/0x{c['status_cob_ids'][1]:03X}, from {c['from']}")
    t0 = decoded.records[0].t if decoded.records else 0.0
    if frames:
        for r in decoded.records:
            lines.append(f"{r.t - t0:10.4f}  0x{r.can_id:03X}  {r.kind:<16} {r.text}")
    elif decoded.records:
        lines.append(f"frames over {decoded.records[-1].t - t0:.3f} s (--summary: each frame left out)")
    lines.append(f"faults: {len(decoded.faults)}")
    for f in decoded.faults:
        lines.append(f"{f['t'] - t0:10.4f}  {f['fault']:<16} {f['detail']}")
    lines.append(f"notes: {len(decoded.notes)} (start-up and teardown, no fault)")
    for n in decoded.notes:
        lines.append(f"{n['t'] - t0:10.4f}  {n['note']:<16} {n['detail']}")
    for u in decoded.unreadable:
        lines.append(f"unreadable: {u}")
    return "\n".join(lines)
