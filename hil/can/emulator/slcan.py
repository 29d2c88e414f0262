"""An emulated USB-CAN adapter speaking slcan (Lawicel) on a real pseudo-terminal, attached to an `EmulatedBus`.

`path` is the pty's device (raw mode); python-can's own backend opens it unchanged:
`can.Bus(interface="slcan", channel=adapter.path, bitrate=500000)`. ASCII commands end with CR; the adapter answers
CR for OK and BEL (0x07) for an error. It knows: `S0`-`S8` bit rate (10k, 20k, 50k, 100k, 125k, 250k, 500k,
800k, 1M; python-can sends `S7` for 750k, taken as 800k as CANable firmware does), `sxxyy` BTR registers, `O` open,
`L` open listen-only, `C` close, `V` version (`V1013`), `v` firmware detail, `N` serial (`NE55A`), `F` status flags
(`Fxx`), `Z0`/`Z1` timestamps, `M`/`m` acceptance code/mask (accepted, no filtering), `t`/`T`/`r`/`R` frames
(answered `z`/`Z`). Received frames come in the same syntax, with 4 hex digits of ms when timestamps are on.
Errors (BEL): an unknown command, a malformed frame, a bit rate while open, a frame while closed or listen-only,
`O` before a bit rate, `C` while closed, `F` while closed, a line over 64 characters.

A bit rate other than the bus's own puts the adapter's frames nowhere and shows a bus error in `F` (as a real
adapter on a wrongly clocked bus sees only error frames). Fault hooks: `unplug()` (the port vanishes), `refuse_all`
(every command answered BEL), and the bus's taps on this adapter's port (`port_name`).
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections import deque

import can

from hil.can.emulator.bus import EmulatedBus

BITRATE_CODES = {"S0": 10_000, "S1": 20_000, "S2": 50_000, "S3": 100_000, "S4": 125_000, "S5": 250_000,
                 "S6": 500_000, "S7": 800_000, "S8": 1_000_000}
OK = b"\r"
BEL = b"\x07"
MAX_LINE = 64
#: Command lines the adapter remembers (the latest): a host sends a demand pair every few milliseconds for hours.
COMMAND_HISTORY = 1000

FLAG_RX_FULL = 0x01
FLAG_TX_FULL = 0x02
FLAG_ERROR_WARNING = 0x04
FLAG_OVERRUN = 0x08
FLAG_ERROR_PASSIVE = 0x20
FLAG_BUS_ERROR = 0x80


class SlcanAdapter:
    """One emulated Lawicel adapter (a CANable with slcan firmware, say) on a pty."""

    def __init__(self, bus: EmulatedBus, port_name: str = "slcan", serial: str = "E55A",
                 version: str = "1013") -> None:
        self.bus = bus
        self.port_name = port_name
        self.serial = serial
        self.version = version
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.port = bus.attach(port_name)
        self.bitrate: int | None = None
        self.is_open = False
        self.listen_only = False
        self.timestamps = False
        self.refuse_all = False
        self.plugged = True
        self.commands: deque[str] = deque(maxlen=COMMAND_HISTORY)   # the latest command lines received
        self._flags = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._read_host, name=f"slcan-{port_name}-rx", daemon=True),
                         threading.Thread(target=self._forward_bus, name=f"slcan-{port_name}-tx", daemon=True)]
        for t in self._threads:
            t.start()

    # ---- fault hooks -----------------------------------------------------------------------------------------

    def unplug(self) -> None:
        """The adapter is pulled out: its port vanishes (the host's reads and writes fail) and it leaves the bus."""
        with self._lock:
            if not self.plugged:
                return
            self.plugged = False
            self.is_open = False
        self._stop.set()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.port.shutdown()

    def close(self) -> None:
        self.unplug()
        for t in self._threads:
            t.join(timeout=1.0)

    # ---- the host's side ---------------------------------------------------------------------------------------

    def _read_host(self) -> None:
        line = bytearray()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if not ready:
                    continue
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            if not chunk:
                continue
            for byte in chunk:
                if byte == 0x0D:
                    self._answer(self._command(bytes(line)))
                    line.clear()
                elif byte == 0x0A and not line:
                    continue
                else:
                    line.append(byte)
                    if len(line) > 4 * MAX_LINE:
                        line.clear()
                        self._answer(BEL)

    def _answer(self, reply: bytes) -> None:
        with self._lock:
            if not self.plugged:
                return
            try:
                os.write(self._master, reply)
            except BlockingIOError:
                self._flags |= FLAG_OVERRUN
            except OSError:
                pass

    def _command(self, raw: bytes) -> bytes:
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            return BEL
        self.commands.append(text)
        if self.refuse_all or not text or len(text) > MAX_LINE:
            return BEL
        c = text[0]
        if c in "tTrR":
            return self._frame(text)
        if text in BITRATE_CODES or (c == "s" and len(text) == 5 and _is_hex(text[1:])):
            if self.is_open:
                return BEL
            self.bitrate = BITRATE_CODES.get(text, 0)
            return OK
        if text in ("O", "L"):
            if self.is_open or self.bitrate is None:
                return BEL
            self.is_open, self.listen_only = True, text == "L"
            self.port.recover()                 # opening re-initialises the controller (bus-off cleared)
            self._flags = 0
            return OK
        if text == "C":
            if not self.is_open:
                return BEL
            self.is_open = False
            return OK
        if text == "V":
            return f"V{self.version}\r".encode()
        if text == "v":
            return b"vSTM32F042\r"
        if text == "N":
            return f"N{self.serial}\r".encode()
        if text == "F":
            if not self.is_open:
                return BEL
            flags = self._status_flags()
            self._flags &= ~FLAG_OVERRUN
            return f"F{flags:02X}\r".encode()
        if text in ("Z0", "Z1"):
            self.timestamps = text == "Z1"
            return OK
        if c in "Mm" and len(text) == 9 and _is_hex(text[1:]):
            return OK
        return BEL

    def _status_flags(self) -> int:
        flags = self._flags
        counters = self.port.counters
        if counters.tec >= 96 or counters.rec >= 96:
            flags |= FLAG_ERROR_WARNING
        if counters.tec >= 128 or counters.rec >= 128:
            flags |= FLAG_ERROR_PASSIVE
        if counters.bus_off or self.bitrate != self.bus.bitrate:
            flags |= FLAG_BUS_ERROR
        return flags

    def _frame(self, text: str) -> bytes:
        msg = parse_frame(text)
        if msg is None or not self.is_open or self.listen_only:
            return BEL
        if self.bitrate != self.bus.bitrate:
            self._flags |= FLAG_BUS_ERROR
            return b"z\r" if text[0] in "tr" else b"Z\r"      # queued, never acknowledged on the wire
        try:
            self.port.send(msg)
        except can.CanOperationError:
            return BEL
        return b"z\r" if text[0] in "tr" else b"Z\r"

    # ---- the bus's side ----------------------------------------------------------------------------------------

    def _forward_bus(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.port.recv(timeout=0.05)
            except can.CanError:
                return
            if msg is None or not self.is_open or self.bitrate != self.bus.bitrate:
                continue
            line = format_frame(msg)
            if self.timestamps:
                line += f"{int(msg.timestamp * 1000) % 60000:04X}"
            self._answer(line.encode() + OK)


def parse_frame(text: str) -> can.Message | None:
    """An slcan frame command (`t1230`, `T123456788...`, `r1238`, `R...`), or None if it is malformed."""
    c = text[:1]
    if not c or c not in "tTrR":
        return None
    width = 3 if c in "tr" else 8
    if len(text) < 1 + width + 1 or not _is_hex(text[1:1 + width]) or text[1 + width] not in "0123456789":
        return None
    ident = int(text[1:1 + width], 16)
    if ident > (0x7FF if width == 3 else 0x1FFFFFFF):
        return None
    dlc = int(text[1 + width])
    if dlc > 8:
        return None
    body = text[2 + width:]
    if c in "rR":
        if body:
            return None
        return can.Message(arbitration_id=ident, is_extended_id=width == 8, is_remote_frame=True, dlc=dlc)
    if len(body) != 2 * dlc or (body and not _is_hex(body)):
        return None
    return can.Message(arbitration_id=ident, is_extended_id=width == 8, data=bytes.fromhex(body))


def format_frame(msg: can.Message) -> str:
    if msg.is_remote_frame:
        return (f"R{msg.arbitration_id:08X}{msg.dlc}" if msg.is_extended_id
                else f"r{msg.arbitration_id:03X}{msg.dlc}")
    head = f"T{msg.arbitration_id:08X}" if msg.is_extended_id else f"t{msg.arbitration_id:03X}"
    return head + f"{len(msg.data)}" + bytes(msg.data).hex().upper()


def _is_hex(s: str) -> bool:
    return bool(s) and all(ch in "0123456789abcdefABCDEF" for ch in s)


def wait_closed(adapter: SlcanAdapter, timeout_s: float = 1.0) -> bool:
    """True once the host has closed the channel (tests)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not adapter.is_open:
            return True
        time.sleep(0.01)
    return False


