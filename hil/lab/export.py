"""The labgrid exporter configuration of one rig: its devices as the resources of one place.

`exporter_config(rig, host=..., base_port=...)` gives the YAML `labgrid-exporter` reads. Its one group is named for
the place (the rig's name unless given), and each resource's name says which slot or device it is:

    slot<k>-cli, slot<k>-data   NetworkSerialPort: RFC 2217 from `hil lab serve` on `host` (the layout's ports), or
                                with `serial="usb"` USBSerialPort matched by its USB interface under the rig's hub
                                (labgrid's exporter serves it with ser2net); 115200 and 921600 baud
    sequencer                   NetworkService: the sequencer's raw HID over hidtcp, from `hil lab serve`
    ports                       NetworkService: the host's serial ports and their USB locations (portlist)
    robot                       NetworkService: the UR controller (RTDE, port 30004)
    hub-port<k>                 USBPowerPort: port k of the ring hub (bench rigs), for `labgrid-client power`
    can                         the CAN adapter: NetworkInterface (socketcan) or RawSerialPort (slcan); bench only
    emulation                   NetworkService: an emulated bench's scene and faults (`hil lab serve --world`)

`place_commands(...)` are the `labgrid-client` lines that create the place, match the group and set its tags
(`rig`, `board`, `hil=ring`): the tags say which rig file and which board the place is.
"""

from __future__ import annotations

import json
from pathlib import Path

from hil.errors import InputError
from hil.lab.layout import Layout
from hil.lab.place import KIND_TAG, RIG_TAG
from hil.radar.port import CLI_BAUD, DATA_BAUD
from hil.rig import RIGS_DIR, RigDescription

SERIAL_MODES = ("served", "usb")
RTDE_PORT = 30004


def _rig_tag(rig: RigDescription) -> str:
    path = Path(rig.path).resolve()
    if path.parent != RIGS_DIR.resolve():
        raise InputError(f"the place's {RIG_TAG} tag names a rig file in {RIGS_DIR}, and this one is elsewhere: copy "
                         "it there so every client reads the same rig file", path=str(rig.path))
    return path.stem


def place_tags(rig: RigDescription) -> dict[str, str]:
    return {RIG_TAG: _rig_tag(rig), "board": Path(rig.board.path).stem, KIND_TAG: "ring"}


def exporter_config(rig: RigDescription, *, host: str, base_port: int, place: str | None = None,
                    serial: str = "served", coordinator: str = "127.0.0.1:20408",
                    robot_host: str | None = None) -> str:
    """The exporter's YAML for `rig` served from `host` (see the module docstring); `robot_host` overrides the
    rig file's controller address (an emulated bench's UR emulator on a loopback address of its own)."""
    if serial not in SERIAL_MODES:
        raise InputError(f"--serial {serial}: must be one of {', '.join(SERIAL_MODES)}")
    if serial == "usb" and rig.emulated:
        raise InputError("--serial usb needs a bench rig: an emulated rig's ports are ptys that only "
                         "`hil lab serve` serves", path=str(rig.path))
    try:
        layout = Layout(base_port, len(rig.board.slots))
    except ValueError as err:
        raise InputError(f"--base-port: {err}") from None
    group = place or rig.name
    tags = place_tags(rig)
    # labgrid reads the file as a Jinja2 template whose line statements start with "#": comments take "##"
    out = [f"## labgrid exporter configuration for rig {rig.name} ({rig.path}), written by `hil lab export`.",
           f"## On the bench host: hil lab serve {rig.path} --host {host} --base-port {base_port}",
           f"##                    labgrid-exporter --coordinator {coordinator} THIS_FILE",
           "## The place, once:   " + "\n##                    ".join(place_commands(group, tags)),
           f"{json.dumps(group)}:"]

    def resource(name: str, cls: str, **params: object) -> None:
        out.append(f"  {name}:")
        out.append(f"    cls: {cls}")
        for key, value in params.items():
            if isinstance(value, dict):
                out.append(f"    {key}:")
                out.extend(f"      {json.dumps(k)}: {json.dumps(v)}" for k, v in value.items())
            else:
                out.append(f"    {key}: {json.dumps(value)}")

    radar = rig.board.radar_usb
    for slot in rig.board.slots:
        for role, baud, port, iface in (("cli", CLI_BAUD, layout.cli(slot.index), radar.cli_interface),
                                        ("data", DATA_BAUD, layout.data(slot.index), radar.data_interface)):
            name = f"slot{slot.index}-{role}"
            if serial == "usb":
                resource(name, "USBSerialPort", match={"@sys_name": f"{rig.hub_location}.{slot.hub_port}:1.{iface}"},
                         speed=baud)
            else:
                resource(name, "NetworkSerialPort", host=host, port=port, speed=baud, protocol="rfc2217")
    resource("sequencer", "NetworkService", address=host, port=layout.sequencer, username="hil")
    resource("ports", "NetworkService", address=host, port=layout.portlist, username="hil")
    resource("robot", "NetworkService", address=robot_host or rig.robot.host, port=RTDE_PORT, username="root")
    if rig.emulated:
        resource("emulation", "NetworkService", address=host, port=layout.emulation, username="hil")
    else:
        for k in range(1, rig.board.hub.ports + 1):
            resource(f"hub-port{k}", "USBPowerPort", match={"sys_name": f"{rig.hub_location}:1.0"}, index=k)
        can = rig.can
        if can is not None and can.interface == "socketcan":
            resource("can", "NetworkInterface", ifname=can.channel)
        elif can is not None and can.interface == "slcan":
            resource("can", "RawSerialPort", port=can.channel, speed=115200)
    return "\n".join(out) + "\n"


def place_commands(place: str, tags: dict[str, str]) -> list[str]:
    """The labgrid-client lines that create the place over the exporter's group and tag it."""
    return [f"labgrid-client -p {place} create",
            f"labgrid-client -p {place} add-match '*/{place}/*'",
            f"labgrid-client -p {place} set-tags " + " ".join(f"{k}={v}" for k, v in tags.items())]
