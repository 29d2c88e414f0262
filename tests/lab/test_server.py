"""`hil.lab.server`: a bench host that cannot take its ports says which one, and leaves nothing listening."""

from __future__ import annotations

import socket

import pytest

from hil.errors import InputError
from hil.lab.server import RigServer
from hil.rig import load_rig


def taken_after_a_free_one() -> socket.socket:
    """A listener on a port whose predecessor was free a moment ago."""
    for _ in range(50):
        taken = socket.create_server(("127.0.0.1", 0))
        try:
            socket.create_server(("127.0.0.1", taken.getsockname()[1] - 1)).close()
            return taken
        except OSError:
            taken.close()
    raise RuntimeError("no free port below any listener's")


def test_a_port_already_taken_is_one_input_error_naming_it_and_nothing_is_left_listening():
    rig = load_rig("rigs/lab-emulated.toml")
    with taken_after_a_free_one() as taken:
        port = taken.getsockname()[1]
        base = port - 1                    # slot 0's data port is taken, after its CLI port was bound
        with pytest.raises(InputError, match=rf"cannot listen on 127\.0\.0\.1:{port} for slot 0 data"):
            RigServer(rig, None, base_port=base)  # type: ignore[arg-type]  # devices: never asked, nothing served
    with socket.create_server(("127.0.0.1", base)):                   # slot 0's CLI port was closed again
        pass
