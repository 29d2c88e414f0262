"""The two SRDOs of the safety channel: the host's demand and the module's status, and the consumer's checks.

An SRDO is two CAN frames on a COB-ID pair: the odd id carries the data, the even id right after it the bitwise
inverse. `encode_*` give the pair; `PairChecker` is the consumer's side for one pair (inversion, order, SRVT,
length), `DemandChecker` adds what SRDO alone misses (the application counter against repetition and sequence
errors, the addresses against masquerade and addressing errors, a state code whose values are 4 bits apart) and
the SCT. Every check takes `now_s` from the caller, so the logic has no clock of its own; hostile frames never
raise: they give a `Fault`.

Demand (host -> module, 5 bytes):  state, counter, destination node, source address, reset request.
Status (module -> host, 7 bytes):  outputs, applied state, last accepted counter, fault, own counter, source, flags.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

from hil.can.params import GFC_COB_ID, ChannelParams

DEMAND_LENGTH = 5
STATUS_LENGTH = 7
RESET_REQUEST = 0x5A


class State(IntEnum):
    """The demanded (or applied) state; the codes are 4 bits apart, and every other value means STOP."""

    STOP = 0x00
    REDUCED = 0x3C
    RUN = 0xA5


class Fault(IntEnum):
    """Why the module is in its safe state (the status SRDO's fault byte); 0 is none."""

    NONE = 0
    BOOT = 1            # powered up or reset: latched until the first reset
    SCT = 2             # no valid demand SRDO within the SCT (loss, delay, bus-off, dead host)
    SRVT = 3            # the inverted frame came later than SRVT after the normal one
    INVERSION = 4       # the second frame is not the bitwise inverse of the first (corruption)
    LENGTH = 5          # a frame of the wrong length on the pair
    PAIR = 6            # a normal frame after a normal one, or an inverted frame with no normal one
    REPETITION = 7      # the counter did not advance (a repeated or stuck pair)
    SEQUENCE = 8        # the counter jumped (lost, reordered or inserted pairs)
    ADDRESS = 9         # the demand names another module (addressing)
    SOURCE = 10         # the demand names another producer (masquerade)
    STATE = 11          # a state code that is none of STOP / REDUCED / RUN
    GFC = 12            # the global fail-safe command
    NMT = 13            # the module left OPERATIONAL
    CONFIG = 14         # configuration not valid (0x13FE) or signature mismatch (0x13FF)


class Outputs(IntFlag):
    """The module's output lines (high = permission), two channels each, as the status SRDO reports them."""

    SAFEGUARD_A = 1 << 0
    SAFEGUARD_B = 1 << 1
    REDUCED_A = 1 << 2       # the Reduced Mode input is active LOW: high = normal limits
    REDUCED_B = 1 << 3


class StatusFlags(IntFlag):
    LATCHED = 1 << 0         # safe state latched, waiting for a reset
    OPERATIONAL = 1 << 1     # NMT OPERATIONAL
    RESET_READY = 1 << 2     # the demand stream has been valid long enough for a reset to be accepted


def outputs_for(state: State) -> Outputs:
    if state == State.RUN:
        return Outputs.SAFEGUARD_A | Outputs.SAFEGUARD_B | Outputs.REDUCED_A | Outputs.REDUCED_B
    if state == State.REDUCED:
        return Outputs.SAFEGUARD_A | Outputs.SAFEGUARD_B
    return Outputs(0)


def state_code(value: int) -> State | None:
    try:
        return State(value)
    except ValueError:
        return None


@dataclass(frozen=True)
class Demand:
    state: State
    counter: int
    destination: int
    source: int
    reset: bool = False

    def payload(self) -> bytes:
        return bytes((int(self.state), self.counter & 0xFF, self.destination & 0xFF, self.source & 0xFF,
                      RESET_REQUEST if self.reset else 0))


@dataclass(frozen=True)
class Status:
    outputs: Outputs
    applied: State
    last_counter: int
    fault: Fault | int
    counter: int
    source: int
    flags: StatusFlags

    def payload(self) -> bytes:
        return bytes((int(self.outputs) & 0xFF, int(self.applied), self.last_counter & 0xFF, int(self.fault) & 0xFF,
                      self.counter & 0xFF, self.source & 0xFF, int(self.flags) & 0xFF))

    @classmethod
    def from_payload(cls, data: bytes) -> Status | None:
        """A status from a checked pair's data; None if it is not 7 bytes."""
        if len(data) != STATUS_LENGTH:
            return None
        applied = state_code(data[1]) or State.STOP
        fault: Fault | int = Fault(data[3]) if data[3] in Fault._value2member_map_ else data[3]
        return cls(Outputs(data[0] & 0x0F), applied, data[2], fault, data[4], data[5], StatusFlags(data[6] & 0x07))


def invert(data: bytes) -> bytes:
    return bytes(b ^ 0xFF for b in data)


def pair(cob_ids: tuple[int, int], payload: bytes) -> tuple[tuple[int, bytes], tuple[int, bytes]]:
    """The two frames (COB-ID, data) of one SRDO."""
    return (cob_ids[0], bytes(payload)), (cob_ids[1], invert(payload))


def decode_demand(data: bytes) -> Demand | Fault:
    """A demand from a checked pair's data, or the fault its fields show (addresses are checked by the caller)."""
    if len(data) != DEMAND_LENGTH:
        return Fault.LENGTH
    state = state_code(data[0])
    if state is None:
        return Fault.STATE
    return Demand(state, data[1], data[2], data[3], data[4] == RESET_REQUEST)


class PairChecker:
    """The consumer's check of one COB-ID pair: order, SRVT, length and inversion. Returns the normal frame's data
    once a pair is complete and valid, a `Fault` when the pair breaks a rule, None while a pair is half-way."""

    def __init__(self, cob_ids: tuple[int, int], length: int, srvt_s: float) -> None:
        self.cob_ids = cob_ids
        self.length = length
        self.srvt_s = srvt_s
        self._normal: tuple[bytes, float] | None = None

    def wants(self, cob_id: int) -> bool:
        return cob_id in self.cob_ids

    def reset(self) -> None:
        self._normal = None

    def feed(self, cob_id: int, data: bytes, now_s: float) -> bytes | Fault | None:
        data = bytes(data)
        if cob_id == self.cob_ids[0]:
            had = self._normal is not None
            self._normal = (data, now_s)
            if had:
                return Fault.PAIR
            if len(data) != self.length:
                self._normal = None
                return Fault.LENGTH
            return None
        if cob_id != self.cob_ids[1]:
            return None
        normal, self._normal = self._normal, None
        if normal is None:
            return Fault.PAIR
        if len(data) != self.length:
            return Fault.LENGTH
        if now_s - normal[1] > self.srvt_s:
            return Fault.SRVT
        if data != invert(normal[0]):
            return Fault.INVERSION
        return normal[0]

    def pending_since(self) -> float | None:
        """When the normal frame of a half-way pair came (the SRVT runs from it)."""
        return None if self._normal is None else self._normal[1]


class DemandChecker:
    """The module's check of the host's demand stream: the pair, the fields, the counter and the SCT.

    `feed` returns a valid `Demand`, a `Fault`, or None (nothing decided yet); `expired(now_s)` tells whether the
    SCT or a pending pair's SRVT has run out. The first valid pair after `restart` sets the counter's baseline.
    """

    def __init__(self, params: ChannelParams) -> None:
        self.params = params
        self.pairs = PairChecker(params.demand_cob_ids, DEMAND_LENGTH, params.srvt_ms / 1000.0)
        self.last_counter: int | None = None
        self.last_valid_s: float | None = None
        self.valid_since_s: float | None = None

    def restart(self, now_s: float) -> None:
        """Start watching afresh (OPERATIONAL entered, or a reset accepted): the SCT runs from `now_s`."""
        self.pairs.reset()
        self.last_counter = None
        self.last_valid_s = now_s
        self.valid_since_s = None

    def wants(self, cob_id: int) -> bool:
        return cob_id == GFC_COB_ID or self.pairs.wants(cob_id)

    def feed(self, cob_id: int, data: bytes, now_s: float) -> Demand | Fault | None:
        if cob_id == GFC_COB_ID:
            return Fault.GFC if len(data) == 0 else None
        checked = self.pairs.feed(cob_id, data, now_s)
        if checked is None or isinstance(checked, Fault):
            if isinstance(checked, Fault):
                self.valid_since_s = None
            return checked
        demand = decode_demand(checked)
        if isinstance(demand, Fault):
            self.valid_since_s = None
            return demand
        if demand.destination != self.params.module_node_id:
            self.valid_since_s = None
            return Fault.ADDRESS
        if demand.source != self.params.host_address:
            self.valid_since_s = None
            return Fault.SOURCE
        if self.last_counter is not None:
            if demand.counter == self.last_counter:
                self.valid_since_s = None
                return Fault.REPETITION
            if demand.counter != (self.last_counter + 1) & 0xFF:
                self.valid_since_s = None
                self.last_counter = demand.counter
                return Fault.SEQUENCE
        self.last_counter = demand.counter
        self.last_valid_s = now_s
        if self.valid_since_s is None:
            self.valid_since_s = now_s
        return demand

    def deadline_s(self) -> float | None:
        """When the SCT (or a pending pair's SRVT) runs out if nothing valid comes; None before `restart`."""
        if self.last_valid_s is None:
            return None
        deadline = self.last_valid_s + self.params.sct_ms / 1000.0
        pending = self.pairs.pending_since()
        if pending is not None:
            deadline = min(deadline, pending + self.params.srvt_ms / 1000.0)
        return deadline

    def expired(self, now_s: float) -> Fault | None:
        if self.last_valid_s is None:
            return None
        pending = self.pairs.pending_since()
        if pending is not None and now_s - pending > self.params.srvt_ms / 1000.0:
            self.pairs.reset()
            self.valid_since_s = None
            return Fault.SRVT
        if now_s - self.last_valid_s > self.params.sct_ms / 1000.0:
            self.valid_since_s = None
            self.last_valid_s = now_s          # one fault per SCT without a valid pair; the counter resyncs
            self.last_counter = None
            return Fault.SCT
        return None

    def healthy_for_s(self, now_s: float) -> float:
        """How long the stream has been valid without a break (a reset needs at least one SCT of it)."""
        return 0.0 if self.valid_since_s is None else now_s - self.valid_since_s
