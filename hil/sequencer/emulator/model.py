"""The boot sequencer's MCU, emulated, behind hidapi's `hid.device` interface.

`SequencerEmulator` models the ATmega32u4 firmware: six (up to eight) GPIO lines, each driving one module's opto
switch through a DIP switch that can force the channel on or off; power-good that rises a rail's rise time after
the switch closes (or never, as an injected fault) and a power-good timeout that opens the switch again; over-current;
the boot sequence with its dwell; unsolicited events on every change. It speaks `hil.sequencer.protocol` and runs in
its own thread, so time passes for it as for real firmware.

hidapi cannot see a virtual device on machines without /dev/uhid, so the emulator hands out handles instead:
`emulator.device()` returns an object with `hid.device`'s methods (`open`, `open_path`, `write`, `read`, `close`,
the report and string calls), and the rig gives that factory to the driver where the bench gives `hid.device`. Switch changes are reported,
in order and from a thread of their own (so no lock of the emulator is held), to `on_power(channel, on)`: that is how
the emulated rig powers the emulated radar modules.

Its control pipe (`control`, and the handles' `get_input_report` & co.) answers what the firmware answers
(`hil.sequencer.emulator.control`): the Halt feature of the two interrupt endpoints (a halted OUT endpoint fails writes, a
halted IN endpoint holds the reports until it is cleared; the firmware's queue holds 24, the model does not bound
it), GET_REPORT(Input) and SET_REPORT(Output). Its VID:PID are the board file's unless given.

Faults for tests (`inject`): `silent` (stops answering, as a hung MCU), `stale` (sends the previous reply again before
each reply), `garbage` (a malformed report before each reply), `no_power_good` / `over_current` (on a channel;
over-current acts on a rail that is up, as a switch's current limit pulls it down).
"""

from __future__ import annotations

import errno
import heapq
import itertools
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from hil.board import load_board
from hil.errors import InputError, ProtocolError
from hil.faults import FaultRegistry, Injected
from hil.sequencer import protocol as p
from hil.sequencer.emulator import control as c
from hil.sequencer.emulator.handle import HidHandle

DEFAULT_SERIAL = "RING-SEQ-0001"
MANUFACTURER = "radar-ring"
PRODUCT = "Radar ring boot sequencer"
FIRMWARE = (1, 2, 0)
GIT = "e1f0a7c3"


@dataclass
class ChannelState:
    """One of the sequencer's radar power channels."""

    driven: bool = False            # the MCU's GPIO asks for the switch closed
    dip: bool | None = None         # None: follows the MCU; True/False: the DIP switch holds it on/off
    power_good: bool = False        # the module's rail is up (lags the switch by the rail's rise time)
    fault: p.Fault = p.Fault.NONE
    no_power_good: bool = False     # injected: the rail never comes up
    powered_since: float | None = None

    @property
    def powered(self) -> bool:
        """The opto switch is closed: 5 V on the module."""
        return self.dip if self.dip is not None else self.driven


