"""The sequencer's control pipe: the USB 2.0 chapter 9 and HID 1.11 section 7.2 requests a host sends it.

Both sequencers (the Python model and the firmware under simavr) take them through
`control(request_type, request, value, index, data_or_length)`, which returns the IN stage's bytes (b"" for a
request without IN data) or raises `ControlStall`, what libusb reports as LIBUSB_ERROR_PIPE. The answers, once
the device is configured (the interface and its two interrupt endpoints exist only then: a request error before):

    GET_STATUS             device 0 (bus powered, no remote wake-up); interface 0: 0; endpoint 0x00/0x80: 0;
                           0x81/0x02: bit 0 = Halt
    SET_FEATURE(HALT)      0x81/0x02: the endpoint STALLs its transactions (a write fails; reports wait)
    CLEAR_FEATURE(HALT)    0x81/0x02: the pipe restarts (no stall, empty FIFO, data toggle DATA0); 0x00/0x80:
                           nothing to clear
    GET_CONFIGURATION 1, GET_INTERFACE 0 (interface 0), SET_CONFIGURATION(1): every pipe restarts and the
                           queued reports are dropped
    GET_REPORT(Input, 0)   `protocol.input_report`: the state now, nothing taken from the IN endpoint's queue
    SET_REPORT(Output, 0)  up to 64 bytes: a request as on the OUT endpoint; its reply comes on the IN endpoint
                           (the firmware STALLs it while its queue lacks room for the reply; the model's has no bound)
    SET_IDLE, SET_PROTOCOL accepted

and every other request STALLs. The model does not model descriptors (the emulated USB tree's, from
`hil.usb.emulator.devices`, which the firmware's are generated from), the address or leaving the Configured state: it
raises `NotImplementedError` for GET_DESCRIPTOR, SET_ADDRESS and SET_CONFIGURATION other than 1.
"""

from __future__ import annotations

import errno

# bmRequestType (USB 2.0 table 9-2)
DIR_IN = 0x80
TYPE_MASK, TYPE_STANDARD, TYPE_CLASS = 0x60, 0x00, 0x20
RECIPIENT_MASK, RECIPIENT_DEVICE, RECIPIENT_INTERFACE, RECIPIENT_ENDPOINT = 0x1F, 0, 1, 2
TO_ENDPOINT = TYPE_STANDARD | RECIPIENT_ENDPOINT
CLASS_IN = DIR_IN | TYPE_CLASS | RECIPIENT_INTERFACE      # 0xA1
CLASS_OUT = TYPE_CLASS | RECIPIENT_INTERFACE              # 0x21

# standard requests (USB 2.0 table 9-4) and the one feature here (table 9-6)
GET_STATUS, CLEAR_FEATURE, SET_FEATURE, SET_ADDRESS, GET_DESCRIPTOR = 0, 1, 3, 5, 6
GET_CONFIGURATION, SET_CONFIGURATION, GET_INTERFACE, SET_INTERFACE = 8, 9, 10, 11
ENDPOINT_HALT = 0

# HID class requests (HID 1.11 section 7.2) and report types (wValue's high byte; its low byte is the report id)
HID_GET_REPORT, HID_GET_IDLE, HID_GET_PROTOCOL = 0x01, 0x02, 0x03
HID_SET_REPORT, HID_SET_IDLE, HID_SET_PROTOCOL = 0x09, 0x0A, 0x0B
REPORT_INPUT, REPORT_OUTPUT, REPORT_FEATURE = 1, 2, 3

# the sequencer's interface and endpoints
INTERFACE = 0
EP_IN, EP_OUT = 0x81, 0x02
ENDPOINTS = (EP_IN, EP_OUT)


class ControlStall(OSError):
    """The device answered a control request with a STALL (a request error)."""

    def __init__(self, detail: str) -> None:
        super().__init__(errno.EPIPE, f"Pipe error: {detail}")


def describe(request_type: int, request: int, value: int, index: int) -> str:
    """The request, for an error message."""
    return f"request 0x{request_type:02x}/{request} value 0x{value:04x} index 0x{index:04x}"
