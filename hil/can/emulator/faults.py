"""Fault injection on the emulated safety channel: IEC 61784-3's communication errors, and the cell's own.

`can_faults(network)` is the registry (`hil.faults`) of a running network's faults, one handler each; `FAULTS` lists
the names.
Each is made where it happens in a real cell: in the bus (a tap on the wire), in the adapter, in the module, or by
a rogue node on the bus.

| name | where | what | the module's answer |
| --- | --- | --- | --- |
| corruption | bus | the next demand frame gets a bit error (error frame, resent), then one bit flips unseen by the CRC | INVERSION |
| repetition | bus | a stuck producer: one demand pair is delivered again in place of every later one | REPETITION |
| sequence | bus | a demand pair is held and delivered after the next one | SEQUENCE |
| loss | bus | every demand frame is lost | SCT (SRVT when the loss begins between a pair's two frames) |
| delay | bus | demand frames are held for 3 SCT (a gateway's queue) | SCT |
| insertion | rogue node | a stale demand pair (recorded earlier) is sent again | REPETITION or SEQUENCE |
| masquerade | rogue node | a well-formed pair on the demand COB-IDs from another producer address | SOURCE |
| addressing | rogue node | a well-formed pair meant for another module (node id + 1) | ADDRESS |
| bus_off | bus | every frame of the host's adapter fails: its error counter passes 255 | SCT |
| adapter_unplugged | adapter | the USB-CAN adapter is pulled: its port vanishes | SCT |
| module_reset | module | the module resets: outputs off at once, boot-up, PRE-OPERATIONAL | BOOT |
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from functools import partial
from typing import Any, Protocol

import can

from hil.can.emulator.bus import EmulatedBus, Verdict
from hil.can.params import ChannelParams
from hil.can.srdo import Demand, State, pair
from hil.faults import FaultRegistry


class Network(Protocol):
    """What the faults reach of a running network: where each one happens in a real cell."""

    @property
    def params(self) -> ChannelParams: ...

    @property
    def bus(self) -> EmulatedBus: ...

    @property
    def recorder_tap(self) -> DemandRecorder: ...

    @property
    def rogue(self) -> can.BusABC: ...         # a node of the network's own, on the same bus

    @property
    def host_port(self) -> str: ...            # the bus port name of the host's adapter

    def unplug(self) -> None: ...

    def reset_module(self) -> None: ...


class DemandRecorder:
    """A tap that keeps the demand pairs seen on the wire (for stale copies); it never changes a frame."""

    def __init__(self, cob_ids: tuple[int, int], keep: int = 64) -> None:
        self.cob_ids = cob_ids
        self.keep = keep
        self.pairs: list[bytes] = []
        self._lock = threading.Lock()

    def __call__(self, msg: can.Message, source: str) -> Verdict | None:
        if msg.arbitration_id == self.cob_ids[0] and not msg.is_remote_frame:
            with self._lock:
                self.pairs.append(bytes(msg.data))
                del self.pairs[:-self.keep]
        return None

    def oldest(self) -> bytes | None:
        with self._lock:
            return self.pairs[0] if self.pairs else None


def _message(cob_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)


def _demand_tap(net: Network, verdict: Callable[[can.Message], Verdict | None]) -> None:
    """A tap applying `verdict` to the host's demand frames only."""
    ids, host = set(net.params.demand_cob_ids), net.host_port

    def tap(msg: can.Message, source: str) -> Verdict | None:
        return verdict(msg) if source == host and msg.arbitration_id in ids else None
    net.bus.add_tap(tap)


def corruption(net: Network) -> dict[str, Any]:
    """A bit error the CRC catches (an error frame, the frame resent), then one bit flip it misses."""
    cob2, n = net.params.demand_cob_ids[1], [0]

    def corrupt(msg: can.Message) -> Verdict | None:
        if msg.arbitration_id != cob2 or n[0] >= 2:
            return None
        n[0] += 1
        if n[0] == 1:
            return Verdict(error=True)
        data = bytearray(msg.data)
        data[0] ^= 0x01
        return Verdict(deliver=[_message(msg.arbitration_id, bytes(data))])
    _demand_tap(net, corrupt)
    return {"error_frames": 1, "undetected": 1}


