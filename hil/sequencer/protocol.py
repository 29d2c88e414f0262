"""The boot sequencer's raw HID protocol: 64-byte vendor reports, no report id.

The ATmega32u4 enumerates as a vendor-defined HID device (usage page 0xFF60) with one 64-byte input and one 64-byte
output report. hidapi writes 65 bytes: the report id 0, then the report. Byte layout, little-endian throughout:

    request   [cmd, seq, args...]                 zero-padded to 64 bytes
    reply     [cmd | 0x80, seq, status, payload...]
    event     [0x40, event_seq, kind, channel, snapshot...]      unsolicited, on every change

Commands are 0x01..0x7F, so a report from the device with bit 7 set is a reply and 0x40 (bit 7 clear) an event.
Channel k is bit k of a mask; at most 8 channels:

    0x01 POWER_ON    [k]                   close channel k's switch
    0x02 POWER_OFF   [k]                   open it
    0x03 SET_MASK    [mask]                drive every channel at once; aborts a running sequence
    0x10 GET_STATUS  []
    0x20 GET_VERSION []                    -> major, minor, patch, protocol, channels, git[8] (ASCII, NUL-padded)
    0x21 GET_DIAGNOSTICS []                -> the snapshot, then reset_cause (MCUSR's flags at the last reset:
                                              1 power-on, 2 external, 4 brown-out, 8 watchdog, 16 JTAG),
                                              bad_reports u16 (refused since reset), lost_events (never sent)
    0x30 SEQUENCE    [mask, dwell_ms u16]  all off, then each channel of `mask` in order, `dwell_ms` apart

Every reply except GET_VERSION's carries the status snapshot taken after the command (also on errors):

    0 power_mask  switches closed (what the modules get: the MCU's drive, or the DIP switch where one forces it)
    1 drive_mask  what the MCU drives
    2 dip_on_mask, 3 dip_off_mask   channels a DIP switch holds on / off (override mask = their union)
    4 pgood_mask  rails up (power-good lags the switch by the rail's rise time)
    5 channels    6 sequence running (0/1)   7 sequence's next channel
    8..15 fault code per channel (0 none, 1 power-good timeout, 2 over-current)   16..19 uptime_ms u32

Statuses: 0 OK, 1 UNKNOWN_COMMAND, 2 BAD_LENGTH (a report that is not 64 bytes), 3 BAD_CHANNEL, 4 OVERRIDDEN (a DIP
switch holds the channel; SET_MASK applies to the others), 5 BUSY (a sequence is running), 6 BAD_ARGUMENT.
Event kinds: 1 CHANNEL (switch, power-good or fault changed), 2 DIP, 3 SEQUENCE_STEP, 4 SEQUENCE_DONE,
5 SEQUENCE_ABORTED; `channel` is 0xFF when the event concerns no single channel.

On the control pipe (HID 1.11 section 7.2, `hil.sequencer.emulator.control`), GET_REPORT(Input) returns the input report
of the state now, the GET_STATUS reply with seq 0 (`input_report`); it takes nothing from the IN endpoint's
queue. SET_REPORT(Output) carries a request as the OUT endpoint does, and its reply comes on the IN endpoint.

This module only encodes and decodes; decoding anything malformed raises `ProtocolError`.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field

from hil.errors import ProtocolError

REPORT_BYTES = 64
REPORT_ID = 0
PROTOCOL_VERSION = 2
MAX_CHANNELS = 8
REPLY_FLAG = 0x80
EVENT_CODE = 0x40
NO_CHANNEL = 0xFF
SNAPSHOT_BYTES = 20
#: The firmware opens a switch whose rail shows no power-good this long after it closed (a POWER_GOOD_TIMEOUT fault).
POWER_GOOD_TIMEOUT_MS = 200
#: The sequence number of the GET_STATUS reply that GET_REPORT(Input) returns.
INPUT_REPORT_SEQ = 0
_SNAPSHOT = struct.Struct("<8B8BI")
_VERSION = struct.Struct("<5B8s")
_DIAGNOSTICS = struct.Struct("<BHB")


class Command(enum.IntEnum):
    POWER_ON = 0x01
    POWER_OFF = 0x02
    SET_MASK = 0x03
    GET_STATUS = 0x10
    GET_VERSION = 0x20
    GET_DIAGNOSTICS = 0x21
    SEQUENCE = 0x30


#: Argument bytes each command takes.
ARG_BYTES = {
    Command.POWER_ON: 1, Command.POWER_OFF: 1, Command.SET_MASK: 1,
    Command.GET_STATUS: 0, Command.GET_VERSION: 0, Command.GET_DIAGNOSTICS: 0, Command.SEQUENCE: 3,
}


class Status(enum.IntEnum):
    OK = 0
    UNKNOWN_COMMAND = 1
    BAD_LENGTH = 2
    BAD_CHANNEL = 3
    OVERRIDDEN = 4
    BUSY = 5
    BAD_ARGUMENT = 6


class Fault(enum.IntEnum):
    NONE = 0
    POWER_GOOD_TIMEOUT = 1
    OVER_CURRENT = 2


class ResetCause(enum.IntFlag):
    """Why the MCU last started: the ATmega32u4's MCUSR flags."""

    POWER_ON = 1
    EXTERNAL = 2
    BROWN_OUT = 4
    WATCHDOG = 8
    JTAG = 16


