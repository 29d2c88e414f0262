"""The emulated CAN side of a cell: bus, USB-CAN adapter on a pty, safety I/O module, a rogue node and a recorder.

`CanNetwork(params, on_outputs=..., log_path=...)` starts them; `channel` is the adapter's pty for the host's
python-can `slcan` bus; `on_outputs(outputs, t)` is the module's wiring (the robot's safety inputs);
`inject(name)` starts a fault (`hil.can.emulator.faults`) and returns when (`t`, time.monotonic(), comparable across
processes on one host); `clear()` lifts the faults on the bus, plugs an unplugged adapter back in and takes the
host's adapter out of bus-off, as a technician fixing the wiring would; the recorder writes every frame (and error
frame) on the bus in a python-can log format (candump `.log`, `.asc`, `.blf` by the file's suffix).

With `link_path`, `channel` is that path, a symbolic link to the adapter's pty that follows it when the adapter is
plugged back in (a new pty), as udev's `/dev/serial/by-id/` link follows a real adapter's new tty.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.can.emulator.bus import EmulatedBus, Tap
from hil.can.emulator.faults import DemandRecorder, can_faults
from hil.can.emulator.module import RESET_BY_SRDO, SafetyModule
from hil.can.emulator.slcan import SlcanAdapter
from hil.can.params import ChannelParams
from hil.can.records import CanRecorder
from hil.can.srdo import Outputs
from hil.faults import Injected


class CanNetwork:
    def __init__(self, params: ChannelParams | None = None, *,
                 on_outputs: Callable[[Outputs, float], None] | None = None, log_path: str | Path | None = None,
                 eds: str | Path | None = None, reset_source: int = RESET_BY_SRDO,
                 link_path: str | Path | None = None) -> None:
        self.params = params or ChannelParams()
        self.bus = EmulatedBus(self.params.bitrate)
        self.recorder_tap = DemandRecorder(self.params.demand_cob_ids)
        self.bus.add_tap(self.recorder_tap)
        self.recorder = CanRecorder(self.bus.attach("recorder"), log_path) if log_path else None
        self.module = SafetyModule(self.bus.attach("module"), self.params, eds=eds, on_outputs=on_outputs,
                                   reset_source=reset_source)
        self.adapter = SlcanAdapter(self.bus, "slcan")
        self.link_path = None if link_path is None else Path(link_path)
        self._link()
        self.rogue = self.bus.attach("rogue", receives=False)      # it only sends: nobody reads its queue
        self.injected: list[str] = []
        self._fault_taps: list[Tap] = []
        self.faults = can_faults(self)

    @property
    def channel(self) -> str:
        return str(self.link_path) if self.link_path is not None else self.adapter.path

    def _link(self) -> None:
        if self.link_path is not None:
            new = self.link_path.with_name(self.link_path.name + ".new")
            new.unlink(missing_ok=True)
            os.symlink(self.adapter.path, new)
            os.replace(new, self.link_path)

    def unplug(self) -> None:
        """Pull the adapter out: its port vanishes, and with it the link (as udev removes the by-id link)."""
        self.adapter.unplug()
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)

    def replug(self) -> None:
        """Plug an unplugged adapter back in: the same adapter on a new pty (`channel` follows it with a link)."""
        if self.adapter.plugged:
            return
        old = self.adapter
        self.adapter = SlcanAdapter(self.bus, old.port_name, serial=old.serial, version=old.version)
        self._link()

    @property
    def host_port(self) -> str:
        return self.adapter.port_name

    def reset_module(self) -> None:
        self.module.power_cycle()

    def inject(self, name: str, /, **params: Any) -> Injected:
        """Start fault `name` (`hil.can.emulator.faults`); `Injected.t` is when, comparable across processes."""
        before = list(self.bus.taps)
        injected = self.faults.inject(name, **params)
        self._fault_taps += [tap for tap in self.bus.taps if tap not in before]
        self.injected.append(name)
        return injected

    def clear(self) -> None:
        """Lift every fault on the bus, plug the adapter back in and recover its controller from bus-off; the module
        keeps its latch (the host's reset clears it)."""
        for tap in self._fault_taps:
            self.bus.remove_tap(tap)
        self._fault_taps = []
        if self.adapter.plugged:
            self.adapter.port.recover()
        else:
            self.replug()
        self.injected.clear()

    def state(self) -> dict[str, Any]:
        m = self.module
        return {"outputs": int(m.outputs), "fault": m.fault.name, "latched": m.latched, "applied": m.applied.name,
                "operational": m.operational, "bus_load": round(self.bus.load(), 4),
                "error_frames": self.bus.error_frames, "adapter_plugged": self.adapter.plugged,
                "faults": [f"{e.detail}" for e in m.faults()[-5:]], "injected": list(self.injected)}

    def close(self) -> None:
        self.adapter.close()
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)
        self.module.close()
        self.rogue.shutdown()
        if self.recorder is not None:
            self.recorder.close()
        self.bus.close()
