"""The 3D People Counting codec: the reference layout, checksum, TLV lengths with their header, robustness."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.radar.frames import MAGIC
from hil.radar.pplcount import (
    POINT_DTYPE,
    TARGET_DTYPE,
    PeopleCountingDecoder,
    PeopleCountingFrame,
    encode_people_counting,
    header_checksum,
)

from .corruption import corrupt, corruption_ops, is_subsequence, untouched


def hand_built(tlvs: list[tuple[int, bytes]], *, number: int = 42, checksum: int | None = None,
               total: int | None = None) -> bytes:
    body = b"".join(struct.pack("<II", t, 8 + len(p)) + p for t, p in tlvs)
    words = [0x03050004, total if total is not None else 48 + len(body), 0xA6843, number, 0, 100, 2000, 300, 400]
    header = MAGIC + struct.pack("<9I2H", *words, len(tlvs), 0)
    if checksum is None:
        s = sum(struct.unpack("<24H", header))
        checksum = ~((s >> 16) + (s & 0xFFFF)) & 0xFFFF
    return header[:-2] + struct.pack("<H", checksum) + body


UNITS = struct.pack("<5f", 0.01, 0.02, 0.05, 0.0025, 0.04)
POINTS = struct.pack("<bbhHH", 10, -20, -4, 800, 250) + struct.pack("<bbhHH", 0, 5, 6, 1200, 100)
TARGET = struct.pack("<I9f16f2f", 3, 0.5, 2.0, 0.1, 0.0, -0.8, 0.0, 0, 0, 0, *([0.0] * 16), 1.0, 0.9)


def decode(data: bytes, cuts=()) -> tuple[list[PeopleCountingFrame], PeopleCountingDecoder]:
    decoder = PeopleCountingDecoder()
    out, last = [], 0
    for cut in sorted(set(cuts)) + [len(data)]:
        out += decoder.feed(data[last:cut], float(cut))
        last = cut
    return out + decoder.finish(), decoder


def test_a_hand_built_frame_decodes():
    data = hand_built([(6, UNITS + POINTS), (7, TARGET), (8, bytes([0, 253, 0])), (11, struct.pack("<I", 1))])
    (frame,), decoder = decode(data)
    assert frame.frame_number == 42 and frame.frame_processing_time_us == 2000 and frame.uart_sending_time_us == 400
    assert frame.points.dtype == POINT_DTYPE and frame.points["range"].tolist() == [800, 1200]
    assert frame.targets["tid"].tolist() == [3] and frame.targets["vel"][0].tolist() == pytest.approx([0, -0.8, 0])
    assert frame.target_index.tolist() == [0, 253, 0] and frame.presence == 1
    r, az, el, v, snr = frame.spherical()[0]
    assert (r, az, el, v, snr) == pytest.approx((2.0, -0.4, 0.1, -0.2, 10.0))
    x, y, z, _ = frame.cartesian()[0]
    assert y == pytest.approx(2.0 * np.cos(0.1) * np.cos(-0.4)) and z == pytest.approx(2.0 * np.sin(0.1))
    assert decoder.counters.tlv_types == {6: 1, 7: 1, 8: 1, 11: 1}


def test_encoder_matches_the_hand_built_layout_and_checksum():
    data = hand_built([(6, UNITS + POINTS), (11, struct.pack("<I", 0))], number=7)
    frame = PeopleCountingFrame(7, chirp_processing_margin=100, frame_processing_time_us=2000,
                                tracking_processing_time_us=300, uart_sending_time_us=400,
                                point_units=np.frombuffer(UNITS, np.float32), points=np.frombuffer(POINTS, POINT_DTYPE),
                                presence=0)
    assert encode_people_counting(frame) == data
    s = sum(struct.unpack("<24H", data[:48]))
    assert (s >> 16) + (s & 0xFFFF) == 0xFFFF   # a valid header folds to all ones
    assert header_checksum(data[:46] + b"\0\0") == struct.unpack_from("<H", data, 46)[0]


GOOD = hand_built([(11, struct.pack("<I", 1))], number=99)


@pytest.mark.parametrize("bad, reason", [
    (hand_built([(11, struct.pack("<I", 1))], checksum=0x1234), "checksum"),
    (hand_built([(11, struct.pack("<I", 1))], total=40), "length"),
    (hand_built([(11, struct.pack("<I", 1))], total=58), "tlv_length"),
    (hand_built([(11, struct.pack("<I", 1))], total=100), "magic_inside"),
    (hand_built([(12, b"\0\0\0\0")]), "tlv_type"),
    (hand_built([(11, b"\0\0")]), "tlv_length"),
    (hand_built([(6, UNITS + POINTS[:5])]), "tlv_length"),
    (hand_built([(7, TARGET[:100])]), "tlv_length"),
    (hand_built([(11, b"\0" * 4), (11, b"\0" * 4)]), "tlv_duplicate"),
])
def test_bad_frames_are_rejected_and_the_next_one_survives(bad, reason):
    frames, decoder = decode(bad + GOOD)
    assert [f.frame_number for f in frames] == [99]
    assert decoder.counters.rejected == {reason: 1}


def test_tlv_lengths_include_their_header():
    data = hand_built([(11, struct.pack("<I", 1))])
    assert struct.unpack_from("<II", data, 48) == (11, 12) and len(data) == 60   # no padding either


@st.composite
def ppl_frames(draw) -> PeopleCountingFrame:
    f = PeopleCountingFrame(draw(st.integers(0, 2**32 - 1)), uart_sending_time_us=draw(st.integers(0, 2**32 - 1)))
    if draw(st.booleans()):
        f.point_units = draw(arrays(np.float32, 5, elements=st.floats(width=32)))
        f.points = draw(arrays(POINT_DTYPE, draw(st.integers(0, 30))))
    if draw(st.booleans()):
        f.targets = draw(arrays(TARGET_DTYPE, draw(st.integers(0, 3))))
    if draw(st.booleans()):
        f.target_index = draw(arrays(np.uint8, draw(st.integers(0, 30))))
    if draw(st.booleans()):
        f.presence = draw(st.integers(0, 2**32 - 1))
    return f


def encoded(frame: PeopleCountingFrame) -> bytes:
    data = encode_people_counting(frame)
    assume(data.find(MAGIC, 8) < 0)
    return data


@settings(max_examples=60)
@given(st.lists(ppl_frames(), min_size=1, max_size=5), st.lists(st.integers(0, 10000), max_size=8))
def test_random_frames_round_trip_in_any_chunking(frame_list, cuts):
    stream = b"".join(encoded(f) for f in frame_list)
    out, decoder = decode(stream, [c % (len(stream) + 1) for c in cuts])
    assert out == frame_list and decoder.counters.bytes_skipped == 0


@settings(max_examples=80)
@given(st.lists(ppl_frames(), min_size=2, max_size=6), st.lists(corruption_ops, min_size=1, max_size=5))
def test_corruption_never_raises_and_keeps_untouched_frames(frame_list, ops):
    parts = [encoded(f) for f in frame_list]
    offsets = np.cumsum([0] + [len(p) for p in parts])
    spans = list(zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True))
    bad, origin = corrupt(b"".join(parts), spans, ops)
    out, decoder = decode(bad)
    for f in out:
        assert bad.find(encode_people_counting(f)) >= 0   # delivered frames are exactly what is on the wire
    assert is_subsequence([frame_list[k] for k in untouched(spans, origin)], out)
    accepted = sum(len(encode_people_counting(f)) for f in out)
    assert decoder.counters.bytes == len(bad) == accepted + decoder.counters.bytes_skipped


@settings(max_examples=60)
@given(st.binary(max_size=3000))
def test_random_bytes_never_raise(data):
    out, decoder = decode(MAGIC + data)
    assert decoder.counters.bytes == len(data) + 8
