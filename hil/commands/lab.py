"""`hil lab export RIG [--host H] [--base-port N] [--place NAME] [--serial served|usb] [-o FILE]`
`hil lab serve RIG [--host H] [--base-port N] [--world DIR]`

The bench rigs as labgrid places (docs/guides/labgrid.md). `export` writes the labgrid exporter
configuration of a rig (YAML, stdout or FILE): one group named for the place, a resource per slot port, the
sequencer, the port list, the robot, the hub's ports and the CAN adapter. `serve` serves the rig's devices on the
bench host as that configuration says (RFC 2217, hidtcp, portlist), prints one JSON line with what it serves, and
runs until SIGINT/SIGTERM. Exit 0 fine, 2 bad usage or an unreadable rig file.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
import time

from hil.errors import InputError
from hil.lab.layout import DEFAULT_BASE_PORT
from hil.textfile import write_output


def register(tree) -> None:
    p = tree.add("lab export", None, run_export,
                 description="Write the labgrid exporter configuration of a rig: its devices as the resources of "
                             "one place, named by slot, with the labgrid-client lines that create the place.")
    p.add_argument("rig", metavar="RIG", help="rig description (e.g. rigs/bench.toml)")
    p.add_argument("--host", default="127.0.0.1", help="the bench host's address as clients reach it")
    p.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, metavar="N",
                   help="first TCP port of `hil lab serve` (default: %(default)s)")
    p.add_argument("--place", metavar="NAME", help="the place's name (default: the rig's name)")
    p.add_argument("--serial", choices=("served", "usb"), default="served",
                   help="slot ports as NetworkSerialPort from `hil lab serve` (default) or as USBSerialPort by USB"
                        " location, served by labgrid's exporter with ser2net")
    p.add_argument("--coordinator", default="127.0.0.1:20408", metavar="HOST:PORT",
                   help="the coordinator, for the commands in the header")
    p.add_argument("--robot-host", metavar="HOST", help="the controller's address (default: the rig file's)")
    p.add_argument("-o", "--output", metavar="FILE", help="write to FILE instead of stdout")
    s = tree.add("lab serve", None, run_serve,
                 description="Serve a rig's devices from this bench host for its labgrid place: each slot's CLI "
                             "and data port over RFC 2217, the sequencer over hidtcp, the serial ports over portlist.")
    s.add_argument("rig", metavar="RIG", help="rig description (rigs/emulated.toml serves the emulated rig)")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default: %(default)s)")
    s.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, metavar="N",
                   help="first TCP port (default: %(default)s)")
    s.add_argument("--world", metavar="DIR",
                   help="emulated rigs: the scenario world's bench (a UR emulator the modules ride on, ground truth,"
                        " the emulation service), its logs in DIR")


def run_export(args: argparse.Namespace) -> int:
    from hil.lab.export import exporter_config
    from hil.rig import load_rig
    text = exporter_config(load_rig(args.rig), host=args.host, base_port=args.base_port, place=args.place,
                           serial=args.serial, coordinator=args.coordinator, robot_host=args.robot_host)
    write_output(text, args.output)
    return 0


def run_serve(args: argparse.Namespace) -> int:
    from hil.lab.server import RigServer
    from hil.rig import load_rig
    from hil.rigs import open_rig
    description = load_rig(args.rig)
    try:
        from hil.lab.layout import Layout
        Layout(args.base_port, len(description.board.slots))
    except ValueError as err:
        raise InputError(f"--base-port: {err}") from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if args.world:
        from hil.commands.progress import Ticker
        from hil.lab.emulated_bench import EmulatedBench
        started = time.monotonic()
        with Ticker(lambda: f"starting the emulated bench (the world's emulators, the ring's boot): "
                            f"{time.monotonic() - started:.0f} s"):
            bench = EmulatedBench(description, args.world, host=args.host, base_port=args.base_port).start()
        try:
            assert bench.server is not None
            print(json.dumps({"rig": description.name, "serving": bench.server.urls(), "robot": bench.robot_host,
                              "logs": {"ur": str(bench.ur_log), "frames": str(bench.frame_log)}}), flush=True)
            stop.wait()
        finally:
            bench.close()
        return 0
    with open_rig(description) as rig:
        server = RigServer(description, rig.devices, host=args.host, base_port=args.base_port).start()
        try:
            print(json.dumps({"rig": description.name, "serving": server.urls(), "robot": description.robot.host}),
                  flush=True)
            stop.wait()
        finally:
            server.close()
    return 0
