"""The emulated adapter meets hostile command lines: one reply each (CR, BEL or an answer), and it keeps serving."""

from __future__ import annotations

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.can.emulator.bus import EmulatedBus
from hil.can.emulator.slcan import SlcanAdapter, format_frame, parse_frame


@pytest.fixture(scope="module")
def port():
    bus = EmulatedBus(500_000)
    adapter = SlcanAdapter(bus)
    p = serial.serial_for_url(adapter.path, timeout=2.0)
    yield p
    p.close()
    adapter.close()
    bus.close()


def ask(port, line: bytes) -> bytes:
    port.write(line + b"\r")
    out = b""
    while not out.endswith((b"\r", b"\x07")):
        chunk = port.read(1)
        assert chunk, f"no answer to {line!r} (so far {out!r})"
        out += chunk
    return out


lines = st.one_of(
    st.text(alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=70),
    st.builds(lambda c, rest: c + rest, st.sampled_from(list("tTrRSsOLCFVvNZMm")),
              st.text(alphabet="0123456789ABCDEFabcdefgxyz", max_size=24)))


@settings(max_examples=100)
@given(lines)
def test_every_line_gets_one_reply_and_the_adapter_keeps_serving(port, line):
    reply = ask(port, line.encode())
    assert reply.endswith((b"\r", b"\x07"))
    assert ask(port, b"V") == b"V1013\r"


@settings(max_examples=150)
@given(st.text(max_size=30))
def test_parse_frame_never_raises_and_round_trips(text):
    assert parse_frame("t12²") is None and parse_frame("") is None
    msg = parse_frame(text)
    if msg is not None:
        again = parse_frame(format_frame(msg))
        assert again is not None and again.arbitration_id == msg.arbitration_id
        assert bytes(again.data) == bytes(msg.data) and again.is_remote_frame == msg.is_remote_frame
