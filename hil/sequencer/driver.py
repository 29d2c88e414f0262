"""The boot sequencer driver: `hil.sequencer.protocol` over anything with hidapi's `hid.device` interface.

`Sequencer.open(factory, vid=..., pid=..., serial=..., path=...)` makes a handle with `factory()` and opens it by
path, or by VID:PID (and serial). On the bench the factory is `hid.device`; in emulation it is the emulated MCU's
`device`. The driver never asks which.

Each request carries the next sequence number; the driver reads until the reply with that number arrives, drops
stale replies (earlier numbers, e.g. after a timeout) and malformed reports, and queues unsolicited events for
`next_event()`. A request that gets no reply in `timeout_s` raises `DeviceTimeout` saying what was asked and what
came instead.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from typing import Protocol

from hil.errors import DeviceDisconnected, DeviceError, DeviceTimeout, ProtocolError
from hil.sequencer import protocol as p


class HidDevice(Protocol):
    """The part of hidapi's `hid.device` the driver uses."""

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None: ...
    def open_path(self, path: bytes) -> None: ...
    def write(self, buff: bytes) -> int: ...
    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]: ...
    def close(self) -> None: ...
    def error(self) -> str: ...


HidFactory = Callable[[], HidDevice]


class ChannelOverridden(DeviceError):
    """A DIP switch holds the channel(s): the sequencer cannot switch them. `snapshot` is the state it reported."""

    def __init__(self, message: str, *, where: str, snapshot: p.Snapshot) -> None:
        super().__init__(message, where=where)
        self.snapshot = snapshot


