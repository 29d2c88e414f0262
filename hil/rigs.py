"""Opening a rig: the devices its description points at, on the bench, behind a labgrid place, or emulated.

This is the one place that chooses: the bench's hidapi, libusb and `comports()`; a place's devices, served over the
network (`RigDescription.remote`, set by `hil.lab.place`); or, for an emulated rig, an `EmulatedRig` wired as the
board wires it. The drivers and the bring-up (`hil.bringup.Rig`) are handed the result and never ask which.
"""

from __future__ import annotations

from typing import Any

from hil.bringup import Rig
from hil.emulation.rig import EmulatedRig
from hil.rig import RigDescription, RigDevices


def bench_devices() -> RigDevices:
    """This host's devices: hidapi, pyusb's default backend (libusb), pyserial's port list."""
    import hid  # only a bench needs hidapi's native library loaded
    from serial.tools import list_ports
    return RigDevices(hid.device, None, list_ports.comports)


def open_rig(description: RigDescription, **emulation_options: Any) -> Rig:
    """The rig the description points at: a labgrid place's devices when it came from one, the emulated devices
    (`EmulatedRig(description, **emulation_options)`, closed with the rig) for an emulated rig, the host's on a
    bench."""
    if description.remote is not None:
        return Rig(description, description.remote.devices())
    if description.emulated:
        emulated = EmulatedRig(description, **emulation_options)
        return Rig(description, emulated.devices, emulator=emulated)
    return Rig(description, bench_devices())