class EventKind(enum.IntEnum):
    CHANNEL = 1
    DIP = 2
    SEQUENCE_STEP = 3
    SEQUENCE_DONE = 4
    SEQUENCE_ABORTED = 5


@dataclass(frozen=True)
class Snapshot:
    """The sequencer's state as one reply or event reports it."""

    power_mask: int
    drive_mask: int
    dip_on_mask: int
    dip_off_mask: int
    pgood_mask: int
    channels: int
    sequence_running: bool = False
    sequence_next: int = 0
    faults: tuple[Fault, ...] = field(default_factory=tuple)   # one per channel
    uptime_ms: int = 0

    @property
    def override_mask(self) -> int:
        return self.dip_on_mask | self.dip_off_mask

    def powered(self, channel: int) -> bool:
        return bool(self.power_mask >> channel & 1)

    def power_good(self, channel: int) -> bool:
        return bool(self.pgood_mask >> channel & 1)

    def dip(self, channel: int) -> bool | None:
        """True/False: a DIP switch holds the channel on/off; None: it follows the MCU."""
        if self.dip_on_mask >> channel & 1:
            return True
        if self.dip_off_mask >> channel & 1:
            return False
        return None

    def fault(self, channel: int) -> Fault:
        return self.faults[channel] if channel < len(self.faults) else Fault.NONE


@dataclass(frozen=True)
class Version:
    major: int
    minor: int
    patch: int
    protocol: int
    channels: int
    git: str

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch} ({self.git}, protocol {self.protocol}, {self.channels} channels)"


@dataclass(frozen=True)
class Diagnostics:
    reset_cause: ResetCause
    bad_reports: int = 0        # reports refused (BAD_LENGTH, UNKNOWN_COMMAND) since the reset
    lost_events: int = 0        # events dropped because the host did not read them in time


@dataclass(frozen=True)
class Request:
    command: Command
    seq: int
    args: bytes = b""


@dataclass(frozen=True)
class Reply:
    command: Command
    seq: int
    status: Status
    snapshot: Snapshot | None = None    # every reply but GET_VERSION's
    version: Version | None = None      # GET_VERSION's
    diagnostics: Diagnostics | None = None   # GET_DIAGNOSTICS's (beside its snapshot)


@dataclass(frozen=True)
class Event:
    seq: int
    kind: EventKind
    channel: int | None
    snapshot: Snapshot


