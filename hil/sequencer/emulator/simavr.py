"""The boot sequencer's own firmware, run under simavr, behind hidapi's `hid.device` interface.

`FirmwareSequencer` starts the harness (`firmware/sequencer/build/harness`, a libsimavr program) on the firmware's
`.elf` and speaks its framing over the harness's stdin/stdout. The harness runs the ATmega32u4, models the board
around it (opto switches, DIP switches, power-good, VBUS) and acts as the USB host: it enumerates the firmware when
it attaches, then polls its interrupt IN endpoint and sends OUT reports, one transaction each per 1 ms frame.

It offers what `SequencerEmulator` offers, so the emulated rig and the tests take either: `device()` makes handles
with `hid.device`'s methods (the factory `Sequencer.open` takes), `enumerate()`, `set_dip`, `inject`
(`no_power_good`, `over_current`: board faults; `hang`: the MCU stops in a loop with interrupts off, which only its
watchdog ends), `clear`, `usb_power`, `reset`, `snapshot`, `wait_idle`, `on_power(channel, on)` for every
switch edge, `log` (switch edges with their simulated time). The model's firmware faults (`silent`, `stale`,
`garbage`) are not faults this firmware has: `inject` refuses them with `UnsupportedFault`.

Also: `descriptors` (what enumeration read: device, configuration, HID report and string descriptors, as pyusb
would read them), `enumeration` (simulated and wall time), `gpio` (every output pin change, in simulated cycles),
`resets` (each reset's MCUSR), `advance(ms)` (wait until that much simulated time has passed), `control(...)` (a
control transfer from the harness's host, `hil.sequencer.emulator.control`), `pipe_writes` (the firmware's writes that
stall, unstall or reset an endpoint: simavr models neither data toggles nor endpoint resets, so these show that
the firmware asked for them). VID:PID are the firmware's own, as it enumerated; given ones must match them.

`speed`: 1.0 keeps simulated time in step with the wall clock (as the board runs; the rig uses it), a larger
factor runs that much faster at most, 0 as fast as the host allows.
"""

from __future__ import annotations

import errno
import queue
import struct
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from hil.errors import DeviceError, InputError
from hil.faults import FaultRegistry, Injected
from hil.sequencer import protocol as p
from hil.sequencer.emulator import control as c
from hil.sequencer.emulator.handle import HidHandle

FIRMWARE_DIR = Path(__file__).resolve().parents[3] / "firmware" / "sequencer"
BUILD_DIR = FIRMWARE_DIR / "build"
ELF = BUILD_DIR / "sequencer.elf"
HARNESS = BUILD_DIR / "harness"
F_CPU = 16_000_000
DEFAULT_PATH = b"firmware-sequencer"
_DIP = {None: 0, True: 1, False: 2}
_FAULTS = {"no_power_good": 1, "over_current": 2}
_WRITE_FAILED = {1: "No such device", 3: "Pipe error"}    # the harness's 'W' statuses, in libusb's words
_REGISTERS = {"C": "UECONX", "R": "UERST"}
_HARNESS_OUT_BYTES = 248                                   # the most OUT data one harness message carries


class UnsupportedFault(InputError):
    """A fault of the Python model that the real firmware does not have."""


def unavailable() -> str | None:
    """Why the firmware cannot run here (None: it can): the reason a test skips with."""
    for path, what in ((ELF, "the firmware"), (HARNESS, "the simavr harness")):
        if not path.is_file():
            return f"{what} is not built ({path.relative_to(FIRMWARE_DIR.parents[1])} missing): run `make firmware`"
    return None


@dataclass(frozen=True)
class Descriptors:
    """The firmware's descriptors as enumeration read them."""

    device: bytes
    configuration: bytes
    hid_report: bytes
    strings: dict[int, str] = field(default_factory=dict)     # index -> text (0 absent: it holds the LANGID)
    langid: int = 0


@dataclass(frozen=True)
class Enumeration:
    cycles: int          # simulated: USB reset to SET_CONFIGURATION and the report descriptor
    wall_s: float

    @property
    def simulated_s(self) -> float:
        return self.cycles / F_CPU


def _string(raw: bytes) -> str:
    return raw[2:raw[0]].decode("utf-16-le", "replace") if len(raw) >= 2 else ""


