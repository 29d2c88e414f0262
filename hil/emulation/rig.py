"""The emulated rig: every device of a rig description, as emulators wired together the way the board wires them.

`EmulatedRig(description)` builds the radar modules (a `ModuleHost`, `LocalModules` unless one is given), the boot
sequencer's MCU, the USB tree (a pyusb backend) and the serial-port provider, and hands the drivers the same three
things a bench gives them (`devices`): a HID device factory, a pyusb backend and a port provider.

The wiring it models: each module's 5 V passes its hub port's power switch, then its sequencer channel's opto switch
(the PCB's exact routing of the hub's power enables is UNVERIFIED), so cutting either one powers the module off. A
powered module boots (its banner after the rig's `enumeration_delay_s + boot_delay_s`) and its CP2105 enumerates at
the hub port its USB cable is in after `enumeration_delay_s`; the sequencer lives on its own hub port and resets
when that port loses VBUS. Faults a bench shows now and then can be set up on purpose: a dead or hung module
(through the module host), a CP2105 that never enumerates, a cable in the wrong hub port, DIP switches, a sequencer
that does not answer, a hub whose ports switch ganged or not at all.

The sequencer is the Python model (`[emulation] sequencer = "model"`, the default) or the board's own firmware
under simavr (`"firmware"`, real time): then the firmware's enable pins switch the modules' power, and the USB tree
shows the descriptors the firmware itself sent when the harness enumerated it.
"""

from __future__ import annotations

import threading
from typing import Any

from serial.tools.list_ports_common import ListPortInfo

from hil.errors import InputError
from hil.faults import FaultRegistry, Injected
from hil.radar.emulator.host import LocalModules, ModuleHost
from hil.rig import RigDescription, RigDevices
from hil.scenes.catalog import make_scene
from hil.sequencer.emulator.model import DEFAULT_SERIAL, SequencerEmulator
from hil.usb.emulator import devices
from hil.usb.emulator.tree import EmulatedUsb


def module_serial(slot: int) -> str:
    """The CP2105 serial number of the emulated module in `slot` (the shape of a real one: 8 hex digits)."""
    return f"00E2{0x4280 + slot:04X}"


