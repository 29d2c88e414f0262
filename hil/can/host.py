"""The host's side of the safety channel, on any python-can bus: bring-up over SDO/NMT, then the demand SRDO.

`open_bus(resource)` opens the bus the rig's `[can]` section names (`socketcan` on can0, `slcan` on an adapter's
port, ...) and, for slcan, asks the adapter its version so an adapter that answers BEL or nothing fails at once.
`SafetyChannel(bus, resource).bring_up()` reads the module's identity (0x1018), configuration valid flag (0x13FE),
signatures (0x13FF) and SRDO timing (0x1301/0x1302) over SDO with canopen, raises `BringUpError` naming the first
mismatch, starts the module (NMT), and starts its sender thread: the demand SRDO every refresh time and at once on
every change, with the reset request until the module reports its latch cleared.

`demand(state)` only stores the state and wakes the sender: the supervisor's thread never waits on the bus.
`vouch(valid_until)` (the safety path's watchdog kick) bounds how long a demand other than STOP may still be sent:
past it the sender withholds the stream, the module's SCT runs out and it latches its safe state, as the
controller's RTDE watchdog stops the arm when the kicks stop. A host too starved to send at all ends the same way.
The module's status SRDO (checked as a pair: inversion, SRVT) and heartbeat are tracked in `module` (a `ModuleView`).
A bus that fails under the sender (a port that vanished) is reported once in `error` and retried every refresh;
with `reopen` (a function that opens the bus again, e.g. `open_bus` on the adapter's stable by-id path) the sender
opens it afresh every `REOPEN_S` until it works (an adapter plugged back in), then clears `error`. The module has
latched its safe state meanwhile (its SCT ran out): only the host's reset request releases it.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import canopen
from can.interfaces.slcan import slcanBus
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from hil.can.params import ChannelParams
from hil.can.resource import CanResource
from hil.can.signature import expected_signatures
from hil.can.srdo import (
    STATUS_LENGTH,
    Demand,
    Fault,
    PairChecker,
    State,
    Status,
    StatusFlags,
    pair,
)
from hil.errors import BringUpError, DeviceDisconnected, DeviceError
from hil.realtime import ThreadPolicy

SDO_TIMEOUT_S = 0.5
#: How often a sender whose bus failed tries to open it again.
REOPEN_S = 0.5
#: State changes and withheld demands the channel remembers (the latest): it runs for hours.
CHANGE_HISTORY = 1000
#: The counters of the latest demands sent with the reset request: a status echoing one of them (`last_counter`)
#: answers this request. Half the 8-bit counter's range, so that a wrapped counter cannot pass for a recent one.
RESET_COUNTERS = 128
NMT_STATES = {0x00: "BOOT-UP", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}


def open_bus(resource: CanResource, channel: str | None = None) -> can.BusABC:
    """The python-can bus the resource names (`channel` overrides it: the emulated adapter's pty)."""
    chan = channel or resource.channel
    where = f"CAN {resource.interface}:{chan}"
    kwargs: dict = {"interface": resource.interface, "channel": chan, "bitrate": resource.params.bitrate}
    if resource.interface == "slcan":
        kwargs["sleep_after_open"] = resource.sleep_after_open_s
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError) as err:
        raise BringUpError(f"cannot open the CAN interface: {err}", where=where) from None
    if isinstance(bus, slcanBus):          # the "slcan" interface: its adapter must answer 'V'
        try:
            version = bus.get_version(1.0)
        except can.CanError as err:
            bus.shutdown()
            raise BringUpError(f"the slcan adapter failed: {err}", where=where) from None
        if version == (None, None):
            bus.shutdown()
            raise BringUpError("the slcan adapter did not answer 'V' with its version within 1 s (it answered BEL "
                               "or nothing: not an slcan adapter, or it refuses commands)", where=where)
    return bus


@dataclass
class ModuleView:
    """What the host last heard from the module."""

    status: Status | None = None
    status_at: float | None = None
    nmt_state: int | None = None
    heartbeat_at: float | None = None
    pair_faults: dict[str, int] = field(default_factory=dict)     # the module's SRDO pairs that failed the check
    boot_ups: int = 0


