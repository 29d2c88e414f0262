"""CLI port of an IWR6843 running the mmWave SDK 3.5 out-of-box demo.

One command per line at 115200 baud. The firmware echoes every byte, ends its lines with LF CR, answers `Done`,
`Error <n>`, `Ignored: ...` (then `Done`), `Skipped` or "'x' is not recognized as a CLI command", and prints
`mmwDemo:/>` when it is ready for the next line; a failed assert prints `Exception: <file>, line N.` and the firmware
halts until reset. This module knows that grammar and nothing else: it takes any pyserial port (a device path, a pty,
a URL) and never asks what is at the far end.

`RadarCli.expect(pattern, timeout_s)` works as pytest-embedded's does: on timeout the error says what was sent, what
was awaited, the last bytes received and the device. `configure(cfg)` checks the cfg with the validator first (the
one model of the firmware) and then sends it line by line, stopping at the first line the firmware refuses.
"""

from __future__ import annotations

import enum
import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import serial

from hil.errors import (
    ConfigurationError,
    DeviceDisconnected,
    DeviceError,
    DeviceTimeout,
    FirmwareHalted,
    InputError,
    ProtocolError,
)
from hil.radar.check import check_text
from hil.radar.firmware import Firmware, SensorState
from hil.radar.port import CLI_BAUD, PORT_ERRORS, open_serial, port_label
from hil.textfile import read_text

PROMPT = b"mmwDemo:/>"
MAX_LINE_BYTES = 255
EXCEPTION_RE = re.compile(rb"Exception: ([^\r\n]*), line (\d+)\.")
_PROMPT_RE = re.compile(re.escape(PROMPT))
_ERROR_RE = re.compile(r"Error (-?\d+)")
_NOT_RECOGNIZED_RE = re.compile(r"'.*' is not recognized as a CLI command")
INVALID_USAGE = "Error: Invalid usage of the CLI command"
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_KEY_VALUE_RE = re.compile(r"\s*([^:]+?)\s*:\s*(.*?)\s*")
_TRANSCRIPT_BYTES = 64 * 1024
_READ_TIMEOUT_S = 0.02


class ReplyKind(enum.Enum):
    DONE = "done"                      # the handler returned 0
    IGNORED = "ignored"                # `Ignored: ...` then `Done`: accepted, but nothing changed
    SKIPPED = "skipped"                # a `%` comment line
    EMPTY = "empty"                    # a blank line: only the prompt again
    ERROR = "error"                    # `Error <n>`
    INVALID_USAGE = "invalid_usage"    # wrong argument count: the usage line, then `Error -1`
    NOT_RECOGNIZED = "not_recognized"  # unknown command word


_OK_KINDS = frozenset({ReplyKind.DONE, ReplyKind.IGNORED, ReplyKind.SKIPPED, ReplyKind.EMPTY})


@dataclass(frozen=True)
class CliReply:
    """What the firmware answered to one line, echo and line endings stripped."""

    command: str
    lines: tuple[str, ...]
    kind: ReplyKind
    error_code: int | None = None

    @property
    def ok(self) -> bool:
        return self.kind in _OK_KINDS

    @property
    def ignored(self) -> str | None:
        """The `Ignored: ...` message, if the firmware printed one."""
        return next((line for line in self.lines if line.startswith("Ignored:")), None)

    @property
    def text(self) -> str:
        return " / ".join(self.lines) if self.lines else "(no reply)"


def classify(command: str, lines: Sequence[str]) -> CliReply:
    """Classify the reply `lines` to `command`; a reply outside the firmware's grammar is a `ValueError`."""
    lines = tuple(lines)
    if not lines:
        return CliReply(command, lines, ReplyKind.EMPTY)
    last = lines[-1]
    if m := _ERROR_RE.fullmatch(last):
        kind = ReplyKind.INVALID_USAGE if INVALID_USAGE in lines else ReplyKind.ERROR
        return CliReply(command, lines, kind, int(m.group(1)))
    if last == "Done":
        ignored = any(line.startswith("Ignored:") for line in lines)
        return CliReply(command, lines, ReplyKind.IGNORED if ignored else ReplyKind.DONE)
    if last == "Skipped":
        return CliReply(command, lines, ReplyKind.SKIPPED)
    if _NOT_RECOGNIZED_RE.fullmatch(last):
        return CliReply(command, lines, ReplyKind.NOT_RECOGNIZED)
    raise ValueError(f"a reply outside the CLI's grammar: {lines!r}")


class CommandRefused(DeviceError):
    """The firmware refused a command (`Error n`, invalid usage, not recognized, or an `Ignored:` that matters)."""

    def __init__(self, message: str, *, where: str, reply: CliReply, line: int | None = None) -> None:
        super().__init__(message, where=where)
        self.reply = reply
        self.line = line


