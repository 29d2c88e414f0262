"""hidtcp://HOST:PORT — a raw HID device's reports over TCP, so a sequencer on a bench host serves a remote client.

The client opens with one JSON line, `{"open": [vendor_id, product_id, serial_number]}` or `{"open_path": PATH}`,
and the server answers `{"ok": true, "strings": [manufacturer, product, serial]}` or `{"ok": false, "error": ...}`
(hidapi's "open failed" when nothing matches). Then each report is a frame both ways: a 2-byte big-endian length
and the bytes (hidapi's write buffer, report id first, towards the device; what `read` returned, back). The
device going away closes the connection; so does the client. `NetworkHidDevice` is the client with hidapi's
`hid.device` interface, so the sequencer driver takes it as it takes hidapi's own; `serve_hid` is the server side
over any `hid.device`-like handle. Nothing here knows the sequencer's protocol.
"""

from __future__ import annotations

import json
import queue
import socket
import struct
import threading
from collections.abc import Callable
from typing import Any

READ_SLICE_MS = 50
OPEN_TIMEOUT_S = 5.0


def _send_frame(sock: socket.socket, data: bytes) -> None:
    sock.sendall(struct.pack("!H", len(data)) + data)


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def _recv_frame(sock: socket.socket) -> bytes | None:
    head = _recv_exact(sock, 2)
    if head is None:
        return None
    return _recv_exact(sock, struct.unpack("!H", head)[0])


def _recv_line(sock: socket.socket, limit: int = 4096) -> bytes | None:
    buf = b""
    while not buf.endswith(b"\n"):
        c = sock.recv(1)
        if not c or len(buf) > limit:
            return None
        buf += c
    return buf


def serve_hid(sock: socket.socket, factory: Callable[[], Any]) -> None:
    """Serve one client on `sock` with a fresh handle from `factory` until either side goes away."""
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        line = _recv_line(sock)
        request = json.loads(line) if line else None
        device = factory()
        try:
            if isinstance(request, dict) and "open_path" in request:
                device.open_path(str(request["open_path"]).encode())
            elif isinstance(request, dict) and isinstance(request.get("open"), list) and len(request["open"]) == 3:
                vid, pid, serial = request["open"]
                device.open(int(vid), int(pid), serial)
            else:
                raise OSError("bad open request")
        except (OSError, ValueError, TypeError) as err:
            sock.sendall(json.dumps({"ok": False, "error": str(err)}).encode() + b"\n")
            return
        strings = []
        for name in ("get_manufacturer_string", "get_product_string", "get_serial_number_string"):
            try:
                strings.append(getattr(device, name)())
            except (AttributeError, OSError, ValueError):
                strings.append(None)
        sock.sendall(json.dumps({"ok": True, "strings": strings}).encode() + b"\n")
    except (OSError, ValueError):
        sock.close()
        return
    alive = threading.Event()
    alive.set()

    def device_to_net() -> None:
        try:
            while alive.is_set():
                report = device.read(64, READ_SLICE_MS)
                if report:
                    _send_frame(sock, bytes(report))
        except (OSError, ValueError):
            pass
        alive.clear()
        _shutdown(sock)

    reader = threading.Thread(target=device_to_net, name="hidtcp reader", daemon=True)
    reader.start()
    try:
        while alive.is_set():
            frame = _recv_frame(sock)
            if frame is None or device.write(frame) < 0:
                break
    except (OSError, ValueError):
        pass
    alive.clear()
    _shutdown(sock)
    reader.join(1.0)
    try:
        device.close()
    except (OSError, ValueError):
        pass
    sock.close()


def _shutdown(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


class NetworkHidDevice:
    """hidapi's `hid.device`, reaching the device through a `hidtcp` server at `host:port`."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._sock: socket.socket | None = None
        self._inbox: queue.Queue[bytes | None] = queue.Queue()
        self._strings: list[str | None] = [None, None, None]
        self._error = "Success"
        self._gone = False
        self._nonblocking = False

    def _connect(self, request: dict[str, object]) -> None:
        if self._sock is not None:
            raise OSError("already open")
        try:
            sock = socket.create_connection((self.host, self.port), timeout=OPEN_TIMEOUT_S)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.sendall(json.dumps(request).encode() + b"\n")
            line = _recv_line(sock)
            answer: dict[str, Any] = (json.loads(line) if line
                                      else {"ok": False, "error": "the server closed the connection"})
        except (OSError, ValueError) as err:
            raise OSError(f"open failed (hidtcp://{self.host}:{self.port}: {err})") from None
        if not answer.get("ok"):
            sock.close()
            raise OSError(f"open failed (hidtcp://{self.host}:{self.port}: {answer.get('error')})")
        sock.settimeout(None)
        self._strings = list(answer.get("strings") or [None, None, None])
        self._sock = sock
        threading.Thread(target=self._pump, name=f"hidtcp {self.host}:{self.port}", daemon=True).start()

    def _pump(self) -> None:
        assert self._sock is not None
        try:
            while (frame := _recv_frame(self._sock)) is not None:
                self._inbox.put(frame)
        except OSError:
            pass
        self._gone = True
        self._inbox.put(None)

    # hid.device -------------------------------------------------------------------------------------------------

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        self._connect({"open": [vendor_id, product_id, serial_number]})

    def open_path(self, path: bytes | str) -> None:
        self._connect({"open_path": path.decode() if isinstance(path, bytes) else path})

    def write(self, buff: bytes | list[int]) -> int:
        if self._sock is None:
            raise ValueError("not open")
        if self._gone:
            self._error = "the hidtcp connection is gone"
            return -1
        data = bytes(buff)
        try:
            _send_frame(self._sock, data)
        except OSError as err:
            self._error = str(err)
            return -1
        return len(data)

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if self._sock is None:
            raise ValueError("not open")
        try:
            if self._nonblocking:
                frame = self._inbox.get_nowait()
            else:
                frame = self._inbox.get(timeout=timeout_ms / 1000 if timeout_ms > 0 else None)
        except queue.Empty:
            return []
        if frame is None:
            self._inbox.put(None)
            raise OSError("read error")
        return list(frame[:max_length])

    def set_nonblocking(self, on: int | bool) -> int:
        self._nonblocking = bool(on)
        return 0

    def error(self) -> str:
        return self._error

    def get_manufacturer_string(self) -> str | None:
        return self._strings[0]

    def get_product_string(self) -> str | None:
        return self._strings[1]

    def get_serial_number_string(self) -> str | None:
        return self._strings[2]

    def close(self) -> None:
        if self._sock is not None:
            _shutdown(self._sock)
            self._sock.close()
            self._sock = None
