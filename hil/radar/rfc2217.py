"""The client of `rfc2217://HOST:PORT` ports (a labgrid place's serial ports, `hil.lab.rfc2217` serves them):
pyserial's RFC 2217 client with what it receives in a pipe, which `open_serial` uses for every `rfc2217://` URL.
"""

from __future__ import annotations

import fcntl
import os
import select
import struct
import termios

import serial
import serial.rfc2217

#: the client's pipe (Linux's unprivileged maximum): 11 s of a data port at 921600 baud while its reader is late
PIPE_BYTES = 1 << 20


class Rfc2217Client(serial.rfc2217.Serial):
    """pyserial's `rfc2217://` client with what it receives in a pipe: read in chunks (pyserial's own queues every
    byte on its own, which at a data port's 921600 baud costs more than decoding the frames) and with a descriptor
    (`fileno`), so a reader can poll it like a local port. The far end gone closes the pipe: the reader sees EOF."""

    _discarding = False
    _pipe_w: int | None          # the pipe's write end; None once the far end is gone and the pipe is closed

    def open(self) -> None:
        self._pipe_r, self._pipe_w = os.pipe()
        os.set_blocking(self._pipe_r, False)
        try:
            fcntl.fcntl(self._pipe_w, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass                                         # the kernel's cap: its default 64 KiB stays
        # pyserial's open ends with a purge: what arrives before it is discarded here, so a streaming port's
        # backlog cannot fill the pipe and stall the thread that must read the server's acknowledgements
        self._discarding = True
        try:
            super().open()
        except BaseException:
            self._close_pipe()
            raise
        finally:
            self._discarding = False

    def _put(self, chunk: bytes) -> None:
        pipe_w = self._pipe_w
        if self._discarding or pipe_w is None:
            return
        try:
            os.write(pipe_w, chunk)
        except OSError:
            pass

    def _telnet_read_loop(self) -> None:
        try:
            self._read_loop()
        finally:
            if self._pipe_w is not None:
                os.close(self._pipe_w)
                self._pipe_w = None

    def _read_loop(self) -> None:
        IAC, SB, SE = serial.rfc2217.IAC, serial.rfc2217.SB, serial.rfc2217.SE
        negotiate = (serial.rfc2217.DO, serial.rfc2217.DONT, serial.rfc2217.WILL, serial.rfc2217.WONT)
        mode, suboption, command = "normal", None, None
        while self.is_open:
            try:
                data = self._socket.recv(65536)
            except TimeoutError:
                continue
            except (OSError, AttributeError):
                return
            if not data:
                return
            i = 0
            while i < len(data):
                if mode == "normal":
                    j = data.find(IAC, i)
                    end = len(data) if j < 0 else j
                    if end > i:
                        if suboption is not None:
                            suboption += data[i:end]
                        else:
                            self._put(data[i:end])
                    if j < 0:
                        break
                    mode, i = "iac", j + 1
                    continue
                byte = data[i:i + 1]
                i += 1
                if mode == "iac":
                    mode = "normal"
                    if byte == IAC:
                        if suboption is not None:
                            suboption += IAC
                        else:
                            self._put(IAC)
                    elif byte == SB:
                        suboption = bytearray()
                    elif byte == SE:
                        self._telnet_process_subnegotiation(bytes(suboption or b""))
                        suboption = None
                    elif byte in negotiate:
                        command, mode = byte, "negotiate"
                    else:
                        self._telnet_process_command(byte)
                else:                                   # the option after DO, DONT, WILL or WONT
                    self._telnet_negotiate_option(command, byte)
                    mode = "normal"

    def fileno(self) -> int:
        if not self.is_open:
            raise serial.PortNotOpenError()
        return self._pipe_r

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise serial.PortNotOpenError()
        return struct.unpack("I", fcntl.ioctl(self._pipe_r, termios.FIONREAD, b"\0\0\0\0"))[0]

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise serial.PortNotOpenError()
        out = bytearray()
        timeout = serial.Timeout(self._timeout)
        while len(out) < size:
            try:
                chunk = os.read(self._pipe_r, size - len(out))
            except BlockingIOError:
                chunk = None
            if chunk == b"":                             # EOF: the connection is gone
                if out:
                    break
                raise serial.SerialException("connection failed (the RFC 2217 server went away)")
            if chunk:
                out += chunk
                continue
            left = timeout.time_left()
            if left is not None and left <= 0:
                break
            select.select([self._pipe_r], [], [], left)
        return bytes(out)

    def reset_input_buffer(self) -> None:
        """Purge the server's buffer and the pipe. Until the server has answered, what arrives is discarded, and
        the pipe is drained first: a reader thread blocked on a full pipe could not read the answer."""
        discarding, self._discarding = self._discarding, True
        try:
            self._drain()
            super().reset_input_buffer()
            self._drain()
        finally:
            self._discarding = discarding

    def _drain(self) -> None:
        try:
            while os.read(self._pipe_r, 65536):
                pass
        except BlockingIOError:
            pass

    def close(self) -> None:
        super().close()
        self._close_pipe()

    def _close_pipe(self) -> None:
        for name in ("_pipe_r", "_pipe_w"):
            fd = getattr(self, name, None)
            if fd is not None:
                setattr(self, name, None)
                try:
                    os.close(fd)
                except OSError:
                    pass


def open_client(url: str, **options: object) -> Rfc2217Client:
    """Open `url` (rfc2217://HOST:PORT[?options]) with the chunked client; pyserial's options and errors."""
    port = Rfc2217Client(None, **options)
    port.port = url
    port.open()
    return port