@dataclass(frozen=True)
class DemoStatus:
    """What `queryDemoStatus` reports."""

    sensor_state: SensorState
    data_baud: int

    @property
    def state_name(self) -> str:
        return self.sensor_state.name

    @property
    def started(self) -> bool:
        return self.sensor_state is SensorState.STARTED


@dataclass(frozen=True)
class VersionInfo:
    """What `version` prints: `Key : value` lines (platform, SDK version, RF firmware, ...)."""

    fields: dict[str, str] = field(default_factory=dict)

    @property
    def platform(self) -> str | None:
        return self.fields.get("Platform")

    @property
    def sdk_version(self) -> str | None:
        return next((v for k, v in self.fields.items() if k.lower().startswith("mmwave sdk")), None)


class RadarCli:
    """Driver of one radar's CLI port: `command`, `configure`, `start`/`stop`/`restart`, `version`, `status`,
    `set_data_baud`. Not for concurrent use from several threads (a lock keeps one command on the wire at a time).

    `port` is a device path or pyserial URL (opened here, closed by `close`) or an open pyserial port (left open).
    `label` names the device in errors ("slot 3 CLI"); the port is appended. `log_path` keeps a full transcript.
    """

    def __init__(self, port: str | serial.SerialBase, *, label: str = "radar CLI", baud: int = CLI_BAUD,
                 timeout_s: float = 2.0, start_timeout_s: float = 5.0,
                 firmware: Firmware | str = Firmware.XWR64XX_AOP,
                 log_path: str | Path | None = None) -> None:
        self.name = port_label(label, port)
        self.timeout_s = timeout_s
        self.start_timeout_s = start_timeout_s
        self.firmware = Firmware(firmware)   # the image `configure` validates against
        self._owns_port = isinstance(port, str)
        self._port = open_serial(port, baud, timeout_s=_READ_TIMEOUT_S, name=self.name) if isinstance(port, str) else port
        if not self._owns_port:
            self._port.timeout = _READ_TIMEOUT_S
        self._rx = bytearray()               # received, not yet consumed by `expect`
        self.transcript = bytearray()        # the last bytes received, for error messages
        self._log = open(log_path, "ab") if log_path else None
        self.log_path = str(log_path) if log_path else None
        self._lock = threading.RLock()
        self._last_sent: str | None = None
        self.halted: str | None = None       # the Exception line, once the firmware printed one
        self._synced = False

    # --- the transport -------------------------------------------------------------------------------------------

    def close(self) -> None:
        if self._owns_port:
            self._port.close()
        if self._log:
            self._log.close()
            self._log = None

    def __enter__(self) -> RadarCli:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, data: bytes) -> None:
        """Send raw bytes."""
        try:
            self._port.write(data)
            self._port.flush()
        except serial.SerialTimeoutException:
            raise DeviceTimeout(f"could not send {data!r}: the port does not drain", where=self.name) from None
        except PORT_ERRORS as err:
            raise self._disconnected(err) from None
        if self._log:
            self._log.write(b">>> " + data)
            self._log.flush()

    def _read_some(self) -> bytes:
        try:
            data = self._port.read(self._port.in_waiting or 1)
        except PORT_ERRORS as err:
            raise self._disconnected(err) from None
        if data:
            self._rx += data
            self.transcript += data
            if len(self.transcript) > _TRANSCRIPT_BYTES:
                del self.transcript[:-_TRANSCRIPT_BYTES]
            if self._log:
                self._log.write(data)
                self._log.flush()
        return data

    def _take_unasked(self) -> None:
        """Take in whatever has arrived unasked (a late reply, a banner, an exception) before a new line goes out:
        an exception line halts; complete lines are dropped; a partial last line stays, as it may be the start of
        an exception line still arriving."""
        try:
            waiting = self._port.in_waiting
        except PORT_ERRORS as err:
            raise self._disconnected(err) from None
        if waiting:
            self._read_some()
        self._check_halt(self._rx)
        del self._rx[:max(self._rx.rfind(b"\n"), self._rx.rfind(b"\r")) + 1]

    def _disconnected(self, err: BaseException) -> DeviceDisconnected:
        sent = f"; last sent {self._last_sent!r}" if self._last_sent is not None else ""
        return DeviceDisconnected(f"the port went away ({err}){sent}", where=self.name)

    def expect(self, pattern: bytes | str | re.Pattern | list[bytes | str | re.Pattern]
               | tuple[bytes | str | re.Pattern, ...], timeout_s: float | None = None) -> re.Match:
        """Read until the regular expression `pattern` (or the earliest-matching of several) matches; consume the
        bytes up to the match's end and return the match. On timeout a `DeviceTimeout` says what was sent, what was
        awaited and the last bytes received."""
        patterns = [_compile(p) for p in (pattern if isinstance(pattern, (list, tuple)) else [pattern])]
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        while True:
            seen = bytes(self._rx)
            found = [m for m in (p.search(seen) for p in patterns) if m]
            if found:
                m = min(found, key=lambda m: m.start())
                del self._rx[:m.end()]
                return m
            if time.monotonic() >= deadline:
                raise self._timeout(patterns, timeout_s)
            self._read_some()

    def expect_exact(self, literal: bytes | str | list[bytes | str] | tuple[bytes | str, ...],
                     timeout_s: float | None = None) -> re.Match:
        """`expect` for literal text."""
        literals = literal if isinstance(literal, (list, tuple)) else [literal]
        return self.expect([re.compile(re.escape(x.encode() if isinstance(x, str) else x)) for x in literals],
                           timeout_s)

    def _timeout(self, patterns: list[re.Pattern], timeout_s: float) -> DeviceTimeout:
        awaited = " or ".join(repr(_describe(p)) for p in patterns)
        sent = f"sent {self._last_sent!r}, " if self._last_sent is not None else ""
        log = f" (full log: {self.log_path})" if self.log_path else ""
        return DeviceTimeout(f"{sent}waited {timeout_s:.1f} s for {awaited}; last bytes: "
                             f"{bytes(self.transcript[-160:])!r}{log}", where=self.name)

    # --- the command grammar -------------------------------------------------------------------------------------

    def sync(self, timeout_s: float | None = None) -> None:
        """Make sure the firmware sits at its prompt: take in what came unasked, send a bare LF (the firmware
        answers a blank line with a fresh prompt) and wait for the prompt."""
        with self._lock:
            self._take_unasked()
            self._last_sent = ""
            self.write(b"\n")
            self._await_prompt(timeout_s)
            self._synced = True

    def command(self, line: str, *, timeout_s: float | None = None, check: bool = True) -> CliReply:
        """Send one line and classify the reply. With `check`, a refusal raises `CommandRefused`.
        A halted firmware raises `FirmwareHalted`; a reply outside the grammar, a `ProtocolError`."""
        line = line.strip(" ")
        if "\n" in line or "\r" in line:
            raise InputError(f"one CLI line at a time, got {line!r}")
        if len(line.encode("latin-1", "replace")) > MAX_LINE_BYTES:
            raise InputError(f"{line[:40]!r}...: longer than the CLI's {MAX_LINE_BYTES}-byte line")
        with self._lock:
            if self.halted:
                raise FirmwareHalted(f"halted earlier ({self.halted}); power-cycle the module", where=self.name)
            if not self._synced:
                self.sync()
            self._take_unasked()
            self._last_sent = line
            sent = line.encode("latin-1", "replace")
            self.write(sent + b"\n")
            deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
            # the echo first: a prompt left over from before (a late banner, say) must not end this reply
            m = self.expect([re.compile(re.escape(sent) + rb"\r?\n\r?"), EXCEPTION_RE], timeout_s)
            if m.re is EXCEPTION_RE:
                self._check_halt(m.group(0))
            text = self._await_prompt(max(0.0, deadline - time.monotonic()))
        reply = self._parse(line, text)
        if check and not reply.ok:
            raise CommandRefused(f"{line!r} refused: {reply.text}", where=self.name, reply=reply)
        return reply

    def _await_prompt(self, timeout_s: float | None) -> bytes:
        """The bytes before the next prompt; an exception line instead means the firmware halted."""
        m = self.expect([_PROMPT_RE, EXCEPTION_RE], timeout_s)
        if m.re is EXCEPTION_RE:
            self._check_halt(m.group(0))
        return m.string[:m.start()]

    def _check_halt(self, data: bytes | bytearray) -> None:
        m = EXCEPTION_RE.search(data)
        if m:
            self.halted = m.group(0).decode("latin-1")
            sent = f"sent {self._last_sent!r}; " if self._last_sent else ""
            raise FirmwareHalted(f"{sent}the firmware halted: {self.halted!r} (power-cycle the module)",
                                 where=self.name)

    def _parse(self, line: str, text: bytes) -> CliReply:
        lines = [s.strip() for s in re.split(r"[\r\n]+", text.decode("latin-1"))]
        lines = [s for s in lines if s]
        try:
            return classify(line, lines)
        except ValueError as err:
            raise ProtocolError(f"sent {line!r}: {err}", where=self.name) from None

    # --- what the demo offers --------------------------------------------------------------------------------------

    def configure(self, cfg: str | Path, *, source: str | None = None) -> list[CliReply]:
        """Validate `cfg` (its text, or a path) with the validator, refuse it with a `ConfigurationError` listing the
        findings, else send it line by line (comments and blank lines are not sent) and stop at the first line the
        firmware refuses with a `CommandRefused` naming the line number, the command and the reply. A command the
        image does not know is let through only where the validator called it harmless (a warning at that line, such
        as `bpmCfg` on the AOP image). Returns every reply, so `Ignored:` lines can be looked at."""
        text, source = _cfg_text(cfg, source)
        result = check_text(text, firmware=self.firmware, source=source)   # the one model of the firmware
        if not result.accepted:
            findings = "; ".join(f"line {f.line}: {f.command}: {f.message}" if f.line else f"{f.command}: {f.message}"
                                 for f in result.errors)
            raise ConfigurationError(f"not sent to {self.name}: {len(result.errors)} finding(s): {findings}",
                                     where=source)
        harmless = {f.line for f in result.warnings if f.line is not None}
        replies = []
        for number, raw in enumerate(_LINE_BREAK.split(text), 1):   # numbered as the validator numbers them
            line = raw.strip(" ")
            if not line or line.startswith("%"):
                continue
            reply = self.command(line, check=False, timeout_s=self._timeout_for(line))
            replies.append(reply)
            if not reply.ok and not (reply.kind is ReplyKind.NOT_RECOGNIZED and number in harmless):
                raise CommandRefused(f"{source}:{number}: {line!r} refused: {reply.text}", where=self.name,
                                     reply=reply, line=number)
        return replies

    def start(self) -> CliReply:
        """`sensorStart`: apply the configuration sent since the last stop and start."""
        return self.command("sensorStart", timeout_s=self.start_timeout_s)

    def restart(self) -> CliReply:
        """`sensorStart 0`: start again with the configuration in force (nothing may have been sent since the stop)."""
        return self.command("sensorStart 0", timeout_s=self.start_timeout_s)

    def stop(self) -> CliReply:
        """`sensorStop` (an already stopped sensor answers `Ignored: ...` then `Done`, which is fine)."""
        return self.command("sensorStop")

    def version(self) -> VersionInfo:
        reply = self.command("version")
        fields = {}
        for line in reply.lines[:-1]:
            if m := _KEY_VALUE_RE.fullmatch(line):
                fields[m.group(1)] = m.group(2)
        return VersionInfo(fields)

    def status(self) -> DemoStatus:
        """`queryDemoStatus`: the sensor state and the data port's baud."""
        reply = self.command("queryDemoStatus")
        values = {}
        for line in reply.lines:
            if m := _KEY_VALUE_RE.fullmatch(line):
                values[m.group(1).lower()] = m.group(2)
        try:
            return DemoStatus(SensorState(int(values["sensor state"])), int(values["data port baud rate"]))
        except (KeyError, ValueError):
            raise ProtocolError(f"queryDemoStatus: no 'Sensor State' / 'Data port baud rate' in {reply.text!r}",
                                where=self.name) from None

    def set_data_baud(self, baud: int, *, ack_ping: bool = True) -> CliReply:
        """`configDataPort <baud> <ackPing>`: the firmware re-opens its data UART at `baud` and, with `ack_ping`,
        sends 16 x 0xFF on it. Switch the host's data port first (`FrameReader.set_baud`), then call this, so the
        ping arrives at the new rate. An `Ignored:` reply (bad baud, sensor running) is a refusal here."""
        reply = self.command(f"configDataPort {int(baud)} {1 if ack_ping else 0}")
        if reply.kind is ReplyKind.IGNORED:
            raise CommandRefused(f"data baud not changed: {reply.ignored}", where=self.name, reply=reply)
        return reply

    def _timeout_for(self, line: str) -> float:
        return self.start_timeout_s if line.split()[0] == "sensorStart" else self.timeout_s


def _cfg_text(cfg: str | Path, source: str | None) -> tuple[str, str]:
    """The text of a cfg given as text or as a path, and the name findings cite."""
    if isinstance(cfg, Path) or ("\n" not in cfg and (cfg.endswith(".cfg") or _is_file(cfg))):
        return read_text(cfg, "cfg"), source or str(cfg)
    return cfg, source or "<cfg>"


def _is_file(name: str) -> bool:
    try:
        return Path(name).is_file()
    except (OSError, ValueError):
        return False


def _compile(pattern: bytes | str | re.Pattern) -> re.Pattern:
    """A bytes regex for `pattern` (a str or bytes is a regular expression, as in pytest-embedded's `expect`)."""
    if isinstance(pattern, re.Pattern):
        return pattern if isinstance(pattern.pattern, bytes) else re.compile(pattern.pattern.encode(), pattern.flags & ~re.UNICODE)
    return re.compile(pattern.encode() if isinstance(pattern, str) else pattern)


def _describe(pattern: re.Pattern) -> str:
    """The literal a pattern stands for, or the regex itself."""
    literal = re.sub(rb"\\(.)", rb"\1", pattern.pattern)
    return (literal if re.escape(literal) == pattern.pattern else pattern.pattern).decode("latin-1")
