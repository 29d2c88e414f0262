"""Opening a radar's serial port: a device path or any pyserial URL (`spy://`, `socket://`, `loop://`, ...).

Both radar drivers open their port here, so a path, a pty and a URL behave alike and errors read the same: a port that
cannot be opened is a `DeviceDisconnected` naming the device; a malformed URL is an `InputError`. Nothing here knows
what is at the far end.
"""

from __future__ import annotations

import serial

from hil.errors import DeviceDisconnected, InputError
from hil.radar.rfc2217 import open_client

try:
    import termios
    _TERMIOS_ERRORS: tuple[type[BaseException], ...] = (termios.error,)
except ImportError:  # not a POSIX host
    _TERMIOS_ERRORS = ()

CLI_BAUD = 115200
DATA_BAUD = 921600
#: What a port whose far end went away raises: OSError (pyserial's SerialException included) and, from pyserial's
#: tcdrain/tcsetattr calls on POSIX, termios.error, which is not an OSError.
PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, *_TERMIOS_ERRORS)


def port_label(label: str, port: str | serial.SerialBase) -> str:
    """A device name for messages: "slot 3 CLI (/dev/pts/4)"."""
    where = port if isinstance(port, str) else (port.name or port.port or "?")
    return f"{label} ({where})"


def open_serial(url: str, baud: int, *, timeout_s: float | None, name: str) -> serial.SerialBase:
    """Open `url` at `baud` (8N1, no flow control) with read timeout `timeout_s`, exclusively where the OS can."""
    try:
        if url.startswith("rfc2217://"):        # a labgrid place's port: pyserial's client, read in chunks
            return open_client(url, baudrate=baud, timeout=timeout_s)
        return serial.serial_for_url(url, baudrate=baud, timeout=timeout_s, write_timeout=5.0, exclusive=True)
    except ValueError as err:
        raise InputError(f"not a serial port path or pyserial URL: {err}", path=url) from None
    except PORT_ERRORS as err:   # serial.SerialException is an OSError
        raise DeviceDisconnected(f"cannot open the port: {err}", where=name) from None