class SequencerEmulator:
    """The MCU and its channels; `device()` makes `hid.device`-like handles onto it."""

    def __init__(
        self,
        channels: int = 6,
        *,
        vid: int | None = None,
        pid: int | None = None,
        serial: str = DEFAULT_SERIAL,
        path: bytes = b"emulated-sequencer",
        on_power: Callable[[int, bool], None] | None = None,
        pgood_delay_s: float = 0.01,
        pgood_timeout_s: float = p.POWER_GOOD_TIMEOUT_MS / 1000,
        reply_delay_s: float = 0.001,
    ) -> None:
        if not 1 <= channels <= p.MAX_CHANNELS:
            raise ValueError(f"channels must be 1..{p.MAX_CHANNELS}, got {channels}")
        if vid is None or pid is None:
            board_id = load_board().sequencer.id
            vid, pid = board_id.vid if vid is None else vid, board_id.pid if pid is None else pid
        self.vid, self.pid, self.serial, self.path = vid, pid, serial, path
        self.n = channels
        self.on_power = on_power
        self.pgood_delay_s = pgood_delay_s
        self.pgood_timeout_s = pgood_timeout_s
        self.reply_delay_s = reply_delay_s
        self.channels = [ChannelState() for _ in range(channels)]
        self.faults: set[str] = set()                     # the MCU's own bugs, on until cleared
        self.fault_registry = FaultRegistry("sequencer model", {
            **{name: partial(self._mcu_fault, name) for name in ("silent", "stale", "garbage")},
            "no_power_good": self._no_power_good, "over_current": self._over_current})
        self.log: list[tuple[float, int, bool]] = []      # (monotonic t, channel, switch on) for every switch edge
        self._lock = threading.RLock()
        self._wake = threading.Condition(self._lock)
        self._requests: list[bytes] = []
        self.halted: set[int] = set()                     # endpoints whose Halt feature the host set
        self._held: list[bytes] = []                      # reports waiting for the halted IN endpoint
        self._timers: list[tuple[float, int, Callable[[], None]]] = []
        self._timer_ids = itertools.count()
        self._handles: set[EmulatedHidDevice] = set()
        self._event_seq = 0
        self._bad_reports = 0
        self._last_reply: bytes | None = None
        self._sequence: tuple[list[int], int] | None = None   # (channels still to power, dwell_ms)
        self._sequence_gen = 0
        self._usb_powered = True
        self._booted_at = time.monotonic()
        self._closed = False
        self._notices: queue.Queue[tuple[int, bool] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="sequencer-emulator", daemon=True)
        self._notifier = threading.Thread(target=self._notify, name="sequencer-power", daemon=True)
        self._thread.start()
        self._notifier.start()

    # -- the host side ---------------------------------------------------------------------------------------

    def device(self) -> EmulatedHidDevice:
        """A new, unopened handle: the emulated counterpart of `hid.device()`."""
        return EmulatedHidDevice(self)

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        """What `hid.enumerate` would list for this device (nothing while it has no USB power)."""
        if not self._usb_powered or vendor_id not in (0, self.vid) or product_id not in (0, self.pid):
            return []
        return [{"path": self.path, "vendor_id": self.vid, "product_id": self.pid, "serial_number": self.serial,
                 "release_number": 0x0100, "manufacturer_string": MANUFACTURER, "product_string": PRODUCT,
                 "usage_page": 0xFF60, "usage": 0x61, "interface_number": 2}]

    # -- the bench side: switches, faults, power -------------------------------------------------------------

    def set_dip(self, channel: int, state: bool | None) -> None:
        """Set channel `channel`'s DIP switch: True forces on, False forces off, None lets the MCU drive it."""
        with self._lock:
            self.channels[channel].dip = state
            self._event(p.EventKind.DIP, channel)
            self._settle(channel)

    def inject(self, name: str, /, **params: Any) -> Injected:
        """Inject `silent`, `stale`, `garbage` (the MCU's own bugs) or `no_power_good`, `over_current` (on a
        `channel=`: board faults)."""
        return self.fault_registry.inject(name, **params)

    def clear(self) -> None:
        """Lift every fault: the MCU answers again, every rail's power-good works."""
        with self._lock:
            self.faults.clear()
            for ch in self.channels:
                ch.no_power_good = False

    def _mcu_fault(self, name: str) -> None:
        with self._lock:
            self.faults.add(name)

    def _channel(self, channel: int) -> ChannelState:
        if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel < len(self.channels):
            raise InputError(f"channel {channel!r}: the sequencer has channels 0..{len(self.channels) - 1}",
                             path=self.fault_registry.where)
        return self.channels[channel]

    def _no_power_good(self, channel: int) -> None:
        ch = self._channel(channel)
        with self._lock:
            ch.no_power_good = True

    def _over_current(self, channel: int) -> None:
        ch = self._channel(channel)
        with self._lock:
            if ch.powered and ch.power_good:     # the switch's current limit pulls a live rail down
                self._trip(channel, p.Fault.OVER_CURRENT)

    def usb_power(self, on: bool) -> None:
        """The MCU's own supply (its hub port's VBUS): off resets it, every channel opens, open handles fail."""
        with self._lock:
            if on == self._usb_powered:
                return
            self._usb_powered = on
            if not on:
                for handle in list(self._handles):
                    handle._lost()
                self._handles.clear()
                self._requests.clear()
                self._timers.clear()
                self._sequence = None
                self.halted.clear()
                self._held.clear()
                for k, ch in enumerate(self.channels):
                    ch.driven, ch.fault = False, p.Fault.NONE
                    self._settle(k)
            else:
                self._booted_at = time.monotonic()
                self._bad_reports = 0
                for k in range(self.n):
                    self._settle(k)     # DIP-forced channels stay on whatever the MCU does

    def snapshot(self) -> p.Snapshot:
        with self._lock:
            bits = lambda pred: sum(1 << k for k, ch in enumerate(self.channels) if pred(ch))  # noqa: E731
            nxt = self._sequence[0][0] if self._sequence and self._sequence[0] else 0
            return p.Snapshot(
                power_mask=bits(lambda c: c.powered), drive_mask=bits(lambda c: c.driven),
                dip_on_mask=bits(lambda c: c.dip is True), dip_off_mask=bits(lambda c: c.dip is False),
                pgood_mask=bits(lambda c: c.power_good), channels=self.n,
                sequence_running=self._sequence is not None, sequence_next=nxt,
                faults=tuple(c.fault for c in self.channels),
                uptime_ms=int((time.monotonic() - self._booted_at) * 1000) & 0xFFFFFFFF,
            )

    def control(self, request_type: int, request: int, value: int, index: int,
                data_or_length: bytes | int = 0) -> bytes:
        """A control transfer (`hil.sequencer.emulator.control`): the IN stage's bytes, b"" without; a STALL raises
        `ControlStall`, no USB power ENODEV, a silent MCU ETIMEDOUT."""
        to_host = bool(request_type & c.DIR_IN)
        if to_host != isinstance(data_or_length, int) and data_or_length != 0:
            raise ValueError("an IN request takes a length, an OUT request its data")
        data = b"" if isinstance(data_or_length, int) else bytes(data_or_length)
        with self._lock:
            if not self._usb_powered:
                raise OSError(errno.ENODEV, "No such device (it may have been disconnected)")
            if "silent" in self.faults:
                raise OSError(errno.ETIMEDOUT, "Operation timed out")
            answer = self._control(request_type, request, value, index, data)
        if answer is None:
            raise c.ControlStall(c.describe(request_type, request, value, index))
        return answer[:int(data_or_length)] if to_host else b""

    def _control(self, rt: int, request: int, value: int, index: int, data: bytes) -> bytes | None:
        """The answer to one request; None: a STALL. Mirrors usb.c's `standard` and hid.c's `hid_control`."""
        kind, recipient, to_host = rt & c.TYPE_MASK, rt & c.RECIPIENT_MASK, bool(rt & c.DIR_IN)
        if kind == c.TYPE_CLASS:
            return self._class_request(rt, request, value, data) if (
                recipient == c.RECIPIENT_INTERFACE and index == c.INTERFACE) else None
        if kind != c.TYPE_STANDARD:
            return None
        if request == c.GET_DESCRIPTOR and to_host and recipient in (c.RECIPIENT_DEVICE, c.RECIPIENT_INTERFACE):
            raise NotImplementedError("the model has no descriptors: the emulated USB tree has (hil.usb.emulator.devices)")
        if request == c.SET_ADDRESS and rt == 0:
            raise NotImplementedError("the model has no USB address")
        if request == c.SET_CONFIGURATION and rt == 0 and value <= 1:
            if value != 1:
                raise NotImplementedError("the model is always configured")
            for ep in c.ENDPOINTS:
                self._restart(ep)
            self._held.clear()                            # the firmware empties its queue
            return b""
        if request == c.GET_CONFIGURATION and rt == c.DIR_IN:
            return b"\x01"
        if request == c.GET_STATUS and to_host:
            if recipient == c.RECIPIENT_DEVICE:
                return bytes(2)                           # bus powered, no remote wake-up
            if recipient == c.RECIPIENT_INTERFACE:
                return bytes(2) if index == c.INTERFACE else None
            if recipient == c.RECIPIENT_ENDPOINT:
                if index & ~0x80 == 0:
                    return bytes(2)                       # endpoint 0 is never halted
                return bytes([index in self.halted, 0]) if index in c.ENDPOINTS else None
            return None
        if request in (c.CLEAR_FEATURE, c.SET_FEATURE) and rt == c.TO_ENDPOINT and value == c.ENDPOINT_HALT:
            if index in c.ENDPOINTS:
                if request == c.SET_FEATURE:
                    self.halted.add(index)
                else:
                    self._restart(index)
                return b""
            return b"" if index & ~0x80 == 0 and request == c.CLEAR_FEATURE else None
        if request == c.GET_INTERFACE and rt == c.DIR_IN | c.RECIPIENT_INTERFACE and index == c.INTERFACE:
            return b"\x00"
        return None

    def _class_request(self, rt: int, request: int, value: int, data: bytes) -> bytes | None:
        if request == c.HID_GET_REPORT and rt == c.CLASS_IN and value == c.REPORT_INPUT << 8:
            return p.input_report(self.snapshot())
        if request == c.HID_SET_REPORT and rt == c.CLASS_OUT and value == c.REPORT_OUTPUT << 8:
            if len(data) > p.REPORT_BYTES:
                return None
            self._receive(data)                           # as if it came on the OUT endpoint
            return b""
        if request in (c.HID_SET_IDLE, c.HID_SET_PROTOCOL) and rt == c.CLASS_OUT:
            return b""
        return None

    def _restart(self, endpoint: int) -> None:
        """The Halt feature cleared: a halted IN endpoint sends what waited for it."""
        self.halted.discard(endpoint)
        if endpoint == c.EP_IN:
            held, self._held = self._held, []
            for report in held:
                self._broadcast(report)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._wake.notify_all()
        self._notices.put(None)
        self._thread.join(timeout=2)
        self._notifier.join(timeout=2)

    def wait_quiet(self, timeout_s: float = 5.0) -> bool:
        """Wait until nothing is left to happen on its own: no request waiting, no timer (power-good, sequence step)
        pending, every switch change delivered. For tests that compare states settled in time."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                quiet = not self._requests and not self._timers
            if quiet and not self._notices.unfinished_tasks:
                return True
            time.sleep(0.002)
        return False

    def wait_idle(self, timeout_s: float = 2.0) -> bool:
        """Wait until every switch change so far has reached `on_power` (for tests that look right after)."""
        deadline = time.monotonic() + timeout_s
        while self._notices.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.002)
        return not self._notices.unfinished_tasks

    # -- firmware ------------------------------------------------------------------------------------------

    def _run(self) -> None:
        with self._lock:
            while not self._closed:
                now = time.monotonic()
                if self._timers and self._timers[0][0] <= now:
                    _, _, action = heapq.heappop(self._timers)
                    action()
                    continue
                if self._requests:
                    self._serve(self._requests.pop(0))
                    continue
                timeout = self._timers[0][0] - now if self._timers else None
                self._wake.wait(timeout)

    def _notify(self) -> None:
        while (notice := self._notices.get()) is not None:
            try:
                if self.on_power is not None:
                    self.on_power(*notice)
            finally:
                self._notices.task_done()
        self._notices.task_done()

    def _after(self, delay_s: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._timers, (time.monotonic() + delay_s, next(self._timer_ids), action))
        self._wake.notify_all()

    def _receive(self, report: bytes) -> None:
        with self._lock:
            if self._usb_powered:
                self._requests.append(report)
                self._wake.notify_all()

    def _serve(self, report: bytes) -> None:
        if "silent" in self.faults or len(report) < 2:
            return
        deadline = time.monotonic() + self.reply_delay_s      # a USB frame or so; the lock is free meanwhile
        while (left := deadline - time.monotonic()) > 0:
            self._wake.wait(left)
        try:
            request = p.decode_request(report)
        except ProtocolError:
            status = p.Status.BAD_LENGTH if len(report) != p.REPORT_BYTES else p.Status.UNKNOWN_COMMAND
            self._bad_reports += 1
            self._send(bytes([report[0] | p.REPLY_FLAG, report[1], status]) + p.encode_snapshot(self.snapshot()))
            return
        status = self._execute(request)
        if request.command is p.Command.GET_VERSION and status is p.Status.OK:
            reply = p.Reply(request.command, request.seq, status, version=p.Version(
                *FIRMWARE, p.PROTOCOL_VERSION, self.n, GIT))
        elif request.command is p.Command.GET_DIAGNOSTICS:
            reply = p.Reply(request.command, request.seq, status, snapshot=self.snapshot(),
                            diagnostics=p.Diagnostics(p.ResetCause.POWER_ON, self._bad_reports & 0xFFFF, 0))
        else:
            reply = p.Reply(request.command, request.seq, status, snapshot=self.snapshot())
        self._send(p.encode_reply(reply))

    def _send(self, body: bytes) -> None:
        report = body.ljust(p.REPORT_BYTES, b"\x00")[:p.REPORT_BYTES]
        if "stale" in self.faults and self._last_reply is not None:
            self._broadcast(self._last_reply)
        if "garbage" in self.faults:
            self._broadcast(bytes([0x55, 0xAA]) + bytes(range(62)))
        self._last_reply = report
        self._broadcast(report)

    def _broadcast(self, report: bytes) -> None:
        if c.EP_IN in self.halted:
            self._held.append(report)
            return
        for handle in list(self._handles):
            handle._deliver(report)

    def _execute(self, r: p.Request) -> p.Status:
        c = p.Command
        if r.command in (c.POWER_ON, c.POWER_OFF):
            k = r.args[0]
            if k >= self.n:
                return p.Status.BAD_CHANNEL
            if self._sequence is not None:
                return p.Status.BUSY
            if self.channels[k].dip is not None:
                return p.Status.OVERRIDDEN
            self._drive(k, r.command is c.POWER_ON)
            return p.Status.OK
        if r.command is c.SET_MASK:
            mask = r.args[0]
            if mask >> self.n:
                return p.Status.BAD_CHANNEL
            if self._sequence is not None:
                self._sequence, self._sequence_gen = None, self._sequence_gen + 1
                self._event(p.EventKind.SEQUENCE_ABORTED, None)
            held = False
            for k in range(self.n):
                want = bool(mask >> k & 1)
                if self.channels[k].dip is not None:
                    held |= self.channels[k].dip != want
                else:
                    self._drive(k, want)
            return p.Status.OVERRIDDEN if held else p.Status.OK
        if r.command is c.SEQUENCE:
            mask, dwell_ms = r.args[0], int.from_bytes(r.args[1:3], "little")
            if mask >> self.n:
                return p.Status.BAD_CHANNEL
            if dwell_ms == 0:
                return p.Status.BAD_ARGUMENT
            if self._sequence is not None:
                return p.Status.BUSY
            for k in range(self.n):
                if self.channels[k].dip is None:
                    self._drive(k, False)
            order = [k for k in range(self.n) if mask >> k & 1 and self.channels[k].dip is None]
            self._sequence, self._sequence_gen = (order, dwell_ms), self._sequence_gen + 1
            gen = self._sequence_gen
            self._after(dwell_ms / 1000, lambda: self._sequence_step(gen))
            return p.Status.OK
        return p.Status.OK          # GET_STATUS, GET_VERSION, GET_DIAGNOSTICS

    def _sequence_step(self, gen: int) -> None:
        if self._sequence is None or gen != self._sequence_gen:
            return                  # aborted, or superseded by a later sequence
        order, dwell_ms = self._sequence
        if not order:
            self._sequence = None
            self._event(p.EventKind.SEQUENCE_DONE, None)
            return
        k = order.pop(0)
        self._drive(k, True)
        self._event(p.EventKind.SEQUENCE_STEP, k)
        self._after(dwell_ms / 1000, lambda: self._sequence_step(gen))

    def _drive(self, k: int, on: bool) -> None:
        ch = self.channels[k]
        if on and not ch.driven:
            ch.fault = p.Fault.NONE      # switching on again clears a latched fault
        ch.driven = on
        self._settle(k)

    def _settle(self, k: int) -> None:
        """Follow a change of drive or DIP through to the switch, power-good and the module."""
        ch = self.channels[k]
        was = ch.powered_since is not None
        if ch.powered == was:
            return
        now = time.monotonic()
        self.log.append((now, k, ch.powered))
        if ch.powered:
            ch.powered_since = now
            since = now
            if ch.no_power_good:
                self._after(self.pgood_timeout_s, lambda: self._pgood_timeout(k, since))
            else:
                self._after(self.pgood_delay_s, lambda: self._pgood_rise(k, since))
        else:
            ch.powered_since, ch.power_good = None, False
        self._event(p.EventKind.CHANNEL, k)
        self._notices.put((k, ch.powered))

    def _pgood_rise(self, k: int, since: float) -> None:
        ch = self.channels[k]
        if ch.powered_since == since and not ch.no_power_good:
            ch.power_good = True
            self._event(p.EventKind.CHANNEL, k)

    def _pgood_timeout(self, k: int, since: float) -> None:
        if self.channels[k].powered_since == since and not self.channels[k].power_good:
            self._trip(k, p.Fault.POWER_GOOD_TIMEOUT)

    def _trip(self, k: int, fault: p.Fault) -> None:
        """The firmware's protection: latch the fault and open the switch (a DIP-forced one stays closed)."""
        ch = self.channels[k]
        ch.fault, ch.driven = fault, False
        if ch.powered:
            ch.power_good = False
            self._event(p.EventKind.CHANNEL, k)
        self._settle(k)

    def _event(self, kind: p.EventKind, channel: int | None) -> None:
        if not self._usb_powered:
            return
        self._event_seq = (self._event_seq + 1) & 0xFF
        self._broadcast(p.encode_event(p.Event(self._event_seq, kind, channel, self.snapshot())))


class EmulatedHidDevice(HidHandle):
    """A handle onto the emulated MCU with `hid.device`'s methods and failure modes (`hil.sequencer.emulator.handle`)."""

    _mcu: SequencerEmulator

    def _present(self) -> bool:
        return self._mcu._usb_powered

    def _matches(self, vendor_id: int, product_id: int, serial_number: str | None) -> bool:
        m = self._mcu
        return vendor_id in (0, m.vid) and product_id in (0, m.pid) and serial_number in (None, m.serial)

    def _send(self, report: bytes) -> str | None:
        if c.EP_OUT in self._mcu.halted:
            return "Pipe error"
        self._mcu._receive(report)
        return None

    def _strings(self) -> tuple[str, str, str]:
        return MANUFACTURER, PRODUCT, self._mcu.serial