class SafetyChannel:
    """The demand SRDO producer and the module's consumer, on one python-can bus."""

    def __init__(self, bus: can.BusABC, resource: CanResource, *, sdo_timeout_s: float = SDO_TIMEOUT_S,
                 realtime: ThreadPolicy | None = None, reopen: Callable[[], can.BusABC] | None = None) -> None:
        self.bus = bus
        self.reopen = reopen
        self.reopened = 0                   # how often the bus was opened afresh after it failed
        self.resource = resource
        self.params: ChannelParams = resource.params
        self.where = f"{resource.describe()} node {self.params.module_node_id}"
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05          # the receive thread's poll: a quick, clean stop
        self.node = self.network.add_node(self.params.module_node_id)
        self.sdo_timeout_s = sdo_timeout_s
        self.realtime = realtime            # the sender thread's scheduling: it carries every stop on this channel
        self.node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
        self.node.sdo.MAX_RETRIES = 1
        self.module = ModuleView()
        self.error: DeviceError | None = None
        self.sent_pairs = 0
        self.sent_at: float | None = None   # when the latest pair was written
        # the latest CHANGE_HISTORY of each: when each new state's first pair was written, and when the sender began
        # to withhold a demand its vouch no longer covered
        self.changes: deque[tuple[float, State]] = deque(maxlen=CHANGE_HISTORY)
        self.withheld: deque[float] = deque(maxlen=CHANGE_HISTORY)
        self._state = State.STOP
        self._valid_until: float | None = None
        self._withholding = False
        self._reset = False
        self._reset_at = 0.0
        self._reset_counters: deque[int] = deque(maxlen=RESET_COUNTERS)
        self._counter = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._status_pairs = PairChecker(self.params.status_cob_ids, STATUS_LENGTH, self.params.srvt_ms / 1000.0)
        self._thread: threading.Thread | None = None
        for cob in self.params.status_cob_ids:
            self.network.subscribe(cob, self._on_status)
        self.network.subscribe(0x700 + self.params.module_node_id, self._on_heartbeat)
        self._connect()

    def _connect(self) -> None:
        self.network.connect()
        assert self.network.notifier is not None
        self.network.notifier.add_listener(_BusErrors(self))

    def _reopen(self) -> None:
        """The bus failed: shut it down, open it afresh (`reopen`) and carry on on the new one; on failure, try again
        later (nothing is sent meanwhile). Shut down first: an adapter still plugged in (a receive error, not a pulled
        adapter) is one adapter under both buses, and the old bus's close command, sent after the new one's open,
        closed it under the new bus: every demand after was refused, and nothing said so."""
        assert self.reopen is not None
        if self.network.bus is not None:
            try:
                self.network.disconnect()   # the notifier stopped, the failed bus shut down
            except Exception:  # noqa: BLE001 - canopen re-raises the receive thread's error (any type) here
                pass
            self.network.bus = None
        try:
            bus = self.reopen()
        except (BringUpError, DeviceError, can.CanError, OSError, ValueError):
            return
        self.network.bus = self.bus = bus
        self._connect()
        self.reopened += 1
        self.error = None

    # ---- bring-up ------------------------------------------------------------------------------------------------

    def _upload(self, index: int, sub: int, what: str) -> int:
        try:
            raw = self.node.sdo.upload(index, sub)
        except SdoCommunicationError:
            raise BringUpError(f"no SDO answer for 0x{index:04X}sub{sub} ({what}) within {self.sdo_timeout_s} s, tried "
                               "twice: is the module powered, on this bus, at this bit rate and node id?",
                               where=self.where) from None
        except SdoAbortedError as err:
            raise BringUpError(f"SDO upload of 0x{index:04X}sub{sub} ({what}) aborted: {err}", where=self.where) \
                from None
        except can.CanError as err:
            raise BringUpError(f"the bus failed during SDO ({what}): {err}", where=self.where) from None
        return int.from_bytes(raw, "little")

    def check_module(self) -> dict[str, int]:
        """Read the module's identity and safety configuration; BringUpError naming the first mismatch."""
        r = self.resource
        found = {name: self._upload(0x1018, sub, name) for sub, name in
                 ((1, "vendor id"), (2, "product code"), (3, "revision"), (4, "serial number"))}
        expected = {"vendor id": r.vendor_id, "product code": r.product_code, "revision": r.revision,
                    "serial number": r.serial}
        for name, want in expected.items():
            if want is not None and found[name] != want:
                raise BringUpError(f"identity mismatch: {name} is 0x{found[name]:08X}, the rig expects 0x{want:08X}",
                                   where=self.where)
        valid = self._upload(0x13FE, 0, "configuration valid")
        if valid != 0xA5:
            raise BringUpError(f"safety configuration not valid: 0x13FE is 0x{valid:02X}, expected 0xA5",
                               where=self.where)
        signatures = r.signatures or expected_signatures(self.params)
        for n in (1, 2):
            got = self._upload(0x13FF, n, f"signature of SRDO {n}")
            if got != signatures[n - 1]:
                raise BringUpError(f"safety configuration signature mismatch: SRDO {n} is 0x{got:04X}, the rig "
                                   f"expects 0x{signatures[n - 1]:04X}", where=self.where)
        p = self.params
        checks = ((0x1301, 2, "SCT of the demand SRDO", p.sct_ms), (0x1301, 3, "SRVT of the demand SRDO", p.srvt_ms),
                  (0x1301, 5, "COB-ID 1 of the demand SRDO", p.demand_cob_ids[0]),
                  (0x1301, 6, "COB-ID 2 of the demand SRDO", p.demand_cob_ids[1]),
                  (0x1302, 5, "COB-ID 1 of the status SRDO", p.status_cob_ids[0]),
                  (0x1302, 6, "COB-ID 2 of the status SRDO", p.status_cob_ids[1]))
        for index, sub, what, want in checks:
            got = self._upload(index, sub, what)
            if got != want:
                raise BringUpError(f"{what} is {got}, the rig expects {want}", where=self.where)
        found["signature 1"], found["signature 2"] = signatures
        return found

    def bring_up(self, timeout_s: float = 2.0) -> dict[str, int]:
        """Check the module, start it (NMT), start sending STOP with the reset request, and wait for its latch to
        clear (the module takes a reset after one SCT of valid stream). Returns what the module reported."""
        found = self.check_module()
        self.node.nmt.send_command(0x01)                     # NMT start the module
        self.start()
        self.request_reset()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.reset_done():
                return found
            time.sleep(0.01)
        s = self.module.status
        state = NMT_STATES.get(self.module.nmt_state or -1, self.module.nmt_state)
        detail = (f"its status: fault {_fault_name(s.fault)}, flags {int(s.flags):#x}" if s else
                  f"no status SRDO (NMT state {state})")
        raise BringUpError(f"the module did not clear its safe-state latch within {timeout_s} s after NMT start and "
                           f"the reset request; {detail}", where=self.where)

    # ---- the demand stream ---------------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="can-safety-sender", daemon=True)
            self._thread.start()

    def demand(self, state: State | str) -> None:
        """Ask for `state` (a `State` or its name): never blocks; a change goes out at once on the sender thread."""
        state = State[state] if isinstance(state, str) else State(state)
        with self._lock:
            changed = state != self._state
            self._state = state
        if changed:
            self._wake.set()

    def vouch(self, valid_until: float | None) -> None:
        """Until when (`time.monotonic()` s) the current demand may still be sent, unless it is STOP; None: always.
        Never blocks; a sender withholding a lapsed demand sends it again at once."""
        self._valid_until = valid_until
        if self._withholding:
            self._wake.set()

    def recover(self) -> None:
        """After a module reset or an NMT fault: start the module again (NMT) and ask for the reset. One frame on
        the bus: call it from a thread that may wait on the bus, not the supervisor's."""
        if self.module.nmt_state != 0x05:
            self.node.nmt.send_command(0x01)
        self.request_reset()

    def request_reset(self) -> None:
        """Carry the reset request in the demands until the module reports its latch cleared."""
        self._reset_at = time.monotonic()
        self._reset_counters.clear()
        self._reset = True
        self._wake.set()

    @property
    def demanded(self) -> State:
        return self._state

    def _run(self) -> None:
        if self.realtime is not None:
            self.realtime.apply("the CAN safety channel's sender")
        refresh = self.params.refresh_ms / 1000.0
        last_sent: State | None = None
        reopen_at = 0.0
        while not self._stop.is_set():
            if self.error is not None and self.reopen is not None and time.monotonic() >= reopen_at:
                reopen_at = time.monotonic() + REOPEN_S
                self._reopen()
            if self.network.bus is None:    # shut down for a reopen that has not succeeded yet
                self._wake.wait(refresh)
                continue
            self._wake.clear()              # before reading the state: a change after this wakes the next round
            with self._lock:
                state = self._state
            until = self._valid_until
            if state is not State.STOP and until is not None and time.monotonic() > until:
                if not self._withholding:
                    self._withholding = True
                    self.withheld.append(time.monotonic())
                self._wake.wait(refresh)
                continue
            self._withholding = False
            if self._reset and self.reset_done():
                self._reset = False
            self._counter = (self._counter + 1) & 0xFF
            if self._reset:
                self._reset_counters.append(self._counter)
            demand = Demand(state, self._counter, self.params.module_node_id, self.params.host_address, self._reset)
            try:
                for cob_id, data in pair(self.params.demand_cob_ids, demand.payload()):
                    self.network.send_message(cob_id, data)
                self.sent_pairs += 1
                self.sent_at = time.monotonic()
                if state != last_sent:
                    self.changes.append((time.monotonic(), state))
                    last_sent = state
            except Exception as err:  # noqa: BLE001 - canopen's send re-raises the receive thread's error, any type
                if self.error is None:
                    self.error = DeviceDisconnected(f"sending the demand SRDO failed: {err!r}", where=self.where)
            self._wake.wait(refresh)

    def gfc(self) -> None:
        """The global fail-safe command: every safety node takes its safe state (and latches it) at once."""
        self.network.send_message(0x001, b"")

    # ---- what comes back -----------------------------------------------------------------------------------------

    def _on_status(self, can_id: int, data: bytearray, timestamp: float) -> None:
        now = time.monotonic()
        stamp = timestamp if 0.0 < now - timestamp < 1.0 else now     # the bus's stamp where it is on this clock
        result = self._status_pairs.feed(can_id, bytes(data), stamp)
        if isinstance(result, Fault):
            self.module.pair_faults[result.name] = self.module.pair_faults.get(result.name, 0) + 1
        elif result is not None:
            status = Status.from_payload(result)
            if status is not None and status.source == self.params.module_node_id:
                self.module.status, self.module.status_at = status, time.monotonic()

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) >= 1:
            self.module.nmt_state = data[0] & 0x7F
            self.module.heartbeat_at = time.monotonic()
            if data[0] == 0:
                self.module.boot_ups += 1

    def reset_done(self) -> bool:
        """The module has reported its latch clear in a status SRDO that answers the last reset request: one whose
        last accepted demand carried it. Not merely one heard since: a status the module sent before it latched, read
        late by a busy host after the request, says "not latched" too, and would end the request before the module
        ever saw it."""
        s, at = self.module.status, self.module.status_at
        return s is not None and at is not None and at > self._reset_at and not (s.flags & StatusFlags.LATCHED) \
            and s.last_counter in self._reset_counters

    def describe(self) -> str:
        """Where the channel stands, in one line for a failure's message: what it sent and heard, and where its
        sender is if it is not sending."""
        now = time.monotonic()

        def ago(t: float | None) -> str:
            return "never" if t is None else f"{now - t:.2f} s ago"

        parts = [f"{self.sent_pairs} demand pairs sent, the latest {ago(self.sent_at)}",
                 f"module status heard {ago(self.module.status_at)}", f"error: {self.error}",
                 f"reopened {self.reopened} times", f"demanded {self._state.name}"]
        thread = self._thread
        frame = sys._current_frames().get(thread.ident) if thread is not None and thread.ident is not None else None
        if thread is None or not thread.is_alive() or frame is None:
            parts.append("the sender thread is not running")
        else:
            stack = traceback.extract_stack(frame)[-4:]
            parts.append("its sender at " + " < ".join(f"{f.filename.rsplit('/', 1)[-1]}:{f.lineno} {f.name}"
                                                      for f in reversed(stack)))
        return "; ".join(parts)

    def status_fresh(self, now: float | None = None) -> bool:
        at = self.module.status_at
        now = time.monotonic() if now is None else now
        return at is not None and now - at <= self.params.status_sct_ms / 1000.0

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self.network.disconnect()
        except (can.CanError, OSError):
            pass


class _BusErrors(can.Listener):
    """Takes the receive thread's bus errors (a vanished port) so they are reported once, not as a traceback."""

    def __init__(self, channel: SafetyChannel) -> None:
        self.channel = channel

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        if self.channel.error is None:
            self.channel.error = DeviceDisconnected(f"receiving failed: {exc}", where=self.channel.where)
        time.sleep(0.1)                 # the notifier retries: keep a dead port from spinning


def _fault_name(fault: Fault | int) -> str:
    return fault.name if isinstance(fault, Fault) else f"0x{fault:02X}"
