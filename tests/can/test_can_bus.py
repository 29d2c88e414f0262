"""The emulated bus: frame length with stuff bits, arbitration by id, error frames, bus-off."""

from __future__ import annotations

import time

import can
import pytest

from hil.can.emulator.bus import BUS_OFF_TEC, EmulatedBus, Verdict, frame_bits


def msg(ident: int, data: bytes = b"", extended: bool = False) -> can.Message:
    return can.Message(arbitration_id=ident, data=data, is_extended_id=extended)


def test_frame_length_counts_stuff_bits():
    # 1 SOF + 11 id + RTR + IDE + r0 + 4 DLC + 15 CRC + delimiters, ACK, EOF, IFS: 47 bits + stuffing
    assert 47 <= frame_bits(msg(0x555)) <= 47 + 8
    eight = frame_bits(msg(0x101, bytes(8)))
    assert 111 <= eight <= 135                           # the reference: 111 before stuffing, up to ~130
    assert frame_bits(msg(0x101, b"\x55" * 8)) < eight     # alternating bits need no stuffing
    assert frame_bits(msg(0x1ABCDE, b"", extended=True)) > frame_bits(msg(0x1AB))


@pytest.fixture
def bus():
    b = EmulatedBus(125_000)
    yield b
    b.close()


def test_the_lowest_id_wins_arbitration_and_each_node_sends_in_order():
    bus = EmulatedBus(10_000)                            # 12 ms a frame: the others queue while the first is sent
    a, b, c, rx, blocker = (bus.attach(n) for n in ("a", "b", "c", "rx", "blocker"))
    try:
        blocker.send(msg(0x7F0, bytes(8)))
        end = time.monotonic() + 5.0
        while bus.on_wire is None and time.monotonic() < end:
            time.sleep(0.0005)
        a.send(msg(0x300))
        b.send(msg(0x101))
        c.send(msg(0x102))
        c.send(msg(0x050))                               # behind 0x102 in c's own queue (a FIFO, as slcan's)
        got = [m.arbitration_id for m in (rx.recv(5.0) for _ in range(5)) if m is not None]
        assert got == [0x7F0, 0x101, 0x102, 0x050, 0x300]
    finally:
        for p in (a, b, c, rx, blocker):
            p.shutdown()
        bus.close()


def test_frames_take_their_time_on_the_wire(bus):
    tx, rx = bus.attach("tx"), bus.attach("rx")
    t0 = time.monotonic()
    for _ in range(20):
        tx.send(msg(0x101, bytes(8)))
    for _ in range(20):
        assert rx.recv(2.0) is not None
    took = time.monotonic() - t0
    floor = 20 * frame_bits(msg(0x101, bytes(8))) / 125_000
    assert took >= floor * 0.95, f"20 frames in {took * 1000:.1f} ms, less than their {floor * 1000:.1f} ms on the wire"
    for p in (tx, rx):
        p.shutdown()


def test_a_bit_error_makes_an_error_frame_and_the_frame_is_resent(bus):
    tx, rx = bus.attach("tx"), bus.attach("rx")
    left = {"n": 2}

    def tap(m, source):
        if source == "tx" and left["n"]:
            left["n"] -= 1
            return Verdict(error=True)
        return None
    bus.add_tap(tap)
    tx.send(msg(0x123, b"\x01"))
    got = rx.recv(1.0)
    assert got is not None and bytes(got.data) == b"\x01" and rx.recv(0.05) is None
    assert bus.error_frames == 2 and tx.counters.tec == 16 - 1 and rx.counters.rec == 2
    for p in (tx, rx):
        p.shutdown()


def test_too_many_errors_take_the_transmitter_bus_off(bus):
    tx, rx = bus.attach("tx"), bus.attach("rx")
    bus.add_tap(lambda m, source: Verdict(error=True) if source == "tx" else None)
    tx.send(msg(0x123))
    end = time.monotonic() + 2.0
    while not tx.counters.bus_off and time.monotonic() < end:
        time.sleep(0.01)
    assert tx.counters.bus_off and tx.counters.tec >= BUS_OFF_TEC and tx.state == can.BusState.ERROR
    with pytest.raises(can.CanOperationError, match="bus-off"):
        tx.send(msg(0x123))
    assert rx.recv(0.05) is None
    tx.recover()
    assert not tx.counters.bus_off
    for p in (tx, rx):
        p.shutdown()
