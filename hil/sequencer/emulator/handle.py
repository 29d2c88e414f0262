"""What a host's `hid.device` handle does over an emulated sequencer: hidapi's methods and its failure modes.

`open` / `open_path` raise `OSError('open failed')` when nothing matches. `write` takes hidapi's report id 0 and
the report; it returns -1, with the reason in the handle's error string, when the device is gone, the id is wrong
or the OUT endpoint stalls (halted). `read` waits on the handle's inbox (it returns at once after
`set_nonblocking(1)`) and raises `OSError('read error')` once the device is gone. `get_input_report`,
`get_feature_report` and `send_feature_report` are HID class requests on the control pipe, as hidapi's libusb
backend makes them (report id 0 is not sent, and comes back first in what a get returns); a get that stalls raises
`OSError('read error')`, a send returns -1. Every method of a closed handle raises `ValueError('not open')`.
Whoever stands behind it (the Python model, the firmware under simavr) supplies the four hooks: whether it is on
the bus, whether it matches a VID/PID/serial, sending one report, and its three strings, and answers control
requests (`mcu.control`, `hil.sequencer.emulator.control`); it hands reports back with `_deliver` and says it went away
with `_lost`.
"""

from __future__ import annotations

import abc
import queue
from typing import Any

from hil.sequencer import protocol as p
from hil.sequencer.emulator import control as c


class HidHandle(abc.ABC):
    """One open handle; `mcu` has `_lock`, `_handles` (the open handles it delivers to), `path` and `control`."""

    def __init__(self, mcu: Any) -> None:
        self._mcu = mcu
        self._open = False
        self._gone = False
        self._nonblocking = False
        self._inbox: queue.Queue[bytes | None] = queue.Queue()
        self._error = "Success"

    # the device behind the handle -----------------------------------------------------------------------------

    @abc.abstractmethod
    def _present(self) -> bool:
        """On the bus: enumerated, so that a host could open it."""

    @abc.abstractmethod
    def _matches(self, vendor_id: int, product_id: int, serial_number: str | None) -> bool:
        """Whether `open(vendor_id, product_id, serial_number)` finds this device (0 and None match anything)."""

    @abc.abstractmethod
    def _send(self, report: bytes) -> str | None:
        """Hand one report (without hidapi's id byte) to the device; None once taken, else why the transfer failed
        (libusb's words: "No such device", "Pipe error")."""

    @abc.abstractmethod
    def _strings(self) -> tuple[str, str, str]:
        """Manufacturer, product, serial number."""

    # hid.device ---------------------------------------------------------------------------------------------------

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        if not (self._present() and self._matches(vendor_id, product_id, serial_number)):
            raise OSError("open failed")
        self._attach()

    def open_path(self, path: bytes | str) -> None:
        path = path.encode() if isinstance(path, str) else bytes(path)
        if not (self._present() and path == self._mcu.path):
            raise OSError("open failed")
        self._attach()

    def close(self) -> None:
        with self._mcu._lock:
            self._mcu._handles.discard(self)
        self._open = False
        self._inbox.put(None)       # wake a blocked reader

    def write(self, buff) -> int:
        self._check()
        data = bytes(buff)
        if self._gone:
            self._error = "hid_write/libusb_interrupt_transfer: No such device"
            return -1
        if not data:
            return -1
        # an unnumbered device: the first byte is hidapi's report id 0 and not sent on the wire
        if data[0] != p.REPORT_ID:
            self._error = f"report id {data[0]} on a device without numbered reports"
            return -1
        failed = self._send(data[1:])
        if failed is not None:
            self._error = f"hid_write/libusb_interrupt_transfer: {failed}"
            return -1
        return len(data)

    def get_input_report(self, report_num: int, max_length: int) -> list[int]:
        return self._get_report(c.REPORT_INPUT, report_num, max_length)

    def get_feature_report(self, report_num: int, max_length: int) -> list[int]:
        return self._get_report(c.REPORT_FEATURE, report_num, max_length)

    def send_feature_report(self, buff) -> int:
        self._check()
        data = bytes(buff)
        if self._gone or not data:
            return -1
        body = data[1:] if data[0] == 0 else data        # id 0 is hidapi's "no id": not sent
        try:
            self._mcu.control(c.CLASS_OUT, c.HID_SET_REPORT, c.REPORT_FEATURE << 8 | data[0], c.INTERFACE, body)
        except OSError as err:
            self._error = f"hid_send_feature_report/libusb_control_transfer: {err.strerror}"
            return -1
        return len(data)

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        self._check()
        if self._gone:
            raise OSError("read error")
        try:
            if self._nonblocking:
                report = self._inbox.get_nowait()
            else:
                report = self._inbox.get(timeout=timeout_ms / 1000 if timeout_ms > 0 else None)
        except queue.Empty:
            return []
        if report is None:
            if self._gone:
                raise OSError("read error")
            return []
        return list(report[:max_length])

    def set_nonblocking(self, v: int) -> int:
        self._check()
        self._nonblocking = bool(v)
        return 0

    def get_manufacturer_string(self) -> str:
        self._check()
        return self._strings()[0]

    def get_product_string(self) -> str:
        self._check()
        return self._strings()[1]

    def get_serial_number_string(self) -> str:
        self._check()
        return self._strings()[2]

    def error(self) -> str:
        return self._error

    def _get_report(self, kind: int, report_num: int, max_length: int) -> list[int]:
        """GET_REPORT on the control pipe, as hidapi makes it: id 0 is not asked for but comes back first."""
        self._check()
        if self._gone:
            raise OSError("read error")
        skipped = [report_num] if report_num == 0 else []
        try:
            data = self._mcu.control(c.CLASS_IN, c.HID_GET_REPORT, kind << 8 | report_num, c.INTERFACE,
                                     max(0, max_length - len(skipped)))
        except OSError as err:
            self._error = f"hid_get_report/libusb_control_transfer: {err.strerror}"
            raise OSError("read error") from None
        return skipped + list(data)

    # the device's side ---------------------------------------------------------------------------------------------

    def _deliver(self, report: bytes) -> None:
        self._inbox.put(report)

    def _lost(self) -> None:
        self._gone = True
        self._inbox.put(None)

    def _attach(self) -> None:
        with self._mcu._lock:
            self._open, self._gone = True, False
            self._mcu._handles.add(self)

    def _check(self) -> None:
        if not self._open:
            raise ValueError("not open")