class EmulatedRig:
    """The emulated devices of one rig, powered as the board powers them; all modules start off."""

    def __init__(self, description: RigDescription, *, host: ModuleHost | None = None,
                 power_switching: str | None = None) -> None:
        if not description.emulated:
            raise InputError("an emulated rig needs a rig description of kind \"emulated\"", path=str(description.path))
        self.description = description
        board = self.board = description.board
        e = description.emulation
        n = len(board.slots)
        self.enumeration_delay_s = e.enumeration_delay_s
        self.host: ModuleHost = host if host is not None else LocalModules(
            range(n), board=board, scene=make_scene(e.scene), firmware=description.radar_firmware,
            boot_delay_s=e.enumeration_delay_s + e.boot_delay_s, wire_pacing=e.wire_pacing)
        self._owns_host = host is None
        self.serials = {s.index: description.ports(s.index).serial or module_serial(s.index) for s in board.slots}
        self.cabling = {s.index: s.hub_port for s in board.slots}     # the hub port each module's cable is in
        self.unenumerable: set[int] = set()
        self.wiring_faults = FaultRegistry("emulated rig", {"no_enumeration": self._no_enumeration, "cable": self._cable})
        self._switch = [False] * n
        self._powered = [False] * n
        self._lock = threading.RLock()
        self.usb = EmulatedUsb(board, description.hub_location,
                               power_switching=power_switching or e.hub_power_switching)
        seq = board.sequencer
        serial = description.sequencer.serial or DEFAULT_SERIAL
        if e.sequencer == "firmware":
            from hil.sequencer.emulator.simavr import FirmwareSequencer
            self.sequencer: SequencerEmulator | FirmwareSequencer = FirmwareSequencer(
                n, vid=seq.id.vid, pid=seq.id.pid, serial=serial, on_power=self._on_switch, speed=1.0)
            d = self.sequencer.descriptors
            assert d is not None
            model = devices.from_descriptors(d.device, d.configuration, d.strings, d.hid_report)
        else:
            self.sequencer = SequencerEmulator(n, vid=seq.id.vid, pid=seq.id.pid, serial=serial,
                                               on_power=self._on_switch)
            model = devices.sequencer(board, serial)
        self.usb.plug(seq.hub_port, model, after_s=0.0, tag="sequencer")
        self.usb.on_port_power.append(self._on_vbus)

    # -- what the drivers get --------------------------------------------------------------------------------

    @property
    def devices(self) -> RigDevices:
        return RigDevices(hid_factory=self.sequencer.device, usb_backend=self.usb, port_provider=self.serial_ports)

    def serial_ports(self) -> list[ListPortInfo]:
        """pyserial's records for every CP2105 the host sees now: the emulated counterpart of `comports()`."""
        radar = self.board.radar_usb
        out = []
        for port in range(1, self.board.hub.ports + 1):
            seen = self.usb.enumerated(port)
            if seen is None:
                continue
            model, slot = seen
            if not isinstance(slot, int):          # not a module's bridge (the sequencer, say)
                continue
            ptys = self.host.ports(slot)
            if ptys is None:
                continue              # the module's UARTs are gone (disconnected) though its bridge enumerated
            for iface, device in ((radar.cli_interface, ptys[0]), (radar.data_interface, ptys[1])):
                info = ListPortInfo(device, skip_link_detection=True)
                info.vid, info.pid = model.vid, model.pid
                info.serial_number = model.serial_number()
                info.location = f"{self.usb.location(port)}:1.{iface}"
                info.manufacturer = model.strings.get(model.manufacturer)
                info.product = model.strings.get(model.product)
                info.interface = model.strings.get(model.interfaces[iface].string)
                info.apply_usb_info()
                out.append(info)
        return out

    # -- faults ------------------------------------------------------------------------------------------------

    def inject(self, name: str, /, *, slot: int, **params: Any) -> Injected:
        """A fault of slot `slot`: the wiring's own (`no_enumeration`, `cable`) or its module's (`dead`,
        `hang_after_boot`, `halt`, ...: `hil.radar.emulator.faults`), through the module host."""
        self._check_slot(slot)
        if name in self.wiring_faults:
            return self.wiring_faults.inject(name, slot=slot, **params)
        return self.host.inject(name, slot=slot, **params)

    def clear(self) -> None:
        """Every cable back in its own port, every bridge enumerating, every module's lasting faults lifted."""
        self.cabling = {s.index: s.hub_port for s in self.board.slots}
        self.unenumerable.clear()
        self.host.clear()

    def _no_enumeration(self, slot: int, on: bool = True) -> None:
        """The module's CP2105 never enumerates (a broken bridge or cable): it powers up but the host sees nothing."""
        (self.unenumerable.add if on else self.unenumerable.discard)(slot)

    def _cable(self, slot: int, hub_port: int) -> None:
        """The module's USB cable in another hub port (the wrong-port fault); takes effect at its next power-on."""
        if not 1 <= hub_port <= self.board.hub.ports:
            raise InputError(f"hub port {hub_port}: the hub has ports 1..{self.board.hub.ports}")
        self.cabling[slot] = hub_port

    def set_dip(self, slot: int, state: bool | None) -> None:
        """Set the slot's DIP switch: True holds the channel on, False off, None gives it back to the MCU."""
        self._check_slot(slot)
        self.sequencer.set_dip(slot, state)
        self.sequencer.wait_idle()

    def _check_slot(self, slot: int) -> None:
        if not 0 <= slot < len(self.board.slots):
            raise InputError(f"slot {slot} is not on the board (slots 0..{len(self.board.slots) - 1})")

    # -- the wiring ----------------------------------------------------------------------------------------------

    def module_powered(self, slot: int) -> bool:
        with self._lock:
            return self._powered[slot]

    def _on_switch(self, channel: int, on: bool) -> None:
        with self._lock:
            if channel < len(self._switch):
                self._switch[channel] = on
                self._update(channel)

    def _on_vbus(self, port: int, on: bool) -> None:
        with self._lock:
            if port == self.board.sequencer.hub_port:
                self.sequencer.usb_power(on)
            for slot, cabled in self.cabling.items():
                if cabled == port:
                    self._update(slot)

    def _update(self, slot: int) -> None:
        port = self.cabling[slot]
        powered = self._switch[slot] and self.usb.vbus(port)
        if powered == self._powered[slot]:
            return
        self._powered[slot] = powered
        self.host.set_power(slot, powered)
        plugged = self.usb.plugged(port)
        if powered and slot not in self.unenumerable:
            self.usb.plug(port, devices.cp2105(self.board, self.serials[slot]), after_s=self.enumeration_delay_s,
                          tag=slot)
        elif not powered and plugged is not None and plugged[1] == slot:
            self.usb.unplug(port)

    def close(self) -> None:
        self.sequencer.close()
        if self._owns_host:
            self.host.close()

    def __enter__(self) -> EmulatedRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