class FirmwareSequencer:
    """The firmware on a simulated ATmega32u4 and board; `device()` makes `hid.device`-like handles onto it."""

    def __init__(
        self,
        channels: int = 6,
        *,
        vid: int | None = None,
        pid: int | None = None,
        serial: str = "RING-SEQ-0001",
        path: bytes = DEFAULT_PATH,
        on_power: Callable[[int, bool], None] | None = None,
        pgood_delay_s: float = 0.01,
        speed: float = 1.0,
        elf: Path | None = None,
        harness: Path | None = None,
        start_timeout_s: float = 10.0,
    ) -> None:
        reason = unavailable() if elf is None and harness is None else None
        if reason:
            raise DeviceError(reason, where="firmware sequencer")
        self.n = channels
        self.serial, self.path = serial, path
        self.vid = self.pid = 0                                 # the firmware's own, once it enumerated
        self.on_power = on_power
        self.speed = speed
        self.fault_registry = FaultRegistry("sequencer firmware", {
            "no_power_good": partial(self._board_fault, "no_power_good"),
            "over_current": partial(self._board_fault, "over_current"), "hang": self._hang,
            **{name: partial(self._model_only, name) for name in ("silent", "stale", "garbage")}})
        self.log: list[tuple[float, int, bool]] = []           # (simulated s, channel, switch closed)
        self.gpio: list[tuple[int, str, int, int]] = []        # (cycle, port, bit, level) of every output change
        self.pipe_writes: list[tuple[int, str, int, int]] = []  # (cycle, register, UENUM, value)
        self.resets: list[tuple[int, int]] = []                # (cycle, MCUSR) of every reset
        self.descriptors: Descriptors | None = None
        self.enumeration: Enumeration | None = None
        self.cycle = 0                                          # the simulated cycle of the last frame
        self.acked_at: dict[str, int] = {}                      # harness command -> cycle it was carried out
        self.f_cpu = F_CPU
        self.harness_speed: float | None = None
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._handles: set[FirmwareHidDevice] = set()
        self._acks: dict[str, queue.Queue[int]] = {t: queue.Queue() for t in "WDFVRHT"}
        self._controls: queue.Queue[tuple[int, bytes]] = queue.Queue()
        self._write_lock = threading.Lock()
        self._control_lock = threading.Lock()
        self._enumerated = False
        self._enumerations = 0
        self._times = 0
        self._usb_powered = True
        self._closed = False
        self._notices: queue.Queue[tuple[int, bool] | None] = queue.Queue()
        cmd = [str(harness or HARNESS), str(elf or ELF), "--speed", f"{speed:g}", "--serial", serial,
               "--pgood-rise-ms", f"{pgood_delay_s * 1000:g}"]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      bufsize=0)
        self._stderr: list[bytes] = []
        self._reader = threading.Thread(target=self._read_frames, name="sequencer-harness", daemon=True)
        self._errors = threading.Thread(target=self._read_stderr, name="sequencer-harness-stderr", daemon=True)
        self._notifier = threading.Thread(target=self._notify, name="sequencer-power", daemon=True)
        self._reader.start()
        self._errors.start()
        self._notifier.start()
        if not self._wait(lambda: self._enumerated or self._proc.poll() is not None, start_timeout_s):
            self.close()
            raise DeviceError(f"the firmware did not enumerate within {start_timeout_s:g} s", where=self.where)
        if not self._enumerated:
            raise DeviceError(f"the harness exited: {self.stderr_tail()}", where=self.where)
        built = struct.unpack_from("<HH", self._enumerated_descriptors().device, 8)
        if vid not in (None, built[0]) or pid not in (None, built[1]):
            self.close()
            asked = ":".join("*" if i is None else f"{i:04x}" for i in (vid, pid))
            raise DeviceError(f"the firmware enumerated as {built[0]:04x}:{built[1]:04x}, not {asked}: rebuild it"
                              " from the board file that gives that identity (make firmware BOARD=...)",
                              where=self.where)
        self.vid, self.pid = built

    def _enumerated_descriptors(self) -> Descriptors:
        """The descriptors the harness read at enumeration (set by its reader thread before `_enumerated`)."""
        if self.descriptors is None:
            raise DeviceError("the firmware enumerated without descriptors", where=self.where)
        return self.descriptors

    @property
    def where(self) -> str:
        return f"firmware sequencer ({ELF.name} under simavr)"

    # -- the host side ---------------------------------------------------------------------------------------

    def device(self) -> FirmwareHidDevice:
        """A new, unopened handle: the counterpart of `hid.device()`."""
        return FirmwareHidDevice(self)

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        """What `hid.enumerate` would list (nothing while the firmware is not enumerated)."""
        d = self.descriptors
        if not self._enumerated or d is None:
            return []
        vid, pid, release = struct.unpack_from("<HHH", d.device, 8)
        if vendor_id not in (0, vid) or product_id not in (0, pid):
            return []
        page = int.from_bytes(d.hid_report[1:3], "little") if d.hid_report[:1] == b"\x06" else 0
        return [{"path": self.path, "vendor_id": vid, "product_id": pid, "serial_number": d.strings.get(3, ""),
                 "release_number": release, "manufacturer_string": d.strings.get(1, ""),
                 "product_string": d.strings.get(2, ""), "usage_page": page, "usage": d.hid_report[4],
                 "interface_number": 0}]

    def control(self, request_type: int, request: int, value: int, index: int,
                data_or_length: bytes | int = 0, timeout_s: float = 5.0) -> bytes:
        """A control transfer on endpoint 0 (`hil.sequencer.emulator.control`): the IN stage's bytes, b"" without; a STALL
        raises `ControlStall`, a firmware off the bus ENODEV, one that does not answer ETIMEDOUT."""
        to_host = bool(request_type & c.DIR_IN)
        if to_host != isinstance(data_or_length, int) and data_or_length != 0:
            raise ValueError("an IN request takes a length, an OUT request its data")
        data = b"" if isinstance(data_or_length, int) else bytes(data_or_length)
        length = data_or_length if isinstance(data_or_length, int) else len(data)
        if not 0 <= length <= (1024 if to_host else _HARNESS_OUT_BYTES):
            raise ValueError(f"wLength {length} is beyond what the harness carries")
        if not self._enumerated:
            raise OSError(errno.ENODEV, "No such device (it may have been disconnected)")
        setup = struct.pack("<BBHHH", request_type, request, value, index, length)
        with self._control_lock:
            self._send("C", setup + data)
            try:
                status, answer = self._controls.get(timeout=timeout_s)
            except queue.Empty:
                raise OSError(errno.ETIMEDOUT, "Operation timed out") from None
        if status == 1:
            raise c.ControlStall(c.describe(request_type, request, value, index))
        if status != 0:
            raise OSError(errno.ETIMEDOUT, f"Operation timed out: {c.describe(request_type, request, value, index)}")
        return answer if to_host else b""

    # -- the bench side: switches, faults, power, time -------------------------------------------------------

    def set_dip(self, channel: int, state: bool | None) -> None:
        """Set channel `channel`'s DIP switch (True holds on, False off, None gives it to the MCU); returns once the
        firmware has had the 2 ms it takes to read it."""
        self._command("D", bytes([channel, _DIP[state]]))
        self.advance(3)

    def inject(self, name: str, /, **params: Any) -> Injected:
        """Board faults `no_power_good`, `over_current` (on a `channel=`), or `hang` (the MCU)."""
        return self.fault_registry.inject(name, **params)

    def clear(self) -> None:
        """Lift the board faults on every channel (a hung MCU stays hung until reset, as a real one does)."""
        for k in range(self.n):
            self._command("F", bytes([k, 0]))

    def _board_fault(self, name: str, channel: int) -> None:
        if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel < self.n:
            raise InputError(f"channel {channel!r}: the sequencer has channels 0..{self.n - 1}",
                             path=self.fault_registry.where)
        self._command("F", bytes([channel, _FAULTS[name]]))
        if name == "over_current":
            self.advance(5)                  # two 1 ms samples of the sagging rail, and the tick before

    def _hang(self) -> None:
        self._command("H")

    def _model_only(self, name: str) -> None:
        raise UnsupportedFault(f"{name!r} is a fault of the Python model; the firmware has no such bug", path=self.fault_registry.where)

    def usb_power(self, on: bool) -> None:
        """The MCU's own supply (its hub port's VBUS): off stops it (every enable floats low, open handles fail);
        on is a power-on reset, and returns once the firmware enumerated again."""
        with self._lock:
            if on == self._usb_powered:
                return
            self._usb_powered = on
            before = self._enumerations
        self._command("V", bytes([int(on)]))
        if on and not self._wait(lambda: self._enumerations > before, 5.0):
            raise DeviceError("the firmware did not enumerate after power-on", where=self.where)

    def reset(self, cause: p.ResetCause = p.ResetCause.EXTERNAL, wait: bool = True) -> None:
        """Pull the reset line (EXTERNAL) or dip the supply below the brown-out level (BROWN_OUT)."""
        with self._lock:
            before = self._enumerations
        self._command("R", bytes([int(cause)]))
        if wait and not self._wait(lambda: self._enumerations > before, 5.0):
            raise DeviceError("the firmware did not enumerate after its reset", where=self.where)

    def wait_enumerated(self, count: int, timeout_s: float = 5.0) -> bool:
        """Wait until the firmware has enumerated `count` times since start."""
        return self._wait(lambda: self._enumerations >= count, timeout_s)

    @property
    def enumerations(self) -> int:
        return self._enumerations

    def advance(self, ms: float) -> None:
        """Return once `ms` of simulated time has passed."""
        with self._lock:
            before = self._times
        self._send("T", struct.pack("<I", max(1, round(ms))))
        if not self._wait(lambda: self._times > before, 5.0 + ms / 1000 / max(self.speed or 1.0, 0.01)):
            raise DeviceError(f"simulated time did not advance {ms:g} ms", where=self.where)

    def snapshot(self) -> p.Snapshot:
        """The firmware's status, asked over USB on a handle of its own (other open handles see the reply too, as
        every reader of a hidraw device does)."""
        dev = self.device()
        dev.open_path(self.path)
        try:
            seq = 0
            dev.write(bytes([p.REPORT_ID]) + p.encode_request(p.Request(p.Command.GET_STATUS, seq)))
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                data = dev.read(p.REPORT_BYTES, 200)
                if not data:
                    continue
                report = p.decode_report(data)
                if isinstance(report, p.Reply) and report.command is p.Command.GET_STATUS and report.seq == seq:
                    assert report.snapshot is not None
                    return report.snapshot
            raise DeviceError("no GET_STATUS reply within 2 s", where=self.where)
        finally:
            dev.close()

    def wait_idle(self, timeout_s: float = 2.0) -> bool:
        """Wait until every switch change reported so far has reached `on_power`."""
        deadline = time.monotonic() + timeout_s
        while self._notices.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.002)
        return not self._notices.unfinished_tasks

    def stderr_tail(self) -> str:
        """The harness's last line on stderr (libsimavr's messages and its own)."""
        lines = b"".join(self._stderr).decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else "no output"

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for h in list(self._handles):
                h._lost()
        try:
            self._send("Q")
            self._proc.stdin.close()         # type: ignore[union-attr]
        except (OSError, ValueError):
            pass
        try:
            self._proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._notices.put(None)
        self._reader.join(timeout=2)
        self._notifier.join(timeout=2)

    def __enter__(self) -> FirmwareSequencer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the harness -----------------------------------------------------------------------------------------

    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or (self._proc.poll() is not None and not predicate()):
                    return predicate()
                self._changed.wait(min(left, 0.1))
            return True

    def _send(self, kind: str, payload: bytes = b"") -> None:
        with self._write_lock:
            self._send_locked(kind, payload)

    def _command(self, kind: str, payload: bytes = b"", timeout_s: float = 5.0) -> int:
        """Send a harness command and wait for its acknowledgement; returns its status (0 fine)."""
        with self._write_lock:
            self._send_locked(kind, payload)
        try:
            return self._acks[kind].get(timeout=timeout_s)
        except queue.Empty:
            raise DeviceError(f"the harness did not acknowledge {kind!r} in {timeout_s:g} s", where=self.where) from None

    def _send_locked(self, kind: str, payload: bytes) -> None:
        if self._proc.poll() is not None:
            raise DeviceError(f"the harness has exited: {self.stderr_tail()}", where=self.where)
        try:
            self._proc.stdin.write(bytes([ord(kind)]) + struct.pack("<H", len(payload)) + payload)  # type: ignore
        except (BrokenPipeError, ValueError) as err:
            raise DeviceError(f"the harness has gone ({err})", where=self.where) from None

    def _write_report(self, report: bytes) -> int:
        """One OUT report through the harness; 0 when the firmware took it."""
        with self._write_lock:
            self._send_locked("W", report)
            try:
                return self._acks["W"].get(timeout=5.0)
            except queue.Empty:
                return -1

    def _read_stderr(self) -> None:
        for line in iter(self._proc.stderr.readline, b""):   # type: ignore[union-attr]
            self._stderr.append(line)
            del self._stderr[:-50]

    def _read_frames(self) -> None:
        out = self._proc.stdout
        assert out is not None
        while True:
            head = _read_exactly(out, 3)
            if head is None:
                break
            body = _read_exactly(out, head[1] | head[2] << 8)
            if body is None:
                break
            self._frame(chr(head[0]), struct.unpack_from("<Q", body)[0], body[8:])
        with self._changed:
            self._enumerated = False
            for h in list(self._handles):
                h._lost()
            self._changed.notify_all()
        for q in self._acks.values():
            q.put(-1)
        self._controls.put((2, b""))

    def _frame(self, kind: str, cycle: int, d: bytes) -> None:
        with self._changed:
            self.cycle = cycle
            if kind == "r":
                for h in list(self._handles):
                    h._deliver(bytes(d[:p.REPORT_BYTES]))
            elif kind == "s":
                self.log.append((cycle / self.f_cpu, d[0], bool(d[1])))
                self._notices.put((d[0], bool(d[1])))
            elif kind == "g":
                self.gpio.append((cycle, chr(d[0]), d[1], d[2]))
            elif kind == "k":
                self.acked_at[chr(d[0])] = cycle
                q = self._acks.get(chr(d[0]))
                if q is not None:
                    q.put(d[1])
            elif kind == "t":
                self._times += 1
            elif kind == "c":
                self._controls.put((d[0], bytes(d[1:])))
            elif kind == "u":
                self.pipe_writes.append((cycle, _REGISTERS.get(chr(d[0]), "?"), d[1], d[2]))
            elif kind == "e":
                self._enumerated_with(d)
            elif kind == "d":
                self._enumerated = False
                for h in list(self._handles):
                    h._lost()
                self._handles.clear()
            elif kind == "x":
                self.resets.append((cycle, d[0]))
            elif kind == "h":
                self.f_cpu, milli = struct.unpack_from("<II", d)
                self.harness_speed = milli / 1000
            self._changed.notify_all()

    def _enumerated_with(self, d: bytes) -> None:
        cycles, wall_ns = struct.unpack_from("<QQ", d)
        at, blobs = 16, []
        while at + 2 <= len(d):
            n = int.from_bytes(d[at:at + 2], "little")
            blobs.append(bytes(d[at + 2:at + 2 + n]))
            at += 2 + n
        device, config, report, *strings = blobs + [b""] * (7 - len(blobs))
        langid = int.from_bytes(strings[0][2:4], "little") if len(strings[0]) >= 4 else 0
        texts = {i: _string(s) for i, s in enumerate(strings) if i and s}
        self.descriptors = Descriptors(device, config, report, texts, langid)
        self.enumeration = Enumeration(cycles, wall_ns / 1e9)
        self._enumerated = True
        self._enumerations += 1

    def _notify(self) -> None:
        while (notice := self._notices.get()) is not None:
            try:
                if self.on_power is not None:
                    self.on_power(*notice)
            finally:
                self._notices.task_done()
        self._notices.task_done()


