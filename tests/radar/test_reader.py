"""The frame reader over a real pty: delivery as the last byte arrives, counters, idle release, ping, disconnect."""

from __future__ import annotations

import queue
import time
from itertools import pairwise

import numpy as np
import pytest
import serial

from fixtures.waits import wait_for
from hil.errors import DeviceDisconnected, DeviceTimeout
from hil.radar.frames import MAGIC, Frame, encode_frame
from hil.radar.pplcount import (
    PeopleCountingDecoder,
    PeopleCountingFrame,
    encode_people_counting,
)
from hil.radar.reader import ACK_PING, FrameReader

from .ptys import PtyPeer


def frame_bytes(number: int, n: int = 5, **kw) -> bytes:
    rng = np.random.default_rng(number)
    return encode_frame(Frame(number, points=rng.normal(size=(n, 4)).astype(np.float32),
                              side_info=rng.integers(0, 500, (n, 2)), **kw))


@pytest.fixture
def peer():
    p = PtyPeer()
    yield p
    p.close()


def test_frames_arrive_in_order_with_the_time_of_their_last_byte(peer):
    with FrameReader(peer.path, label="slot 2 data") as reader:
        before = time.monotonic()
        peer.write(b"garbage" + frame_bytes(1) + frame_bytes(2))
        first, second = reader.get(5), reader.get(5)
        assert (first.frame_number, second.frame_number) == (1, 2)
        assert before <= first.arrival_time <= second.arrival_time <= time.monotonic()
        assert first.points.shape == (5, 4)
        c = reader.counters
        assert (c.frames, c.bytes_skipped) == (2, 7) and reader.chunks >= 1 and reader.last_arrival is not None


def test_a_frame_is_delivered_when_its_last_byte_arrives_not_before(peer):
    data = frame_bytes(7, 30)
    with FrameReader(peer.path) as reader:
        peer.write(data[:-1])
        with pytest.raises(DeviceTimeout, match=r"no frame in 0.3 s \(0 frames"):
            reader.get(0.3)
        sent = time.monotonic()
        peer.write(data[-1:])
        frame = reader.get(5)
        assert frame.frame_number == 7 and frame.arrival_time >= sent


def test_a_frame_with_an_ambiguous_tail_is_released_when_the_line_goes_idle(peer):
    data = encode_frame(Frame(3, points=np.ones((2, 4), np.float32)), padding=lambda n: b"\xaa" * (n - 1) + MAGIC[:1])
    with FrameReader(peer.path) as reader:
        peer.write(data)
        sent = time.monotonic()
        frame = reader.get(5)
        assert frame.frame_number == 3 and frame.arrival_time <= sent + 1.0


def test_callback_and_shared_queue_delivery(peer):
    seen: list[int] = []
    shared: queue.Queue = queue.Queue()
    with FrameReader(peer.path, on_frame=lambda f: seen.append(f.frame_number), frames=shared):
        peer.write(frame_bytes(10) + frame_bytes(11))
        assert [shared.get(timeout=5).frame_number for _ in range(2)] == [10, 11]
    assert seen == [10, 11]


def test_on_chunk_sees_every_byte(peer):
    chunks: list[tuple[float, bytes]] = []
    data = frame_bytes(1) + b"tail"
    with FrameReader(peer.path, on_chunk=lambda t, d: chunks.append((t, d))) as reader:
        peer.write(data)
        reader.get(5)
        deadline = time.monotonic() + 5
        while sum(len(d) for _, d in chunks) < len(data) and time.monotonic() < deadline:
            time.sleep(0.01)
    assert b"".join(d for _, d in chunks) == data


def test_a_disconnect_ends_the_thread_and_is_reported_never_swallowed(peer):
    reported: list[DeviceDisconnected] = []
    reader = FrameReader(peer.path, label="slot 4 data", on_disconnect=reported.append).start()
    try:
        peer.write(frame_bytes(1))
        assert reader.get(5).frame_number == 1
        peer.close()
        assert reader.disconnected.wait(5)
        reader._thread.join(5)
        assert not reader.running
        assert reported and "slot 4 data" in str(reported[0]) and "went away" in str(reported[0])
        with pytest.raises(DeviceDisconnected):
            reader.get(1)
        with pytest.raises(DeviceDisconnected):
            reader.check()
    finally:
        reader.stop()


def test_frames_before_a_disconnect_are_still_handed_out(peer):
    reader = FrameReader(peer.path).start()
    try:
        peer.write(frame_bytes(1) + frame_bytes(2))
        time.sleep(0.3)
        peer.close()
        assert reader.disconnected.wait(5)
        assert [f.frame_number for f in reader.iter_frames(1)] == [1, 2]
    finally:
        reader.stop()