def _pad(body: bytes) -> bytes:
    if len(body) > REPORT_BYTES:
        raise ValueError(f"report body of {len(body)} bytes does not fit {REPORT_BYTES}")
    return body + bytes(REPORT_BYTES - len(body))


def _byte(value: int, what: str) -> int:
    if not 0 <= value <= 0xFF:
        raise ValueError(f"{what} must fit a byte, got {value}")
    return value


def channel_args(channel: int) -> bytes:
    return bytes([_byte(channel, "channel")])


def mask_args(mask: int) -> bytes:
    return bytes([_byte(mask, "mask")])


def sequence_args(mask: int, dwell_ms: int) -> bytes:
    if not 0 <= dwell_ms <= 0xFFFF:
        raise ValueError(f"dwell must be 0..65535 ms, got {dwell_ms}")
    return struct.pack("<BH", _byte(mask, "mask"), dwell_ms)


def encode_request(request: Request) -> bytes:
    """The 64-byte report (without hidapi's leading report id)."""
    return _pad(bytes([request.command, _byte(request.seq, "seq")]) + request.args)


def hid_write_buffer(report: bytes) -> bytes:
    """What hidapi's `write` takes: the report id, then the report."""
    return bytes([REPORT_ID]) + report


def decode_request(report: bytes) -> Request:
    """The MCU's side: a request report; a report that is not 64 bytes or names no command is refused."""
    if len(report) < 2:
        raise ProtocolError(f"request of {len(report)} bytes has no command and sequence number")
    if len(report) != REPORT_BYTES:
        raise ProtocolError(f"request of {len(report)} bytes, reports are {REPORT_BYTES}")
    try:
        command = Command(report[0])
    except ValueError:
        raise ProtocolError(f"unknown command 0x{report[0]:02x}") from None
    return Request(command, report[1], bytes(report[2:2 + ARG_BYTES[command]]))


def encode_snapshot(s: Snapshot) -> bytes:
    faults = list(s.faults[:MAX_CHANNELS]) + [0] * (MAX_CHANNELS - min(len(s.faults), MAX_CHANNELS))
    return _SNAPSHOT.pack(
        s.power_mask, s.drive_mask, s.dip_on_mask, s.dip_off_mask, s.pgood_mask, s.channels,
        int(s.sequence_running), s.sequence_next, *faults, s.uptime_ms & 0xFFFFFFFF,
    )


def decode_snapshot(data: bytes) -> Snapshot:
    if len(data) < SNAPSHOT_BYTES:
        raise ProtocolError(f"status snapshot of {len(data)} bytes, needs {SNAPSHOT_BYTES}")
    power, drive, dip_on, dip_off, pgood, channels, running, nxt, *rest = _SNAPSHOT.unpack_from(data)
    fault_codes, uptime = rest[:MAX_CHANNELS], rest[MAX_CHANNELS]
    if not 1 <= channels <= MAX_CHANNELS:
        raise ProtocolError(f"status reports {channels} channels, must be 1..{MAX_CHANNELS}")
    valid = (1 << channels) - 1
    for name, mask in (("power", power), ("drive", drive), ("dip_on", dip_on), ("dip_off", dip_off),
                       ("pgood", pgood)):
        if mask & ~valid:
            raise ProtocolError(f"{name} mask 0x{mask:02x} names channels beyond {channels}")
    if dip_on & dip_off:
        raise ProtocolError(f"DIP switches hold channels 0x{dip_on & dip_off:02x} both on and off")
    if running > 1 or nxt >= max(channels, 1) and running:
        raise ProtocolError(f"sequence state {running}/{nxt} is not idle or running at a channel")
    faults = []
    for k, code in enumerate(fault_codes):
        try:
            fault = Fault(code)
        except ValueError:
            raise ProtocolError(f"channel {k} reports unknown fault code {code}") from None
        if k >= channels and fault:
            raise ProtocolError(f"fault on channel {k}, beyond the {channels} channels")
        faults.append(fault)
    return Snapshot(power, drive, dip_on, dip_off, pgood, channels, bool(running), nxt,
                    tuple(faults[:channels]), uptime)