def _read_exactly(stream, n: int) -> bytes | None:
    data = b""
    while len(data) < n:
        chunk = stream.read(n - len(data))
        if not chunk:
            return None
        data += chunk
    return data


class FirmwareHidDevice(HidHandle):
    """A handle onto the simulated firmware with `hid.device`'s methods and failure modes (`hil.sequencer.emulator.handle`)."""

    _mcu: FirmwareSequencer

    def _present(self) -> bool:
        return bool(self._mcu.enumerate())

    def _matches(self, vendor_id: int, product_id: int, serial_number: str | None) -> bool:
        listed = self._mcu.enumerate(vendor_id, product_id)
        return bool(listed) and serial_number in (None, listed[0]["serial_number"])

    def _send(self, report: bytes) -> str | None:
        """Longer than a packet goes as several packets, as libusb sends an interrupt transfer."""
        packets = [report[i:i + p.REPORT_BYTES] for i in range(0, len(report), p.REPORT_BYTES)] or [b""]
        for packet in packets:
            status = self._mcu._write_report(packet)
            if status != 0:
                return _WRITE_FAILED.get(status, "No such device")
        return None

    def _strings(self) -> tuple[str, str, str]:
        d = self._mcu.descriptors
        return tuple(d.strings.get(i, "") if d else "" for i in (1, 2, 3))  # type: ignore[return-value]


def sim_mhz(cycles: int, wall_s: float) -> float:
    """Simulated MHz: cycles per wall second / 1e6."""
    return cycles / wall_s / 1e6 if wall_s > 0 else float("nan")


__all__ = ["FirmwareSequencer", "FirmwareHidDevice", "Descriptors", "Enumeration", "UnsupportedFault", "unavailable",
           "ELF", "HARNESS", "sim_mhz"]