class Sequencer:
    """The ATmega32u4 boot sequencer: power channels, status, version, the boot sequence, events."""

    def __init__(self, device: HidDevice, *, name: str = "sequencer", timeout_s: float = 1.0) -> None:
        self.device = device
        self.name = name
        self.timeout_s = timeout_s
        self.stale_replies = 0
        self.malformed_reports = 0
        self._seq = 0
        self._events: collections.deque[p.Event] = collections.deque()
        self._lock = threading.Lock()
        self._channels: int | None = None

    @classmethod
    def open(
        cls,
        factory: HidFactory,
        *,
        vid: int,
        pid: int,
        serial: str | None = None,
        path: bytes | str | None = None,
        name: str | None = None,
        timeout_s: float = 1.0,
    ) -> Sequencer:
        """Open the sequencer by `path`, else by VID:PID and (when given) serial number."""
        where = name or (f"sequencer {path!r}" if path else f"sequencer {vid:04x}:{pid:04x}"
                         + (f" serial {serial}" if serial else ""))
        device = factory()
        try:
            if path is not None:
                device.open_path(path.encode() if isinstance(path, str) else path)
            else:
                device.open(vid, pid, serial)
        except OSError as err:
            raise DeviceError(f"cannot open it ({err}): is it plugged in, powered, and yours to open (udev rules)?",
                              where=where) from None
        return cls(device, name=where, timeout_s=timeout_s)

    # -- commands --------------------------------------------------------------------------------------------

    def version(self) -> p.Version:
        reply = self._ask(p.Command.GET_VERSION)
        assert reply.version is not None
        self._channels = reply.version.channels
        return reply.version

    def diagnostics(self) -> p.Diagnostics:
        """Why the MCU last reset (power-on, watchdog, brown-out, ...) and what it refused or dropped since."""
        reply = self._ask(p.Command.GET_DIAGNOSTICS)
        if reply.diagnostics is None:
            raise ProtocolError("GET_DIAGNOSTICS reply carries no diagnostics", where=self.name)
        return reply.diagnostics

    def status(self) -> p.Snapshot:
        return self._snapshot(self._ask(p.Command.GET_STATUS))

    def power_on(self, channel: int) -> p.Snapshot:
        return self._snapshot(self._ask(p.Command.POWER_ON, p.channel_args(channel), f"channel {channel}"))

    def power_off(self, channel: int) -> p.Snapshot:
        return self._snapshot(self._ask(p.Command.POWER_OFF, p.channel_args(channel), f"channel {channel}"))

    def set_mask(self, mask: int) -> p.Snapshot:
        """Drive every channel: bit k on, others off. DIP-held channels raise `ChannelOverridden` (the rest apply)."""
        return self._snapshot(self._ask(p.Command.SET_MASK, p.mask_args(mask), f"mask 0x{mask:02x}"))

    def run_sequence(self, mask: int, dwell_s: float) -> p.Snapshot:
        """Start the firmware's boot sequence; its progress arrives as SEQUENCE_STEP/DONE events."""
        dwell_ms = round(dwell_s * 1000)
        return self._snapshot(self._ask(
            p.Command.SEQUENCE, p.sequence_args(mask, dwell_ms), f"mask 0x{mask:02x}, dwell {dwell_ms} ms"))

    def next_event(self, timeout_s: float = 0.0) -> p.Event | None:
        """The oldest unsolicited event, reading the device for up to `timeout_s` if none is queued."""
        with self._lock:
            if self._events:
                return self._events.popleft()
            deadline = time.monotonic() + timeout_s
            while True:
                left_ms = max(0, round((deadline - time.monotonic()) * 1000))
                report = self._read(max(left_ms, 1))
                if report is not None:
                    self._sort(report, None)
                    if self._events:
                        return self._events.popleft()
                if time.monotonic() >= deadline:
                    return None

    def close(self) -> None:
        try:
            self.device.close()
        except (OSError, ValueError):
            pass

    def __enter__(self) -> Sequencer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the exchange ----------------------------------------------------------------------------------------

    def _ask(self, command: p.Command, args: bytes = b"", what: str = "") -> p.Reply:
        asked = f"{command.name}{' ' + what if what else ''}"
        with self._lock:
            self._seq = (self._seq + 1) & 0xFF
            seq = self._seq
            report = p.encode_request(p.Request(command, seq, args))
            try:
                written = self.device.write(p.hid_write_buffer(report))
            except (OSError, ValueError) as err:
                raise DeviceDisconnected(f"sending {asked}: write failed ({err})", where=self.name) from None
            if written < 0:
                raise DeviceDisconnected(f"sending {asked}: write failed ({self._device_error()})", where=self.name)
            deadline = time.monotonic() + self.timeout_s
            seen: list[str] = []
            while True:
                left_ms = round((deadline - time.monotonic()) * 1000)
                if left_ms <= 0:
                    got = ", ".join(seen) if seen else "nothing"
                    raise DeviceTimeout(
                        f"sent {asked} (seq {seq}), waited {self.timeout_s:g} s for its reply; received {got}",
                        where=self.name)
                data = self._read(left_ms)
                if data is None:
                    continue
                reply = self._sort(data, seen)
                if reply is None:
                    continue
                if reply.seq != seq or reply.command is not command:
                    self.stale_replies += 1
                    seen.append(f"a stale {reply.command.name} reply (seq {reply.seq})")
                    continue
                return self._check(reply, asked)

    def _read(self, timeout_ms: int) -> bytes | None:
        try:
            data = self.device.read(p.REPORT_BYTES, timeout_ms)
        except (OSError, ValueError) as err:
            raise DeviceDisconnected(f"read failed ({err}): the sequencer went away", where=self.name) from None
        return bytes(data) if data else None

    def _sort(self, data: bytes, seen: list[str] | None) -> p.Reply | None:
        """Queue events, count and drop malformed reports; return a reply."""
        try:
            report = p.decode_report(data)
        except ProtocolError as err:
            self.malformed_reports += 1
            if seen is not None:
                seen.append(f"a malformed report ({err})")
            return None
        if isinstance(report, p.Event):
            self._events.append(report)
            if seen is not None:
                seen.append(f"a {report.kind.name} event")
            return None
        if seen is None:
            self.stale_replies += 1      # no request outstanding: a late reply to one that timed out
            return None
        return report

    def _check(self, reply: p.Reply, asked: str) -> p.Reply:
        if reply.status is p.Status.OK:
            return reply
        if reply.status is p.Status.OVERRIDDEN and reply.snapshot is not None:
            s = reply.snapshot
            held = ", ".join(
                f"channel {k} held {'on' if s.dip(k) else 'off'}" for k in range(s.channels) if s.dip(k) is not None)
            raise ChannelOverridden(f"{asked}: a DIP switch overrides it ({held})", where=self.name, snapshot=s)
        if reply.status is p.Status.BUSY:
            raise DeviceError(f"{asked}: refused, a boot sequence is running", where=self.name)
        raise ProtocolError(f"{asked}: refused with {reply.status.name}", where=self.name)

    def _snapshot(self, reply: p.Reply) -> p.Snapshot:
        if reply.snapshot is None:
            raise ProtocolError(f"{reply.command.name} reply carries no status", where=self.name)
        return reply.snapshot

    def _device_error(self) -> str:
        try:
            return str(self.device.error())
        except (AttributeError, OSError, ValueError):
            return "no detail"
