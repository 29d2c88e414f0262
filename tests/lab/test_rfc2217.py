"""`hil.lab.rfc2217`: a port served over RFC 2217 opens and purges while its device streams flat out, and the
server takes a purged buffer for no data, not for a device gone."""

from __future__ import annotations

import os
import select
import threading
from collections.abc import Iterator

import pytest
import serial

from hil.lab.rfc2217 import Rfc2217Port, _Port
from hil.radar.rfc2217 import open_client

CHUNK = b"\x02\x01\x04\x03\x06\x05\x08\x07" * 512      # a data port's magic word, 4 KiB of it


@pytest.fixture
def streaming_port() -> Iterator[Rfc2217Port]:
    """A pty whose far end writes as fast as the reader takes it, served on loopback."""
    master, slave = os.openpty()
    name = os.ttyname(slave)
    stop = threading.Event()

    def stream() -> None:
        os.set_blocking(master, False)
        while not stop.is_set():
            try:
                os.write(master, CHUNK)
            except BlockingIOError:
                stop.wait(0.001)
            except OSError:
                return

    writer = threading.Thread(target=stream, daemon=True)
    writer.start()
    server = Rfc2217Port(lambda: name, name="streaming").start()
    try:
        yield server
    finally:
        server.close()
        stop.set()
        os.close(master)
        os.close(slave)
        writer.join(2.0)


def test_a_streaming_port_opens_and_purges_without_waiting_for_its_reader(streaming_port):
    """Before the client drained during its purges, the backlog filled its pipe and stalled the thread that reads
    the server's acknowledgements: `timeout while waiting for option 'purge'`."""
    port = open_client(streaming_port.url, baudrate=921600, timeout=2.0)
    try:
        assert CHUNK[:8] in port.read(len(CHUNK) * 2)
        for _ in range(3):
            port.reset_input_buffer()
        assert len(port.read(1024)) == 1024
    finally:
        port.close()


def test_a_buffer_purged_between_select_and_read_is_no_data_not_a_disconnect(monkeypatch):
    """The server's reader thread and a client's purge race: `select` says readable, the purge empties the buffer,
    the raw-mode read returns nothing. pyserial's `read` called that a disconnect and the server hung up."""
    master, slave = os.openpty()
    port = _Port(os.ttyname(slave), timeout=0.05)
    real_select, calls = select.select, []

    def readable_once(r, w, x, timeout=None):          # the first select sees the bytes the purge then takes
        calls.append(timeout)
        return ([r[0]], [], []) if len(calls) == 1 else real_select(r, w, x, timeout)

    try:
        monkeypatch.setattr(select, "select", readable_once)
        assert port.read(16) == b""
        monkeypatch.setattr(select, "select", real_select)
        os.write(master, b"after the purge")
        assert port.read(64) == b"after the purge"
        os.close(master)
        master = -1
        with pytest.raises(serial.SerialException):      # the far end gone is still a disconnect
            port.read(1)
    finally:
        port.close()
        os.close(slave)
        if master >= 0:
            os.close(master)
