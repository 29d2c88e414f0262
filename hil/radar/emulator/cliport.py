"""The command UART of an emulated module, as the SDK 3.5 demo's CLI task drives it.

At power-up the firmware prints its banner between star lines and the prompt `mmwDemo:/>`. It echoes every byte it
receives (a CR as CR LF, stored as LF), completes a line at LF (or when 255 bytes have come without one, as its read
buffer fills), hands the line to the firmware model, prints each reply line ending in LF CR, and prompts again. A
halted firmware prints its `Exception: <file>, line N.` line and then nothing, echo included, until power-cycled.

This module owns the bytes, the line endings and the timing; what the firmware answers comes from one model of the
firmware (`hil.radar.firmware.FirmwareModel`), never from here.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

from hil.radar.emulator.faults import FaultState
from hil.radar.emulator.uart import PortClosed, PtyUart

PROMPT = b"mmwDemo:/>"
LINE_END = b"\n\r"               # the UART driver writes each LF as LF CR in TEXT mode
MAX_LINE_BYTES = 255             # the CLI task reads into a 256-byte buffer


def text_lines(lines: Sequence[str]) -> bytes:
    """Lines as the UART sends them: each ends in LF CR."""
    return b"".join(s.encode("latin-1", "replace") + LINE_END for s in lines)


class Reply(Protocol):
    """What the port needs of the firmware model's answer to a line."""

    @property
    def lines(self) -> Sequence[str]: ...

    @property
    def halted(self) -> bool: ...

    @property
    def data_baud(self) -> int | None: ...

    @property
    def ack_ping(self) -> bool: ...


class CliPort:
    """Serves one power-on of the CLI UART: banner, echo, replies, prompt; `serve` runs in the module's CLI thread.

    `execute` answers a line (the firmware model behind the module's lock); `on_reply` lets the module act on what
    the reply asks of the data port (re-baud, ack ping) before its text goes out.
    """

    def __init__(self, uart: PtyUart, execute: Callable[[str, int], Reply], *, banner: Sequence[str],
                 faults: FaultState, on_reply: Callable[[Reply], None]) -> None:
        self.uart = uart
        self._execute = execute
        self._banner = text_lines(banner)
        self._faults = faults
        self._on_reply = on_reply
        self.halted = threading.Event()      # set once the firmware printed an exception
        self.booted = threading.Event()      # set once the banner and the first prompt are out
        self.lines_received = 0

    def serve(self, boot_delay_s: float, *, dead: bool = False, hangs: bool = False) -> None:
        """Run until the port closes: boot, then answer lines. A dead module never speaks, a hung one stops after
        its banner, a halted one after its exception line; all of them keep swallowing input."""
        try:
            if dead:
                self._swallow()
            self.uart.pause(boot_delay_s)
            self.uart.discard_input()                   # the UART was not listening while the chip booted
            self._wait_stall()
            self.uart.send(self._banner + PROMPT)
            self.booted.set()
            if hangs:
                self._swallow()
            self._answer_lines()
        except PortClosed:
            return

    def halt(self, file: str, line: int) -> None:
        """Halt now, as a failed assert does: the exception line, then silence."""
        if not self.halted.is_set():
            self.halted.set()
            self._send(f"Exception: {file}, line {line}.".encode() + LINE_END)

    def _answer_lines(self) -> None:
        pending = bytearray()
        while True:
            data = self.uart.read(None)
            while data:
                if self.halted.is_set():
                    self._swallow()
                self._wait_stall()
                # Echo up to the end of the line (or until the read buffer is full) in one go, then answer it.
                room = MAX_LINE_BYTES - len(pending)
                ends = [i for i in (data.find(b"\n"), data.find(b"\r")) if 0 <= i < room]
                if not ends:
                    taken, data = data[:room], data[room:]
                    self._send(taken)
                    pending += taken
                    if len(pending) < MAX_LINE_BYTES:
                        continue
                else:
                    cut = min(ends)
                    taken, terminator, data = data[:cut], data[cut:cut + 1], data[cut + 1:]
                    self._send(taken + (b"\r\n" if terminator == b"\r" else b"\n"))   # CR: echoed CR LF
                    pending += taken
                line, pending = bytes(pending), bytearray()
                self._answer(line.decode("latin-1"))

    def _answer(self, line: str) -> None:
        self.lines_received += 1
        reply = self._execute(line, self.lines_received)
        self.uart.pause(self._faults.slow_cli_s)
        self._wait_stall()
        self._on_reply(reply)
        text = text_lines(reply.lines)
        if reply.halted:
            self.halted.set()
            self._send(text)
            return
        self._send(text + PROMPT)

    def _send(self, data: bytes) -> None:
        if data:
            self.uart.send(data)

    def _wait_stall(self) -> None:
        self.uart.pause(self._faults.stall_until - time.monotonic())

    def _swallow(self) -> None:
        """Read and ignore everything until the port closes (raises `PortClosed` then)."""
        while True:
            self.uart.read(None)
