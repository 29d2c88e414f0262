"""rfc2217://HOST:PORT — one serial port served over RFC 2217 (Telnet COM-PORT-OPTION), for a labgrid place.

What ser2net does for labgrid's exporter, done with pyserial's own `serial.rfc2217.PortManager` (as pyserial's
`examples/rfc2217_server.py` does): a TCP listener per port; each connection opens the port that `locate()` names
at that moment (a device path or a pty: a module that was power-cycled has a new one) and relays bytes both ways,
applying the baud rate and line settings the client asks for. While `locate()` names nothing (the module is off)
a connection is closed at once, as ser2net closes one whose device cannot be opened; when the port goes away
(unplug, power off) the connection is closed. The client is pyserial's `rfc2217://` handler, which the drivers
already take. This module knows Telnet and serial ports, nothing of radars.
"""

from __future__ import annotations

import os
import select
import socket
import threading
from collections.abc import Callable

import serial
import serial.rfc2217

from hil.radar.port import PORT_ERRORS

#: `PORT_ERRORS` and ValueError: what the port and socket calls here raise when the far end is gone or unusable
_PORT_GONE: tuple[type[BaseException], ...] = (*PORT_ERRORS, ValueError)

Locate = Callable[[], "str | None"]


class _Port(serial.Serial):
    """A local serial port whose modem lines may not exist: a pty refuses TIOCM* ioctls, so its lines read as
    asserted and writes to RTS/DTR are dropped (a CP2105 has them and reports them as they are)."""

    def _update_rts_state(self) -> None:
        try:
            super()._update_rts_state()
        except OSError:
            pass

    def _update_dtr_state(self) -> None:
        try:
            super()._update_dtr_state()
        except OSError:
            pass

    def _line(self, name: str) -> bool:
        try:
            return bool(getattr(serial.Serial, name).fget(self))
        except OSError:
            return name in ("cts", "dsr", "cd")

    def read(self, size: int = 1) -> bytes:
        """Up to `size` bytes, waiting at most the read timeout for the first. In raw mode (VMIN 0) a read returns
        nothing when a purge emptied the buffer after `select` said it was readable: pyserial's own `read` takes that
        for a disconnect (and drops what it had read); here it is no data, and only a run of such reads is one."""
        if not self.is_open:
            raise serial.PortNotOpenError()
        for _ in range(EMPTY_READS_GONE):
            ready, _, _ = select.select([self.fd], [], [], self._timeout)
            if not ready:
                return b""
            try:
                data = os.read(self.fd, size)
            except BlockingIOError:
                return b""
            except OSError as err:
                raise serial.SerialException(f"read failed: {err}") from None
            if data:
                return data
        raise serial.SerialException("the device reports data but returns none: disconnected")

    cts = property(lambda self: self._line("cts"))
    dsr = property(lambda self: self._line("dsr"))
    ri = property(lambda self: self._line("ri"))
    cd = property(lambda self: self._line("cd"))


def _open(device: str) -> serial.SerialBase:
    if "://" in device:
        return serial.serial_for_url(device, timeout=READ_TIMEOUT_S)
    return _Port(device, timeout=READ_TIMEOUT_S)

READ_TIMEOUT_S = 0.05
#: readable yet empty this many times in a row: the device is gone (a purge empties a buffer once)
EMPTY_READS_GONE = 100


class _Connection:
    """One client on one port: the serial side's reader thread and the socket side's writer (the caller's)."""

    def __init__(self, sock: socket.socket, port: serial.SerialBase) -> None:
        self.sock = sock
        self.port = port
        self._lock = threading.Lock()
        self.alive = True
        self.manager = serial.rfc2217.PortManager(port, self)

    def write(self, data: bytes) -> None:          # PortManager's "connection": thread-safe writes to the network
        with self._lock:
            self.sock.sendall(data)

    def _serial_to_net(self) -> None:
        try:
            while self.alive:
                data = self.port.read(self.port.in_waiting or 1)
                if data:
                    self.write(data.replace(serial.rfc2217.IAC, serial.rfc2217.IAC * 2))   # PortManager.escape
        except _PORT_GONE:
            pass
        self.stop()

    def run(self) -> None:
        reader = threading.Thread(target=self._serial_to_net, name=f"rfc2217 {self.port.port}", daemon=True)
        reader.start()
        try:
            while self.alive:
                data = self.sock.recv(4096)
                if not data:
                    break
                self.port.write(b"".join(self.manager.filter(data)))
        except _PORT_GONE:
            pass
        self.stop()
        reader.join(1.0)
        self.port.close()

    def stop(self) -> None:
        self.alive = False
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class Rfc2217Port:
    """Serve the port `locate()` names on `host:port` (port 0: any free one; `port` says which after `start`)."""

    def __init__(self, locate: Locate, host: str = "127.0.0.1", port: int = 0, *, name: str = "port") -> None:
        self.locate = locate
        self.name = name
        self._listener = socket.create_server((host, port), reuse_port=False)
        self.host, self.port = self._listener.getsockname()[:2]
        self._connections: set[_Connection] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name=f"rfc2217 {name}", daemon=True)

    @property
    def url(self) -> str:
        return f"rfc2217://{self.host}:{self.port}"

    def start(self) -> Rfc2217Port:
        self._thread.start()
        return self

    def _accept(self) -> None:
        while not self._closed:
            try:
                sock, _ = self._listener.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(sock,), name=f"rfc2217 {self.name} client",
                             daemon=True).start()

    def _serve(self, sock: socket.socket) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        device = self.locate()
        try:
            port = _open(device) if device else None
        except _PORT_GONE:
            port = None
        if port is None:
            sock.close()              # nothing there now: refused, as ser2net refuses a device it cannot open
            return
        conn = _Connection(sock, port)
        with self._lock:
            if self._closed:
                conn.stop()
                port.close()
                return
            self._connections.add(conn)
        try:
            conn.run()
        finally:
            with self._lock:
                self._connections.discard(conn)
            sock.close()

    def close(self) -> None:
        self._closed = True
        try:
            self._listener.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._listener.close()
        with self._lock:
            for conn in list(self._connections):
                conn.stop()
        if self._thread.ident is not None:          # started: a server that failed to build closes unstarted ones
            self._thread.join(1.0)
