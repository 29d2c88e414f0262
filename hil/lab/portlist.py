"""portlist://HOST:PORT — the serial ports a bench host sees, with their USB locations, for discovery elsewhere.

Each connection gets one JSON line, `{"ports": [{"device", "location", "vid", "pid", "serial_number",
"interface", "served"}]}`, and is closed: pyserial's `ListPortInfo` fields that discovery reads, and `served`, the
TCP port that serves that device over RFC 2217 (null when none of the host's servers does). `remote_ports(host,
port, url_for)` is the client: a port provider for `hil.usb.discovery` whose records name each device by the URL
the client opens it with, so discovery finds a slot on a remote hub exactly as on the local one.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Callable, Iterable
from typing import Any

from serial.tools.list_ports_common import ListPortInfo

from hil.errors import DeviceDisconnected

TIMEOUT_S = 2.0
FIELDS = ("device", "location", "vid", "pid", "serial_number", "interface")


def serve_ports(sock: socket.socket, ports: Iterable[Any], served: Callable[[str], int | None]) -> None:
    """Answer one client with the records `ports` yields (`served(device)`: the TCP port serving it) and close."""
    try:
        records = [{**{f: getattr(p, f, None) for f in FIELDS}, "served": served(str(p.device))} for p in ports]
        sock.sendall(json.dumps({"ports": records}).encode() + b"\n")
    except OSError:
        pass
    finally:
        sock.close()


def read_ports(host: str, port: int) -> list[dict[str, Any]]:
    """The records a portlist server answers; `DeviceDisconnected` when it cannot be reached or answers nonsense."""
    where = f"port list portlist://{host}:{port}"
    try:
        with socket.create_connection((host, port), timeout=TIMEOUT_S) as sock:
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = sock.recv(65536)
                if not chunk:
                    break
                buf += chunk
        answer = json.loads(buf)
        records = answer["ports"]
        if not isinstance(records, list):
            raise ValueError("no list of ports")
        return records
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise DeviceDisconnected(f"cannot read the bench host's serial ports: {err}", where=where) from None


def remote_ports(host: str, port: int, url_for: Callable[[dict[str, Any]], str | None]) -> Callable[[], list[ListPortInfo]]:
    """A port provider over a portlist server: each record becomes a `ListPortInfo` whose device is `url_for(record)`
    (records it gives no URL are left out: the client cannot open them)."""
    def provider() -> list[ListPortInfo]:
        out = []
        for r in read_ports(host, port):
            url = url_for(r)
            if url is None:
                continue
            info = ListPortInfo(url, skip_link_detection=True)
            info.vid, info.pid = r.get("vid"), r.get("pid")
            info.serial_number, info.location, info.interface = r.get("serial_number"), r.get("location"), r.get("interface")
            out.append(info)
        return out
    return provider
