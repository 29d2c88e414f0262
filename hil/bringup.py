"""Ring bring-up: power the modules one at a time and find where each one enumerated.

`Rig(description, devices)` holds the devices the rig description points at (the bench's hidapi, libusb and
`comports()`, a place's or the emulated rig's: `hil.rigs.open_rig` chooses) and `Rig.boot()` brings the ring up: every channel off, then slot by slot in
the board's order: power on through the sequencer, wait for the CP2105 at the slot's hub port (the rig's
enumeration timeout), open the CLI, read the banner and `version` (the banner timeout), switch a module that failed
off again, settle (`dwell_s`), next slot. So two modules are never in their boot transient at once, and a CP2105 that
shows up anywhere else is caught as being at the wrong port.

Each slot ends in one state:
    ok              enumerated at its port and `version` answered (its banner read, or gone by before the port
                    was open: the host came late, the firmware is fine)
    no-enumeration  no CP2105 at its hub port in time (a dead bridge or cable, or a power fault the sequencer saw)
    wrong-port      its CP2105 came up at another hub port, or carries another serial than the rig file expects
    no-banner       enumerated, but the firmware printed no banner and answers nothing
    no-answer       printed its banner (or was seen booting) but does not answer `version` (hung or halted)
    forced-by-DIP   its DIP switch holds the channel on or off, outside the sequence
A failed slot is retried `retries` times by power-cycling it. `Rig.recover(slot)` power-cycles one slot through the
sequencer, or through its hub port's power when the sequencer cannot (a DIP-held channel, a sequencer that does not
answer) and the hub switches ports one by one.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from hil.board import Timing
from hil.errors import (
    BringUpError,
    DeviceDisconnected,
    DeviceError,
    DeviceTimeout,
    FirmwareHalted,
    HilError,
)
from hil.radar.console import RadarCli
from hil.rig import RigDescription, RigDevices
from hil.sequencer.driver import ChannelOverridden, Sequencer
from hil.sequencer.protocol import Fault, Snapshot
from hil.usb.discovery import Discovery, SlotPorts, discover
from hil.usb.hub import UsbHub

STATES = ("ok", "no-enumeration", "wrong-port", "no-banner", "no-answer", "forced-by-DIP")
BANNER_RE = re.compile(rb"(\S+) MMW Demo (\d+(?:\.\d+)*)[\r\n]")     # e.g. "xWR64xx MMW Demo 03.05.00.04"
POLL_S = 0.02
SEQUENCER_TIMEOUT_S = 1.0
VERSION_TIMEOUT_S = 2.0
MISSED_BANNER_VERSION_TIMEOUT_S = 1.0   # after a missed banner, a short try whether the firmware answers anyway
BANNER_MISSED = "its banner went by before the port was open; `version` answered"
OFF_S = 0.05                     # the least time a module stays off when power-cycled (its rail discharges)


@dataclass
class SlotReport:
    slot: int
    hub_port: int
    state: str = "pending"
    reason: str = ""
    cli: str | None = None
    data: str | None = None
    serial: str | None = None
    powered_t: float | None = None       # seconds from the start of the bring-up
    enumerated_t: float | None = None
    banner_t: float | None = None
    banner: str | None = None            # e.g. "xWR64xx MMW Demo 03.05.00.04"
    ready_t: float | None = None         # `version` answered: the boot transient is over, banner seen or not
    platform: str | None = None          # what `version` says
    attempts: int = 0

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        for key in ("powered_t", "enumerated_t", "banner_t", "ready_t"):
            if out[key] is not None:
                out[key] = round(out[key], 4)
        return out

    def line(self) -> str:
        """One progress line."""
        when = "".join(f"  {name} {getattr(self, key):.2f} s" for name, key in
                       (("powered", "powered_t"), ("enumerated", "enumerated_t"), ("banner", "banner_t"),
                        ("ready", "ready_t"))
                       if getattr(self, key) is not None)
        ports = f"  {self.cli} {self.data}" if self.cli else ""
        serial = f"  serial {self.serial}" if self.serial else ""
        reason = f": {self.reason}" if self.reason else ""
        return f"slot {self.slot} (hub port {self.hub_port}): {self.state}{reason}{ports}{serial}{when}"


@dataclass(frozen=True)
class PowerEvent:
    t: float
    slot: int
    on: bool


@dataclass
class BootReport:
    slots: list[SlotReport]
    power_events: list[PowerEvent] = field(default_factory=list)
    boot_s: float = 0.0
    sequencer: str | None = None          # the sequencer's firmware version

    @property
    def ok(self) -> bool:
        return all(s.ok for s in self.slots)

    def slot(self, index: int) -> SlotReport:
        return next(s for s in self.slots if s.slot == index)

    def to_json(self) -> dict[str, Any]:
        return {
            "slots": [s.to_json() for s in self.slots],
            "power_events": [{"t": round(e.t, 4), "slot": e.slot, "on": e.on} for e in self.power_events],
            "boot_s": round(self.boot_s, 4),
            "sequencer": self.sequencer,
        }


class Closeable(Protocol):
    """What the rig closes with it: the emulated devices behind an emulated rig."""

    def close(self) -> None: ...


class Rig:
    """A rig's devices and the bring-up over them."""

    def __init__(self, description: RigDescription, devices: RigDevices, *, emulator: Closeable | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.description = description
        self.board = description.board
        self.timing: Timing = description.timing or description.board.timing
        self.devices = devices
        self.emulator = emulator             # the emulated devices behind the rig (fault injection), closed with it
        self.clock = clock
        self._t0 = clock()
        self._events: list[PowerEvent] = []
        self._mask = 0
        self._sequencer: Sequencer | None = None
        self._hub: UsbHub | None = None
        self.report: BootReport | None = None

    def close(self) -> None:
        if self._sequencer is not None:
            self._sequencer.close()
            self._sequencer = None
        if self.emulator is not None:
            self.emulator.close()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the devices -------------------------------------------------------------------------------------------

    @property
    def sequencer(self) -> Sequencer:
        if self._sequencer is None:
            seq = self.board.sequencer
            where = f"sequencer ({seq.mcu} {seq.id.vid:04x}:{seq.id.pid:04x} on hub port {seq.hub_port})"
            try:
                self._sequencer = Sequencer.open(
                    self.devices.hid_factory, vid=seq.id.vid, pid=seq.id.pid, serial=self.description.sequencer.serial,
                    path=self.description.sequencer.path, name=where, timeout_s=SEQUENCER_TIMEOUT_S)
            except DeviceError as err:
                raise BringUpError(err.message, where=where) from None
        return self._sequencer

    def hub(self) -> UsbHub | None:
        """The ring hub, or None when it cannot be found (its absence is reported where it matters)."""
        if self._hub is None:
            h = self.board.hub
            try:
                self._hub = UsbHub.find(h.id.vid, h.id.pid, location=self.description.hub_location,
                                        backend=self.devices.usb_backend,
                                        name=f"hub {self.description.hub_location} ({h.model})")
            except (DeviceError, OSError, ValueError):
                return None
        return self._hub

    def discover(self) -> Discovery:
        return discover(self.board, self.description.hub_location, self.devices.port_provider())

    def cli(self, slot: int, **options: Any) -> RadarCli:
        """A CLI driver on a booted slot's port."""
        report = self.report.slot(slot) if self.report else None
        path = self.description.ports(slot).cli or (report.cli if report else None)
        if path is None:
            raise BringUpError(f"slot {slot} has no CLI port: boot the ring first", where=f"slot {slot}")
        return RadarCli(path, label=f"slot {slot} CLI", firmware=self.description.radar_firmware, **options)

    # -- bring-up ------------------------------------------------------------------------------------------------

    def now(self) -> float:
        return self.clock() - self._t0

    def boot(self, *, retries: int = 1, on_slot: Callable[[SlotReport], None] | None = None,
             on_retry: Callable[[SlotReport, int], None] | None = None) -> BootReport:
        """All off, then every slot in order; returns (and keeps as `report`) what happened to each.

        `on_slot(report)` gets each slot's outcome; `on_retry(report, attempt)` each failed attempt that is followed
        by a power-cycle and attempt number `attempt` (a failed slot waits out its timeouts on every attempt)."""
        self._t0 = self.clock()
        self._events = []
        try:
            version = self.sequencer.version()
            snapshot = self._note(self._all_off())
        except DeviceError as err:
            raise BringUpError(f"the sequencer does not answer: {err.message}", where=self.sequencer.name) from None
        self._ensure_ports_powered()
        self._wait_gone([s.hub_port for s in self.board.slots if snapshot.dip(s.index) is None])
        report = BootReport([], self._events, sequencer=str(version))
        self.report = report
        for slot in self.board.slots:
            r = SlotReport(slot.index, slot.hub_port)
            report.slots.append(r)
            dip = snapshot.dip(slot.index)
            if dip is not None:
                self._forced(r, dip)
            else:
                self._boot_slot(r, retries, on_retry)
            report.boot_s = self.now()
            if on_slot is not None:
                on_slot(r)
            if r.state != "forced-by-DIP" and slot is not self.board.slots[-1]:
                time.sleep(self.timing.dwell_s)
        report.boot_s = self.now()
        return report

    def _boot_slot(self, r: SlotReport, retries: int,
                   on_retry: Callable[[SlotReport, int], None] | None = None) -> None:
        """Bring one slot up, power-cycling it up to `retries` times; a slot that stays broken is switched off."""
        failures: list[str] = []
        for attempt in range(1 + max(0, retries)):
            if attempt:
                if on_retry is not None:
                    on_retry(r, attempt + 1)
                self._cycle_off(r.slot)
            self._bring_up(r)
            if r.ok or r.state in ("wrong-port", "forced-by-DIP"):
                break
            failures.append(f"{r.state}: {r.reason}")
        if r.ok and failures:
            r.reason = f"came up after {len(failures)} power-cycle(s); first {failures[0]}"
        elif not r.ok and len(failures) > 1:
            r.reason += f" (the same after {len(failures) - 1} power-cycle(s))"
        if not r.ok and r.state != "forced-by-DIP":
            self._power(r.slot, False)

    def _cycle_off(self, slot: int) -> None:
        self._power(slot, False)
        self._wait_gone([self.board.slot(slot).hub_port])
        time.sleep(max(self.timing.dwell_s, OFF_S))

    def recover(self, slot: int) -> SlotReport:
        """Power-cycle one slot (sequencer first, hub port power second) and bring it up again."""
        s = self.board.slot(slot)
        r = SlotReport(slot, s.hub_port)
        how = "sequencer"
        try:
            self._power(slot, False)
        except (DeviceError, BringUpError) as err:
            hub = self.hub()
            if hub is None or hub.power_switching != "per-port":
                what = ("the ring hub was not found" if hub is None
                        else f"the hub switches port power {hub.power_switching}, not per port")
                raise BringUpError(f"cannot power-cycle it: the sequencer cannot ({err.message}) and {what}",
                                   where=f"slot {slot}") from None
            how = f"hub port {s.hub_port} power"
            self._port_power(slot, False)
        self._wait_gone([s.hub_port])
        time.sleep(max(self.timing.dwell_s, OFF_S))
        if how == "sequencer":
            self._bring_up(r)
        else:
            before = self.discover().hub_ports()
            self._port_power(slot, True)
            self._come_up(r, self.now(), before)
        r.reason = f"power-cycled through the {how}" + (f"; {r.reason}" if r.reason else "")
        if self.report is not None:
            self.report.slots = [r if x.slot == slot else x for x in self.report.slots]
        return r

    # -- the steps -------------------------------------------------------------------------------------------

    def _all_off(self) -> Snapshot:
        try:
            return self.sequencer.set_mask(0)
        except ChannelOverridden as err:      # the DIP-held channels stay as they are; the rest are off
            return err.snapshot

    def _note(self, snapshot: Snapshot) -> Snapshot:
        """Record the power events a reply shows: every channel whose switch changed."""
        t = self.now()
        for k in range(snapshot.channels):
            was, now = bool(self._mask >> k & 1), snapshot.powered(k)
            if was != now:
                self._events.append(PowerEvent(t, k, now))
        self._mask = snapshot.power_mask
        return snapshot

    def _power(self, slot: int, on: bool) -> Snapshot:
        seq = self.sequencer
        try:
            return self._note(seq.power_on(slot) if on else seq.power_off(slot))
        except ChannelOverridden as err:
            self._note(err.snapshot)
            raise

    def _port_power(self, slot: int, on: bool) -> None:
        """Switch the slot's hub port (the module's supply passes it too) and record it as a power event."""
        port = self.board.slot(slot).hub_port
        hub = self.hub()
        if hub is None:
            raise BringUpError(f"cannot switch hub port {port} {'on' if on else 'off'}: the ring hub is not found",
                               where=f"slot {slot}")
        try:
            hub.set_port_power(port, on, settle=False)
        except DeviceError as err:
            raise BringUpError(f"cannot switch hub port {port} {'on' if on else 'off'}: {err}",
                               where=f"slot {slot}") from None
        self._events.append(PowerEvent(self.now(), slot, on))

    def _ensure_ports_powered(self) -> None:
        hub = self.hub()
        if hub is None or hub.power_switching != "per-port":
            return
        for s in self.board.slots:
            try:
                if not hub.port_status(s.hub_port).powered:
                    hub.set_port_power(s.hub_port, True, settle=False)
            except DeviceError:
                pass                    # reported per slot when it does not enumerate

    def _wait_gone(self, hub_ports: Iterable[int]) -> None:
        """Wait until no CP2105 is left at these ports (what was powered before must go before we look for it)."""
        ports = set(hub_ports)
        deadline = self.clock() + self.timing.enumeration_timeout_s
        while self.clock() < deadline and self.discover().hub_ports() & ports:
            time.sleep(POLL_S)

    def _forced(self, r: SlotReport, on: bool) -> None:
        r.state = "forced-by-DIP"
        channel = f"channel {r.slot}"
        if not on:
            r.reason = f"the DIP switch holds {channel} off: the module is not powered"
            return
        found = self.discover().at_hub_port(r.hub_port)
        seen = f"; enumerated at hub port {r.hub_port}" if found else f"; nothing at hub port {r.hub_port}"
        r.reason = f"the DIP switch holds {channel} on: powered outside the sequence{seen}"
        if found:
            r.cli, r.data, r.serial = found.cli, found.data, found.serial

    def _bring_up(self, r: SlotReport) -> None:
        before = self.discover().hub_ports()
        try:
            self._power(r.slot, True)
        except ChannelOverridden as err:
            self._forced(r, bool(err.snapshot.dip(r.slot)))
            return
        except DeviceError as err:
            raise BringUpError(f"powering slot {r.slot}: {err}", where=self.sequencer.name) from None
        self._come_up(r, self.now(), before)

    def _come_up(self, r: SlotReport, powered_t: float, before: set[int] | None = None) -> None:
        """From power-on: enumeration at the right port, then banner and version."""
        r.attempts += 1
        r.powered_t, r.enumerated_t, r.banner_t, r.ready_t = powered_t, None, None, None
        r.banner = r.platform = None
        r.cli = r.data = r.serial = None
        before = set() if before is None else before
        expected = self.description.ports(r.slot)
        deadline = self.clock() + self.timing.enumeration_timeout_s
        found: SlotPorts | None = None
        while True:
            d = self.discover()
            found = d.at_hub_port(r.hub_port)
            elsewhere = sorted(d.hub_ports() - before - {r.hub_port})
            if elsewhere:
                r.state = "wrong-port"
                r.reason = (f"its CP2105 enumerated at hub port {elsewhere[0]}, not at its own port {r.hub_port}:"
                            " check the cable")
                odd = d.at_hub_port(elsewhere[0])
                r.serial = odd.serial if odd else None
                return
            if found is not None and found.complete:
                break
            if self.clock() >= deadline:
                r.state = "no-enumeration"
                r.reason = (f"no CP2105 at hub port {r.hub_port} {self.timing.enumeration_timeout_s:g} s after"
                            f" power-on{self._power_note(r.slot)}")
                stray = [s for s in d.stray if s.location]
                if stray:
                    r.reason += "; stray ports: " + ", ".join(f"{s.device} at {s.location} ({s.reason})" for s in stray)
                return
            time.sleep(POLL_S)
        r.enumerated_t = self.now()
        r.cli, r.data, r.serial = expected.cli or found.cli, expected.data or found.data, found.serial
        if expected.serial and found.serial != expected.serial:
            r.state = "wrong-port"
            r.reason = (f"hub port {r.hub_port} has CP2105 {found.serial}, the rig expects {expected.serial}"
                        f" in slot {r.slot}: modules swapped?")
            return
        self._read_banner(r)

    def _read_banner(self, r: SlotReport) -> None:
        try:
            cli = RadarCli(r.cli, label=f"slot {r.slot} CLI", firmware=self.description.radar_firmware,
                           timeout_s=VERSION_TIMEOUT_S)
        except HilError as err:
            r.state, r.reason = "no-banner", f"cannot open its CLI: {err}"
            return
        try:
            self._banner_and_version(r, cli)
        except DeviceDisconnected as err:
            r.state = "no-banner" if r.banner is None else "no-answer"
            r.reason = f"its CLI port went away while it booted ({err.message}){self._power_note(r.slot)}"
        finally:
            cli.close()

    def _banner_and_version(self, r: SlotReport, cli: RadarCli) -> None:
        """The banner (a missed one is no failure if `version` answers), then `version`; a vanished port raises."""
        banner_missed = False
        try:
            m = cli.expect(BANNER_RE, self.timing.banner_timeout_s)
            r.banner_t = self.now()
            r.banner = f"{m.group(1).decode('latin-1')} MMW Demo {m.group(2).decode()}"
        except DeviceTimeout:
            banner_missed = True
            cli.timeout_s = MISSED_BANNER_VERSION_TIMEOUT_S
        try:
            r.platform = cli.version().platform
        except DeviceDisconnected:
            raise
        except HilError as err:
            if r.banner is not None or isinstance(err, FirmwareHalted):
                r.state = "no-answer"
                r.reason = f"printed its banner but does not answer `version`: {err}"
            else:
                tail = bytes(cli.transcript[-80:])
                got = f"last bytes {tail!r}" if tail else "nothing received"
                r.state = "no-banner"
                r.reason = (f"no banner within {self.timing.banner_timeout_s:g} s of enumeration and no answer"
                            f" to `version` ({got})")
            return
        r.ready_t, r.state = self.now(), "ok"
        if banner_missed:
            r.reason = BANNER_MISSED

    def _power_note(self, slot: int) -> str:
        try:
            s = self.sequencer.status()
        except DeviceError:
            return ""
        fault = s.fault(slot)
        if fault is not Fault.NONE:
            return f"; the sequencer reports {fault.name} on channel {slot}"
        if not s.powered(slot):
            return f"; channel {slot} is off"
        return "" if s.power_good(slot) else f"; channel {slot}'s power-good never rose"
