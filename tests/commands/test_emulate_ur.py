"""`hil emulate ur` refuses what it cannot do with one line and exit 2: an address it cannot listen on, a log path
it cannot write (the path rules themselves: test_paths.py)."""

from __future__ import annotations

import socket
import subprocess
import sys


def test_an_address_in_use_is_one_line_and_exit_2(tmp_path):
    host = "127.83.4.9"                        # a loopback address of its own: the emulator's ports are UR's fixed ones
    with socket.socket() as taken:
        taken.bind((host, 30004))
        taken.listen()
        done = subprocess.run([sys.executable, "-m", "hil.cli", "emulate", "ur", "--host", host],
                              capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines() == [f"hil: {host}: cannot listen: Address already in use (--host and the "
                                        "--*-port options choose where)"]
