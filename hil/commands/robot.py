"""`hil emulate ur`: the UR controller emulator (RTDE 30004, dashboard 29999, script 30003/30002) until SIGINT/SIGTERM.

Listens on loopback (127.0.0.1) unless `--host` says otherwise; several emulators run side by side on distinct
loopback addresses (127.0.0.2, ...), since ur_rtde's ports are fixed. Prints one JSON line when it listens; with
`--control`, takes fault-injection requests as JSON lines on stdin (see `hil.robot.emulator.serve`).
"""

from __future__ import annotations

from hil.robot.emulator.serve import add_arguments, run


def register(tree) -> None:
    parser = tree.add("emulate ur", None, run,
                      description=__doc__.split("\n\n")[0])
    add_arguments(parser)