def test_a_failing_callback_ends_the_thread_and_is_kept(peer):
    def boom(frame):
        raise ValueError("consumer bug")
    reader = FrameReader(peer.path, on_frame=boom).start()
    try:
        peer.write(frame_bytes(1))
        reader._thread.join(5)
        with pytest.raises(ValueError, match="consumer bug"):
            reader.check()
    finally:
        reader.stop()


def test_set_baud_switches_the_port_and_watches_for_the_ack_ping(peer):
    with FrameReader(peer.path) as reader:
        ping = reader.set_baud(1843200)
        assert reader.port.baudrate == 1843200
        peer.write(ACK_PING[:5])
        assert not ping.wait(0.2)
        peer.write(ACK_PING[5:] + frame_bytes(1))
        assert ping.wait(5) and reader.get(5).frame_number == 1
        assert reader.counters.bytes_skipped == 16


def test_stop_closes_only_a_port_it_opened(peer):
    port = serial.Serial(peer.path, 921600, timeout=0.1)
    reader = FrameReader(port).start()
    reader.stop()
    assert port.is_open and not reader.running
    port.close()
    reader = FrameReader(peer.path).start()
    reader.stop()
    assert not reader.port.is_open


def test_a_stop_at_the_frame_end_waits_for_the_frame_under_way_and_no_further(peer):
    import threading
    first, second = frame_bytes(1), frame_bytes(2, 40)
    chunks: list[bytes] = []
    reader = FrameReader(peer.path, on_chunk=lambda t, data: chunks.append(data)).start()
    peer.write(first + second[:100])
    assert reader.get(5).frame_number == 1
    wait_for(lambda: reader.counters.bytes == len(first) + 100, 5.0, "frame 2's first bytes read")
    ended: list[bool] = []
    stopping = threading.Thread(target=lambda: ended.append(reader.stop_at_frame_end(5.0)))
    stopping.start()
    stopping.join(0.3)
    assert stopping.is_alive(), "the reader stopped inside frame 2"
    peer.write(second[100:])
    stopping.join(5)
    peer.write(frame_bytes(3))
    assert ended == [True] and not reader.running
    assert b"".join(chunks) == first + second and reader.counters.frames == 2


def test_a_stop_at_the_frame_end_gives_up_on_a_frame_that_never_ends(peer):
    reader = FrameReader(peer.path).start()
    peer.write(frame_bytes(1)[:60])
    wait_for(lambda: reader.counters.bytes == 60, 5.0, "the frame's first bytes read")
    t0 = time.monotonic()
    assert reader.stop_at_frame_end(0.3) is False
    assert not reader.running and 0.3 <= time.monotonic() - t0 < 5


def test_the_people_counting_decoder_plugs_in(peer):
    with FrameReader(peer.path, decoder=PeopleCountingDecoder()) as reader:
        peer.write(encode_people_counting(PeopleCountingFrame(5, presence=1)))
        frame = reader.get(5)
        assert isinstance(frame, PeopleCountingFrame) and frame.presence == 1


def test_stop_is_prompt_even_with_no_data(peer):
    reader = FrameReader(peer.path).start()
    t0 = time.monotonic()
    reader.stop()
    assert not reader.running and time.monotonic() - t0 < 5


# --- against the emulated module -----------------------------------------------------------------------------------

def _stream(endpoint, reader):
    from hil.board import PROFILES_DIR
    from hil.radar.console import RadarCli
    cli = RadarCli(endpoint.cli, timeout_s=10, start_timeout_s=10)
    cli.configure(PROFILES_DIR / "ring_ssm.cfg")
    reader.get(10)
    return cli


def test_the_reader_rides_through_the_emulators_data_faults(emulated_radar):
    emulator = emulated_radar.emulator
    with FrameReader(emulated_radar.data, label="slot 0 data") as reader:
        cli = _stream(emulated_radar, reader)
        try:
            emulator.inject("garbage", bytes=700)
            emulator.inject("truncate", frames=2, keep_fraction=0.4)
            seen = [reader.get(10).frame_number for _ in range(6)]
            emulator.inject("drop_bytes", count=40)
            seen += [reader.get(10).frame_number for _ in range(4)]
        finally:
            cli.close()
        c = reader.counters
        assert seen == sorted(seen) and c.bytes_skipped >= 700
        assert c.rejected.get("magic_inside", 0) >= 2 and c.frames >= 11


def test_a_stall_shows_as_missing_frame_numbers(emulated_radar):
    with FrameReader(emulated_radar.data) as reader:
        cli = _stream(emulated_radar, reader)
        try:
            numbers = [reader.get(10).frame_number]
            emulated_radar.emulator.inject("stall", seconds=0.5)
            # frames already sent before the stall may still be queued: the gap shows among the next ones
            numbers += [reader.get(10).frame_number for _ in range(10)]
        finally:
            cli.close()
        gaps = [b - a for a, b in pairwise(numbers)]
        assert min(gaps) >= 1 and max(gaps) > 2, numbers   # 15 frames/s: about 7 frames were due during the stall