def repetition(net: Network) -> dict[str, Any]:
    """A stuck producer: the first demand pair seen is delivered in place of every later one."""
    stuck: dict[int, can.Message] = {}

    def repeat(msg: can.Message) -> Verdict | None:
        if len(stuck) < 2:
            stuck.setdefault(msg.arbitration_id, msg)
            return None
        return Verdict(deliver=[stuck[msg.arbitration_id]])
    _demand_tap(net, repeat)
    return {}


def sequence(net: Network) -> dict[str, Any]:
    """One whole demand pair held back and delivered after the next one."""
    cob1, cob2 = net.params.demand_cob_ids
    held: list[can.Message] = []
    done = [False]

    def reorder(msg: can.Message) -> Verdict | None:
        if done[0] or (not held and msg.arbitration_id != cob1):    # start with a whole pair
            return None
        if len(held) < 2:
            held.append(msg)
            return Verdict(deliver=[])
        if msg.arbitration_id == cob2:
            done[0] = True
            return Verdict(deliver=[msg, *held])
        return None
    _demand_tap(net, reorder)
    return {}


def loss(net: Network) -> dict[str, Any]:
    _demand_tap(net, lambda msg: Verdict(deliver=[]))
    return {}


def delay(net: Network, delay_s: float | None = None) -> dict[str, Any]:
    """Demand frames held for `delay_s` (default 3 SCT), as a gateway's queue would."""
    held_s = 3 * net.params.sct_ms / 1000.0 if delay_s is None else float(delay_s)
    _demand_tap(net, lambda msg: Verdict(delay_s=held_s))
    return {"delay_s": held_s}


def insertion(net: Network) -> dict[str, Any]:
    """A stale demand pair, recorded earlier on the wire, sent again by a rogue node."""
    stale = net.recorder_tap.oldest()
    if stale is None:
        raise ValueError("insertion needs a demand pair seen on the bus first")
    for cob_id, data in pair(net.params.demand_cob_ids, stale):
        net.rogue.send(_message(cob_id, data))
    return {"counter": stale[1]}


def _rogue_demand(net: Network, destination: int, source: int) -> dict[str, Any]:
    """A well-formed RUN demand with the next counter, from `source` to `destination`, sent by the rogue node."""
    p, pairs = net.params, net.recorder_tap.pairs
    counter = ((pairs[-1] if pairs else bytes(5))[1] + 1) & 0xFF
    demand = Demand(State.RUN, counter, destination, source)
    for cob_id, data in pair(p.demand_cob_ids, demand.payload()):
        net.rogue.send(_message(cob_id, data))
    return {"payload": demand.payload().hex()}


def masquerade(net: Network) -> dict[str, Any]:
    return _rogue_demand(net, net.params.module_node_id, (net.params.host_address + 1) & 0xFF)


def addressing(net: Network) -> dict[str, Any]:
    return _rogue_demand(net, (net.params.module_node_id % 127) + 1, net.params.host_address)


def bus_off(net: Network) -> dict[str, Any]:
    """Every frame of the host's adapter fails, so its error counter passes 255."""
    host = net.host_port
    net.bus.add_tap(lambda msg, source: Verdict(error=True) if source == host else None)
    return {}


def adapter_unplugged(net: Network) -> dict[str, Any]:
    net.unplug()
    return {}


def module_reset(net: Network) -> dict[str, Any]:
    net.reset_module()
    return {}


_HANDLERS: dict[str, Callable[..., dict[str, Any]]] = {
    f.__name__: f for f in (corruption, repetition, sequence, loss, delay, insertion, masquerade, addressing,
                            bus_off, adapter_unplugged, module_reset)}
FAULTS = tuple(_HANDLERS)


def can_faults(net: Network) -> FaultRegistry:
    """The registry of `net`'s faults, each handler bound to it."""
    return FaultRegistry("CAN network", {name: partial(f, net) for name, f in _HANDLERS.items()})
