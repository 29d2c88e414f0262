"""The emulated safety I/O module: a CANopen Safety node with two-channel outputs for Safeguard Stop and Reduced Mode.

Its object dictionary comes from the EDS (`hil/can/safety_io.eds`); canopen's `LocalNode` holds it, serves SDO and
produces the heartbeat (0x1017); the module itself takes the NMT commands, so each transition is one step, as CiA
301 has it: a start or reset sends exactly one boot-up (INITIALISING) and then enters PRE-OPERATIONAL, where the
heartbeat starts; SDO is served in PRE-OPERATIONAL and OPERATIONAL only (in STOPPED only NMT and the heartbeat are
alive). The channel's parameters are written into it as a configuration tool writes a DCF, and the signatures
(0x13FF) with them. On NMT start the module checks its configuration: 0x13FE must be 0xA5 and each SRDO's signature
must match its parameters, otherwise it stays PRE-OPERATIONAL with fault CONFIG.

While OPERATIONAL it checks every frame of the demand SRDO (`DemandChecker`: inversion, SRVT, SCT, counter,
addresses, COB-ID pair) and the GFC; any fault latches the safe state (every output low) until a reset: a demand
with the reset request (0x2001 = 0) or the module's reset input (0x2001 = 1, `press_reset()`), taken only once the
stream has been valid for one SCT. Outputs follow the demanded state after the output response time (0x2000, us);
leaving OPERATIONAL or a reset of the node drops them. It sends its own status SRDO every refresh time and at once
on a change. `on_outputs(outputs, t)` is called as the output lines change (the cabinet's wiring).

Fault hooks: `power_cycle()` (a module reset: outputs off at once, BOOT latched, boot-up, PRE-OPERATIONAL),
`stick_output(line, level)` (a welded contact: one channel holds a level), `silence()` (no status SRDO).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import canopen

from hil.can.eds import find, load_module_od
from hil.can.params import GFC_COB_ID, ChannelParams
from hil.can.signature import SrdoConfig, module_srdos
from hil.can.srdo import (
    Demand,
    DemandChecker,
    Fault,
    Outputs,
    State,
    Status,
    StatusFlags,
    outputs_for,
    pair,
)
from hil.errors import ConfigurationError

CONFIG_VALID = 0xA5
RESET_BY_SRDO = 0
RESET_BY_INPUT = 1


@dataclass
class ModuleEvent:
    t: float
    kind: str             # "fault", "outputs", "reset", "nmt", "config"
    detail: str


def _reception_time(timestamp: float) -> float:
    """When a frame arrived: the bus's own stamp where it is on this clock (the emulated bus stamps the end of the
    frame on the wire with time.monotonic(), as a CAN controller stamps in hardware), else now. The pair and SRVT
    checks then measure the wire, not the scheduling of the thread that hands the frame over."""
    now = time.monotonic()
    return timestamp if 0.0 < now - timestamp < 1.0 else now


class SafetyModule:
    """One emulated safety I/O module on a python-can bus."""

    def __init__(self, bus: can.BusABC, params: ChannelParams | None = None, *, eds: str | Path | None = None,
                 on_outputs: Callable[[Outputs, float], None] | None = None, reset_source: int = RESET_BY_SRDO,
                 serial_number: int = 1) -> None:
        self.params = params or ChannelParams()
        node_id = self.params.module_node_id
        self.od = load_module_od(eds, node_id)
        self.node = canopen.LocalNode(node_id, self.od)
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05          # the receive thread's poll: a quick, clean stop
        self.network.add_node(self.node)
        # LocalNode answers SDO in every state and lets NMT commands change its state before the module has seen
        # them; the module's own handlers take both COB-IDs instead.
        self.network.unsubscribe(0, self.node.nmt.on_command)
        self.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        self.network.subscribe(self.node.sdo.rx_cobid, self._on_sdo)
        self.on_outputs = on_outputs
        self.serial_number = serial_number
        self.reset_source = reset_source
        self.events: list[ModuleEvent] = []
        self.outputs = Outputs(0)             # the lines as wired (after the response time)
        self.fault = Fault.BOOT
        self.latched = True
        self.applied = State.STOP
        self.demanded = State.STOP
        self.counter = 0
        self.silent = False
        self._stuck: dict[Outputs, bool] = {}
        self._pending: list[tuple[float, Outputs]] = []
        self._next_status_s = 0.0
        self._lock = threading.Condition()
        self._stop = threading.Event()
        self.active = self.params
        self.checker = DemandChecker(self.params)
        self._configure()
        self.network.subscribe(0, self._on_nmt)
        for cob in (*self.params.demand_cob_ids, GFC_COB_ID):
            self.network.subscribe(cob, self._on_frame)
        self.network.connect()
        self._thread = threading.Thread(target=self._run, name=f"safety-io-{node_id}", daemon=True)
        self._thread.start()
        self._boot()

    # ---- configuration -----------------------------------------------------------------------------------------

    def _write(self, index: int, sub: int | None, value: int) -> None:
        """Store a value as the configuration holds it. Not through `set_data`: its write hook on 0x1017 starts
        the heartbeat at once, while the node may still be INITIALISING (a heartbeat of 0x00 is a boot-up); the
        stored 0x1017 takes effect when PRE-OPERATIONAL is entered."""
        obj = find(self.od, index, sub)
        assert obj is not None
        self.node.data_store.setdefault(index, {})[sub or 0] = obj.encode_raw(value)

    def _read(self, index: int, sub: int | None) -> int:
        obj = find(self.od, index, sub)
        assert obj is not None
        value = obj.decode_raw(self.node.get_data(index, sub or 0))
        if not isinstance(value, int):    # the configuration objects this module reads are all integers
            raise TypeError(f"object 0x{index:04X}:{sub or 0} holds {value!r}, not an integer")
        return value

    def _configure(self) -> None:
        """Write the channel's parameters and their signatures, as the configuration tool does."""
        self.node.data_store.clear()
        p = self.params
        for index, srdo in zip((0x1301, 0x1302), module_srdos(p), strict=True):
            for sub, value in enumerate((srdo.direction, srdo.time_ms, srdo.srvt_ms, srdo.transmission_type,
                                         *srdo.cob_ids), 1):
                self._write(index, sub, value)
            for sub, entry in enumerate(srdo.mapping, 1):
                self._write(index + 0x80, sub, entry)
        demand, status = module_srdos(p)
        self._write(0x13FF, 1, demand.signature())
        self._write(0x13FF, 2, status.signature())
        self._write(0x13FE, None, CONFIG_VALID)
        self._write(0x1017, None, p.heartbeat_ms)
        self._write(0x2000, None, int(round(p.response_ms * 1000)))
        self._write(0x2001, None, self.reset_source)
        self._write(0x1018, 4, self.serial_number)

    def _srdo_from_od(self, index: int) -> SrdoConfig:
        comm = [self._read(index, s) for s in range(1, 7)]
        count = self._read(index + 0x80, 0)
        entries = tuple(self._read(index + 0x80, s) for s in range(1, count + 1))
        return SrdoConfig(comm[0], comm[1], comm[2], comm[3], (comm[4], comm[5]), entries)

    def _check_configuration(self) -> str | None:
        """None if the configuration may go OPERATIONAL, else why not."""
        if self._read(0x13FE, None) != CONFIG_VALID:
            return f"configuration not valid (0x13FE = 0x{self._read(0x13FE, None):02X}, expected 0xA5)"
        srdos = (self._srdo_from_od(0x1301), self._srdo_from_od(0x1302))
        for n, srdo in enumerate(srdos, 1):
            stored = self._read(0x13FF, n)
            if srdo.signature() != stored:
                return (f"SRDO {n} signature mismatch (0x13FF sub {n} = 0x{stored:04X}, "
                        f"parameters give 0x{srdo.signature():04X})")
        demand, status = srdos
        try:
            self.active = dataclasses.replace(
                self.params, sct_ms=demand.time_ms, srvt_ms=demand.srvt_ms, demand_cob_ids=demand.cob_ids,
                status_refresh_ms=status.time_ms, status_cob_ids=status.cob_ids,
                response_ms=self._read(0x2000, None) / 1000.0, heartbeat_ms=self._read(0x1017, None))
        except ConfigurationError as err:
            return str(err)
        self.reset_source = self._read(0x2001, None)
        self.checker = DemandChecker(self.active)
        return None

    # ---- NMT -----------------------------------------------------------------------------------------------------

    def _boot(self) -> None:
        """INITIALISING, then PRE-OPERATIONAL: one boot-up message, then the heartbeat (0x1017) starts."""
        self.node.nmt.stop_heartbeat()            # a reset silences the node: its old heartbeat must not outlive it
        self.node.nmt.send_command(0x81)          # INITIALISING: the boot-up message
        self.node.nmt.send_command(0x80)          # PRE-OPERATIONAL: the heartbeat starts

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL"

    def _on_sdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """Serve an SDO request in PRE-OPERATIONAL and OPERATIONAL; in STOPPED (and INITIALISING) say nothing."""
        if self.node.nmt.state in ("PRE-OPERATIONAL", "OPERATIONAL"):
            self.node.sdo.on_request(can_id, data, timestamp)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 2 or data[1] not in (0, self.params.module_node_id):
            return
        command = data[0]
        now = time.monotonic()
        if command == 0x01:
            reason = self._check_configuration()
            with self._lock:
                if reason is not None:
                    self.node.nmt.send_command(0x80)     # refuse OPERATIONAL: PRE-OPERATIONAL
                    self._latch(Fault.CONFIG, now, reason)
                    self._event(now, "config", reason)
                else:
                    self.node.nmt.send_command(0x01)
                    self.checker.restart(now)
                    self._event(now, "nmt", "OPERATIONAL")
                    self._send_status(now)
                self._lock.notify_all()
        elif command in (0x02, 0x80):
            with self._lock:
                self.node.nmt.send_command(command)
                self._latch(Fault.NMT, now, f"NMT command 0x{command:02X}")
                self._event(now, "nmt", "STOPPED" if command == 0x02 else "PRE-OPERATIONAL")
        elif command in (0x81, 0x82):
            self._restart_node(now, configure=command == 0x81, why=f"NMT command 0x{command:02X}")

    def _restart_node(self, now: float, configure: bool, why: str) -> None:
        with self._lock:
            self._drop_outputs(now)
            self.latched, self.fault = True, Fault.BOOT
            self.applied = self.demanded = State.STOP
            self._event(now, "reset", why)
        if configure:
            self._configure()
        self._boot()

    # ---- fault hooks ---------------------------------------------------------------------------------------------

    def power_cycle(self) -> None:
        """A module reset (a power glitch, a watchdog): outputs off at once, then boot-up and PRE-OPERATIONAL."""
        self._restart_node(time.monotonic(), configure=True, why="module reset")

    def stick_output(self, line: Outputs, level: bool | None) -> None:
        """A welded contact or a shorted driver: `line` holds `level` whatever the module commands (None: healed)."""
        with self._lock:
            if level is None:
                self._stuck.pop(line, None)
            else:
                self._stuck[line] = level
            self._apply(self.outputs if not self._pending else self._pending[-1][1], time.monotonic(), force=True)

    def silence(self, silent: bool = True) -> None:
        self.silent = silent

    def press_reset(self) -> bool:
        """The module's reset input (when 0x2001 = 1): True if the reset was taken."""
        now = time.monotonic()
        with self._lock:
            if self.reset_source != RESET_BY_INPUT:
                return False
            return self._try_reset(now, self.demanded)

    # ---- the demand stream ---------------------------------------------------------------------------------------

    def _on_frame(self, can_id: int, data: bytearray, timestamp: float) -> None:
        now = _reception_time(timestamp)
        with self._lock:
            if not self.operational:
                return
            result = self.checker.feed(can_id, bytes(data), now)
            if isinstance(result, Fault):
                self._latch(result, now, f"frame 0x{can_id:03X} {bytes(data).hex()}")
            elif isinstance(result, Demand):
                self._accept(result, now)
            self._lock.notify_all()

    def _accept(self, demand: Demand, now: float) -> None:
        self.demanded = demand.state
        if self.latched:
            if demand.reset and self.reset_source == RESET_BY_SRDO:
                self._try_reset(now, demand.state)
            return
        if demand.state != self.applied:
            self.applied = demand.state
            self._schedule(outputs_for(demand.state), now)
            self._send_status(now)

    def _try_reset(self, now: float, state: State) -> bool:
        if not self.latched or not self.operational:
            return False
        if self.checker.healthy_for_s(now) < self.active.sct_ms / 1000.0:
            return False
        self.latched, self.fault = False, Fault.NONE
        self.applied = state
        self._event(now, "reset", f"latch cleared, state {state.name}")
        self._schedule(outputs_for(state), now)
        self._send_status(now)
        return True

    def _latch(self, fault: Fault, now: float, detail: str) -> None:
        self._event(now, "fault", f"{fault.name}: {detail}")
        was = self.latched
        if not was or self.fault in (Fault.NONE, Fault.BOOT):
            self.fault = fault
        self.latched = True
        self.applied = State.STOP
        if self.outputs != Outputs(0) or any(o != Outputs(0) for _, o in self._pending):
            self._schedule(Outputs(0), now)
        if not was:
            self._send_status(now)

    def _schedule(self, outputs: Outputs, now: float) -> None:
        due = now + self.active.response_ms / 1000.0
        if outputs == Outputs(0):
            trips = [d for d, o in self._pending if o == Outputs(0)]
            self._pending = [(min([due, *trips]), outputs)]      # a trip overtakes any pending rise, never later
        else:
            self._pending.append((due, outputs))
        self._lock.notify_all()

    def _drop_outputs(self, now: float) -> None:
        self._pending = []
        self._apply(Outputs(0), now)

    def _apply(self, outputs: Outputs, now: float, force: bool = False) -> None:
        wired = outputs
        for line, level in self._stuck.items():
            wired = (wired | line) if level else (wired & ~line)
        if wired != self.outputs or force:
            changed = wired != self.outputs
            self.outputs = wired
            if changed:
                self._event(now, "outputs", f"0x{int(wired):X}")
            if self.on_outputs is not None and changed:
                self.on_outputs(wired, now)

    # ---- the module's clock --------------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                now = time.monotonic()
                if self.operational:
                    expired = self.checker.expired(now)
                    if expired is not None:
                        self._latch(expired, now, "timeout")
                while self._pending and self._pending[0][0] <= now:
                    _, outputs = self._pending.pop(0)
                    self._apply(outputs, now)
                if self.operational and now >= self._next_status_s:
                    self._send_status(now)
                wake = [self._next_status_s] if self.operational else [now + 0.05]
                if self._pending:
                    wake.append(self._pending[0][0])
                deadline = self.checker.deadline_s() if self.operational else None
                if deadline is not None:
                    wake.append(deadline + 1e-4)
                self._lock.wait(max(0.0, min(wake) - time.monotonic()))

    def _send_status(self, now: float) -> None:
        self._next_status_s = now + self.active.status_refresh_ms / 1000.0
        if self.silent or not self.operational:
            return
        flags = StatusFlags(0)
        if self.latched:
            flags |= StatusFlags.LATCHED
        if self.operational:
            flags |= StatusFlags.OPERATIONAL
        if self.checker.healthy_for_s(now) >= self.active.sct_ms / 1000.0:
            flags |= StatusFlags.RESET_READY
        self.counter = (self.counter + 1) & 0xFF
        status = Status(self.outputs, self.applied, self.checker.last_counter or 0, self.fault, self.counter,
                        self.params.module_node_id, flags)
        self._write_status(status)
        for cob_id, data in pair(self.active.status_cob_ids, status.payload()):
            try:
                self.network.send_message(cob_id, data)
            except can.CanError:
                return

    def _write_status(self, status: Status) -> None:
        self.node.data_store.setdefault(0x2002, {})[0] = bytes((int(status.fault),))
        self.node.data_store.setdefault(0x2003, {})[0] = bytes((int(status.outputs),))

    def _event(self, t: float, kind: str, detail: str) -> None:
        self.events.append(ModuleEvent(t, kind, detail))
        if len(self.events) > 10_000:
            del self.events[:5_000]

    def faults(self) -> list[ModuleEvent]:
        return [e for e in self.events if e.kind == "fault"]

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        self._thread.join(timeout=2.0)
        self.node.nmt.stop_heartbeat()
        try:
            self.network.disconnect()
        except can.CanError:
            pass
