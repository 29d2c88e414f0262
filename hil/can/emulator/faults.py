"""Fault injection on the emulated safety channel: IEC 61784-3's communication errors, and the cell's own.

`inject(world, name)` starts one fault on a running `CanWorld` and returns what it did; `FAULTS` lists the names.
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
from typing import TYPE_CHECKING, Any

import can

from hil.can.emulator.bus import Verdict
from hil.can.srdo import Demand, State, pair

if TYPE_CHECKING:
    from hil.can.emulator.network import CanWorld

FAULTS = ("corruption", "repetition", "sequence", "loss", "delay", "insertion", "masquerade", "addressing",
          "bus_off", "adapter_unplugged", "module_reset")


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


def inject(world: CanWorld, name: str, **args: Any) -> dict[str, Any]:
    """Start fault `name` (see the table); ValueError for an unknown name."""
    p = world.params
    cob1, cob2 = p.demand_cob_ids
    demand_ids = {cob1, cob2}
    bus = world.bus
    host = world.adapter.port_name
    if name == "corruption":
        state = {"n": 0}

        def corrupt(msg: can.Message, source: str) -> Verdict | None:
            if source != host or msg.arbitration_id != cob2 or state["n"] >= 2:
                return None
            state["n"] += 1
            if state["n"] == 1:
                return Verdict(error=True)
            data = bytearray(msg.data)
            data[0] ^= 0x01
            return Verdict(deliver=[_message(msg.arbitration_id, bytes(data))])
        bus.add_tap(corrupt)
        return {"error_frames": 1, "undetected": 1}
    if name == "repetition":
        stuck: dict[int, can.Message] = {}

        def repeat(msg: can.Message, source: str) -> Verdict | None:
            if source != host or msg.arbitration_id not in demand_ids:
                return None
            if len(stuck) < 2:
                stuck.setdefault(msg.arbitration_id, msg)
                return None
            return Verdict(deliver=[stuck[msg.arbitration_id]])
        bus.add_tap(repeat)
        return {}
    if name == "sequence":
        held: list[can.Message] = []
        done = {"v": False}

        def reorder(msg: can.Message, source: str) -> Verdict | None:
            if done["v"] or source != host or msg.arbitration_id not in demand_ids:
                return None
            if not held and msg.arbitration_id != cob1:
                return None                   # start with a whole pair
            if len(held) < 2:
                held.append(msg)
                return Verdict(deliver=[])
            if msg.arbitration_id == cob2:
                done["v"] = True
                return Verdict(deliver=[msg, *held])
            return None
        bus.add_tap(reorder)
        return {}
    if name == "loss":
        bus.add_tap(lambda msg, source: Verdict(deliver=[]) if source == host and msg.arbitration_id in demand_ids
                    else None)
        return {}
    if name == "delay":
        delay_s = float(args.get("delay_s", 3 * p.sct_ms / 1000.0))
        bus.add_tap(lambda msg, source: Verdict(delay_s=delay_s) if source == host and msg.arbitration_id in
                    demand_ids else None)
        return {"delay_s": delay_s}
    if name == "insertion":
        stale = world.recorder_tap.oldest()
        if stale is None:
            raise ValueError("insertion needs a demand pair seen on the bus first")
        for cob_id, data in pair(p.demand_cob_ids, stale):
            world.rogue.send(_message(cob_id, data))
        return {"counter": stale[1]}
    if name in ("masquerade", "addressing"):
        last = world.recorder_tap.pairs[-1] if world.recorder_tap.pairs else bytes(5)
        counter = (last[1] + 1) & 0xFF
        if name == "masquerade":
            demand = Demand(State.RUN, counter, p.module_node_id, (p.host_address + 1) & 0xFF)
        else:
            demand = Demand(State.RUN, counter, (p.module_node_id % 127) + 1, p.host_address)
        for cob_id, data in pair(p.demand_cob_ids, demand.payload()):
            world.rogue.send(_message(cob_id, data))
        return {"payload": demand.payload().hex()}
    if name == "bus_off":
        bus.add_tap(lambda msg, source: Verdict(error=True) if source == host else None)
        return {}
    if name == "adapter_unplugged":
        world.unplug()
        return {}
    if name == "module_reset":
        world.module.power_cycle()
        return {}
    raise ValueError(f"unknown CAN fault {name!r}: expected one of {', '.join(FAULTS)}")
