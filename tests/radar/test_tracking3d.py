"""The 3D People Tracking codec: the reference layout (SDK 3.5 header, TLVs 1010-1021), units, robustness."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.radar.frames import MAGIC, Frame, FrameDecoder, encode_frame
from hil.radar.pplcount import POINT_DTYPE, TARGET_DTYPE, PeopleCountingDecoder
from hil.radar.tracking3d import HEIGHT_DTYPE, Tracking3dDecoder, Tracking3dFrame, encode_tracking3d

from .corruption import corrupt, corruption_ops, is_subsequence, untouched


def hand_built(tlvs: list[tuple[int, bytes]], *, number: int = 42, n_obj: int | None = None, pad: bool = True,
               total: int | None = None, version: int = 0x03050004, platform: int = 0xA6843,
               subframe: int = 0) -> bytes:
    """A frame as the reference describes it, built without the codec: TLV lengths count the payload only."""
    body = b"".join(struct.pack("<II", t, len(p)) + p for t, p in tlvs)
    used = 40 + len(body)
    pad_n = -used % 32 if pad else 0
    if n_obj is None:
        n_obj = next(((len(p) - 20) // 8 for t, p in tlvs if t == 1020), 0)
    header = MAGIC + struct.pack("<8I", version, total if total is not None else used + pad_n, platform, number,
                                 123456, n_obj, len(tlvs), subframe)
    return header + body + b"\x5a" * pad_n


UNITS = struct.pack("<5f", 0.01, 0.01, 0.00028, 0.00025, 0.04)   # the units measured on the real stream
POINTS = struct.pack("<bbhHH", 10, -20, -1000, 8000, 250) + struct.pack("<bbhHH", 0, 5, 600, 12000, 100)
TARGET = struct.pack("<I9f16f2f", 3, 0.5, 2.0, 0.1, 0.0, -0.8, 0.0, 0, 0, 0, *([0.0] * 16), 1.0, 0.9)
HEIGHT = struct.pack("<Iff", 3, 1.7, 0.1)


def decode(data: bytes, cuts=()) -> tuple[list[Tracking3dFrame], Tracking3dDecoder]:
    decoder = Tracking3dDecoder()
    out, last = [], 0
    for cut in sorted(set(cuts)) + [len(data)]:
        out += decoder.feed(data[last:cut], float(cut))
        last = cut
    return out + decoder.finish(), decoder


def test_a_hand_built_frame_decodes_with_its_units():
    data = hand_built([(1020, UNITS + POINTS), (1010, TARGET), (1011, bytes([3, 255])), (1012, HEIGHT),
                       (1021, struct.pack("<I", 1))])
    (frame,), decoder = decode(data)
    assert frame.frame_number == 42 and frame.time_cpu_cycles == 123456 and frame.detected_objects == 2
    assert frame.points.dtype == POINT_DTYPE and frame.points["range"].tolist() == [8000, 12000]
    assert frame.targets.dtype == TARGET_DTYPE and frame.targets["tid"].tolist() == [3]
    assert frame.targets["pos"][0].tolist() == pytest.approx([0.5, 2.0, 0.1])
    assert frame.heights.dtype == HEIGHT_DTYPE and (frame.heights["max_z"][0], frame.heights["min_z"][0]) == \
        pytest.approx((1.7, 0.1))
    assert frame.target_index.tolist() == [3, 255] and frame.presence == 1
    r, az, el, v, snr = frame.spherical()[0]
    assert (r, az, el, v, snr) == pytest.approx((2.0, -0.2, 0.1, -0.28, 10.0), rel=1e-5)
    x, y, z, _ = frame.cartesian()[0]
    assert y == pytest.approx(2.0 * np.cos(0.1) * np.cos(-0.2)) and z == pytest.approx(2.0 * np.sin(0.1))
    assert decoder.counters.tlv_types == {1010: 1, 1011: 1, 1012: 1, 1020: 1, 1021: 1}


def test_the_encoder_writes_the_hand_built_layout():
    data = hand_built([(1020, UNITS + POINTS), (1010, TARGET), (1012, HEIGHT), (1021, struct.pack("<I", 0))], number=7)
    frame = Tracking3dFrame(7, time_cpu_cycles=123456, point_units=np.frombuffer(UNITS, np.float32),
                            points=np.frombuffer(POINTS, POINT_DTYPE), targets=np.frombuffer(TARGET, TARGET_DTYPE),
                            heights=np.frombuffer(HEIGHT, HEIGHT_DTYPE), presence=0)
    encoded = encode_tracking3d(frame, padding=lambda n: b"\x5a" * n)
    assert encoded == data and len(encoded) % 32 == 0


def test_unpadded_frames_and_tlvs_in_any_order_decode():
    data = hand_built([(1021, struct.pack("<I", 1)), (1011, bytes(3)), (1020, UNITS + POINTS)], pad=False)
    assert len(data) % 32
    (frame, after), decoder = decode(data + GOOD)
    assert frame.presence == 1 and len(frame.points) == 2 and frame.target_index.tolist() == [0, 0, 0]
    assert after.frame_number == 99 and decoder.counters.bytes_skipped == 0


GOOD = hand_built([(1021, struct.pack("<I", 1))], number=99)


@pytest.mark.parametrize("bad, reason", [
    (hand_built([(1021, b"\0" * 4)], version=0x04010000), "version"),
    (hand_built([(1021, b"\0" * 4)], platform=0x1443), "platform"),
    (hand_built([(1021, b"\0" * 4)], subframe=4), "subframe"),
    (hand_built([(1021, b"\0" * 4)], total=20), "length"),
    (hand_built([(1021, b"\0" * 4)], total=50), "tlv_length"),
    (hand_built([(1021, b"\0" * 4)], total=200), "magic_inside"),
    (hand_built([(1, b"\0" * 16)], n_obj=1), "tlv_type"),
    (hand_built([(1021, b"\0" * 2)]), "tlv_length"),
    (hand_built([(1020, UNITS + POINTS[:5])]), "tlv_length"),
    (hand_built([(1010, TARGET[:100])]), "tlv_length"),
    (hand_built([(1012, HEIGHT + b"\0")]), "tlv_length"),
    (hand_built([(1020, UNITS + POINTS)], n_obj=3), "point_count"),
    (hand_built([(1021, b"\0" * 4), (1021, b"\0" * 4)]), "tlv_duplicate"),
])
def test_bad_frames_are_rejected_with_their_reason_and_the_next_one_survives(bad, reason):
    frames, decoder = decode(bad + GOOD)
    assert [f.frame_number for f in frames] == [99]
    assert decoder.counters.rejected == {reason: 1}


def test_bytes_after_an_unpadded_frame_are_skipped():
    frames, decoder = decode(hand_built([(1021, b"\0" * 4)], pad=False) + b"xyz" + GOOD)
    assert [f.frame_number for f in frames] == [42, 99] and decoder.counters.bytes_skipped == 3


def test_padding_that_does_not_align_is_rejected():
    frame = hand_built([(1021, b"\0" * 4)], pad=False)   # 52 bytes: padding would be 12
    bad = frame[:12] + struct.pack("<I", 52 + 5) + frame[16:] + b"\x5a" * 5
    frames, decoder = decode(bad + GOOD)
    assert [f.frame_number for f in frames] == [99] and decoder.counters.rejected == {"padding": 1}


def test_the_other_formats_decoders_refuse_a_tracking_stream_and_this_one_refuses_theirs():
    stream = hand_built([(1020, UNITS + POINTS), (1010, TARGET)]) * 3
    for other in (FrameDecoder(), PeopleCountingDecoder()):
        assert other.feed(stream, 0.0) + other.finish() == [] and other.counters.rejected_total >= 3
    sdk3 = encode_frame(Frame(1, points=np.zeros((2, 4), np.float32))) * 3
    frames, decoder = decode(sdk3)
    assert frames == [] and decoder.counters.rejected == {"tlv_type": 3}


@st.composite
def tracking_frames(draw) -> Tracking3dFrame:
    f = Tracking3dFrame(draw(st.integers(0, 2**32 - 1)), subframe_number=draw(st.integers(0, 3)),
                        time_cpu_cycles=draw(st.integers(0, 2**32 - 1)),
                        version=draw(st.sampled_from([0x03050004, 0x03060000])))
    if draw(st.booleans()):
        f.point_units = draw(arrays(np.float32, 5, elements=st.floats(width=32)))
        f.points = draw(arrays(POINT_DTYPE, draw(st.integers(0, 30))))
    else:
        f.num_detected_obj = draw(st.integers(0, 30))
    if draw(st.booleans()):
        f.targets = draw(arrays(TARGET_DTYPE, draw(st.integers(0, 3))))
    if draw(st.booleans()):
        f.target_index = draw(arrays(np.uint8, draw(st.integers(0, 30))))
    if draw(st.booleans()):
        f.heights = draw(arrays(HEIGHT_DTYPE, draw(st.integers(0, 3))))
    if draw(st.booleans()):
        f.presence = draw(st.integers(0, 2**32 - 1))
    return f


padding = st.binary(min_size=31, max_size=31).map(lambda b: (lambda n: b[:n]))


def encoded(frame: Tracking3dFrame, pad=None) -> bytes:
    data = encode_tracking3d(frame, padding=pad)
    assume(data.find(MAGIC, 8) < 0)   # a payload that holds the magic word is undecodable on the wire too
    return data


def wire_length(frame: Tracking3dFrame, stream: bytes) -> int:
    """totalPacketLen of `frame` where its header and TLVs lie byte for byte in `stream` (its padding may be any
    bytes, or none), or -1 when they are not there."""
    data = encode_tracking3d(frame)
    used = 40
    for _ in range(struct.unpack_from("<I", data, 32)[0]):
        used += 8 + struct.unpack_from("<I", data, used + 4)[0]
    for total in (len(data), used):
        if stream.find(data[:12] + struct.pack("<I", total) + data[16:used]) >= 0:
            return total
    return -1


def assert_accounted(frames: list[Tracking3dFrame], stream: bytes, decoder: Tracking3dDecoder) -> None:
    """Every delivered frame lies in the stream; every byte fed is in one of them or skipped."""
    lengths = [wire_length(f, stream) for f in frames]
    assert -1 not in lengths
    c = decoder.counters
    assert c.frames == len(frames) and c.bytes == len(stream) == sum(lengths) + c.bytes_skipped
    assert decoder.pending_bytes == 0


@settings(max_examples=60)
@given(tracking_frames(), padding)
def test_any_frame_encodes_and_decodes_to_the_same_frame(frame, pad):
    data = encoded(frame, pad)
    out, decoder = decode(data)
    assert out == [frame] and decoder.counters.bytes_skipped == 0 and decoder.counters.rejected == {}
    (back,) = out
    for name in ("points", "targets", "target_index", "heights"):
        a, b = getattr(frame, name), getattr(back, name)
        assert (a is None) == (b is None) and (a is None or np.asarray(a).tobytes() == b.tobytes())


@settings(max_examples=60)
@given(st.lists(tracking_frames(), min_size=1, max_size=5), st.lists(st.integers(0, 10000), max_size=8))
def test_random_frames_round_trip_in_any_chunking(frame_list, cuts):
    stream = b"".join(encoded(f) for f in frame_list)
    out, decoder = decode(stream, [c % (len(stream) + 1) for c in cuts])
    assert out == frame_list and decoder.counters.bytes_skipped == 0


@settings(max_examples=100)
@given(st.lists(tracking_frames(), min_size=2, max_size=6), st.lists(corruption_ops, min_size=1, max_size=5),
       st.lists(st.integers(0, 10000), max_size=6))
def test_corruption_never_raises_keeps_untouched_frames_and_counts_every_rejection(frame_list, ops, cuts):
    parts = [encoded(f) for f in frame_list]
    offsets = np.cumsum([0] + [len(p) for p in parts])
    spans = list(zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True))
    bad, origin = corrupt(b"".join(parts), spans, ops)
    out, decoder = decode(bad)
    assert_accounted(out, bad, decoder)
    assert is_subsequence([frame_list[k] for k in untouched(spans, origin)], out)
    assert decoder.counters.rejected_total == sum(decoder.counters.rejected.values())
    chunked, _ = decode(bad, [x % (len(bad) + 1) for x in cuts])
    assert chunked == out


@settings(max_examples=60)
@given(st.binary(max_size=3000))
def test_random_bytes_never_raise(data):
    stream = MAGIC + struct.pack("<I", 0x03050004) + data
    out, decoder = decode(stream)
    assert_accounted(out, stream, decoder)


@settings(max_examples=60)
@given(st.lists(st.one_of(st.binary(max_size=64), st.just(MAGIC), st.just(MAGIC + struct.pack("<I", 0x03050004)),
                          tracking_frames().map(encode_tracking3d)), max_size=10))
def test_hostile_streams_of_magic_words_headers_and_frames_never_raise(pieces):
    data = b"".join(pieces)
    out, decoder = decode(data)
    assert_accounted(out, data, decoder)