def encode_reply(reply: Reply) -> bytes:
    body = bytes([reply.command | REPLY_FLAG, _byte(reply.seq, "seq"), reply.status])
    if reply.version is not None:
        v = reply.version
        git = v.git.encode("ascii", "replace")[:8]
        body += _VERSION.pack(v.major, v.minor, v.patch, v.protocol, v.channels, git)
    elif reply.snapshot is not None:
        body += encode_snapshot(reply.snapshot)
        if reply.diagnostics is not None:
            d = reply.diagnostics
            body += _DIAGNOSTICS.pack(int(d.reset_cause) & 0xFF, d.bad_reports & 0xFFFF, d.lost_events & 0xFF)
    return _pad(body)


def input_report(snapshot: Snapshot) -> bytes:
    """What GET_REPORT(Input) returns: the GET_STATUS reply with seq `INPUT_REPORT_SEQ` and this snapshot."""
    return encode_reply(Reply(Command.GET_STATUS, INPUT_REPORT_SEQ, Status.OK, snapshot=snapshot))


def encode_event(event: Event) -> bytes:
    channel = NO_CHANNEL if event.channel is None else event.channel
    return _pad(bytes([EVENT_CODE, _byte(event.seq, "event seq"), event.kind, channel]) + encode_snapshot(event.snapshot))


def decode_report(data: bytes | bytearray | list[int]) -> Reply | Event:
    """A report the host read: a reply or an event."""
    report = bytes(data)
    if len(report) != REPORT_BYTES:
        raise ProtocolError(f"report of {len(report)} bytes, expected {REPORT_BYTES}")
    code = report[0]
    if code == EVENT_CODE:
        try:
            kind = EventKind(report[2])
        except ValueError:
            raise ProtocolError(f"event of unknown kind {report[2]}") from None
        snapshot = decode_snapshot(report[4:])
        channel = None if report[3] == NO_CHANNEL else report[3]
        if channel is not None and channel >= snapshot.channels:
            raise ProtocolError(f"event names channel {channel} of {snapshot.channels}")
        return Event(report[1], kind, channel, snapshot)
    if not code & REPLY_FLAG:
        raise ProtocolError(f"report 0x{code:02x} is neither a reply nor an event")
    try:
        command = Command(code & ~REPLY_FLAG)
    except ValueError:
        raise ProtocolError(f"reply to unknown command 0x{code & ~REPLY_FLAG:02x}") from None
    try:
        status = Status(report[2])
    except ValueError:
        raise ProtocolError(f"reply to {command.name} with unknown status {report[2]}") from None
    if command is Command.GET_VERSION and status is Status.OK:
        major, minor, patch, protocol, channels, git = _VERSION.unpack_from(report, 3)
        if not 1 <= channels <= MAX_CHANNELS:
            raise ProtocolError(f"version reports {channels} channels, must be 1..{MAX_CHANNELS}")
        text = git.rstrip(b"\x00")
        if not all(0x20 <= b < 0x7F for b in text):
            raise ProtocolError(f"version's git id {git!r} is not printable ASCII")
        return Reply(command, report[1], status, version=Version(major, minor, patch, protocol, channels, text.decode()))
    snapshot = decode_snapshot(report[3:])
    if command is Command.GET_DIAGNOSTICS and status is Status.OK:
        cause, bad, lost = _DIAGNOSTICS.unpack_from(report, 3 + SNAPSHOT_BYTES)
        if cause & ~0x1F:
            raise ProtocolError(f"diagnostics report reset cause 0x{cause:02x}: MCUSR has flags 0x01..0x10 only")
        return Reply(command, report[1], status, snapshot=snapshot, diagnostics=Diagnostics(ResetCause(cause), bad, lost))
    return Reply(command, report[1], status, snapshot=snapshot)
