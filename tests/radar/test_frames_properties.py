"""Property tests of the SDK 3.x frame codec against random frames and hostile streams.

Corruption and "untouched" are defined in `corruption.py` (on byte origins). Every untouched frame must come back, in
order; every frame that comes back must be byte-for-byte on the wire.
"""

from __future__ import annotations

import struct

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.radar.frames import (
    HEADER_BYTES,
    MAGIC,
    TEMPERATURE_DTYPE,
    Frame,
    FrameDecoder,
    encode_frame,
)

from .corruption import corrupt, corruption_ops, is_subsequence, untouched

SETTINGS = settings(max_examples=60)


@st.composite
def frames(draw, number: int | None = None) -> Frame:
    n = draw(st.integers(0, 24))
    nr = draw(st.sampled_from([8, 16, 32]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    f = Frame(
        frame_number=draw(st.integers(0, 2**32 - 1)) if number is None else number,
        subframe_number=draw(st.integers(0, 3)),
        time_cpu_cycles=draw(st.integers(0, 2**32 - 1)),
        version=draw(st.sampled_from([0x03050004, 0x03060000, 0x03020001])),
        platform=draw(st.sampled_from([0xA6843, 0xA1843, 0xA6443])),
    )
    with_points = draw(st.sampled_from(["points+side", "points", "none"]))
    if with_points != "none":
        f.points = draw(arrays(np.float32, (n, 4), elements=st.floats(width=32)))
        if with_points == "points+side" and n:
            f.side_info = draw(arrays(np.int16, (n, 2)))
    else:
        f.num_detected_obj = n
    if draw(st.booleans()):
        f.range_profile = rng.integers(0, 2**16, nr, dtype=np.uint16)
    if draw(st.booleans()):
        f.noise_profile = rng.integers(0, 2**16, nr, dtype=np.uint16)
    if draw(st.integers(0, 3)) == 0:
        f.azimuth_heatmap = rng.integers(-2**15, 2**15, nr * draw(st.sampled_from([2, 8, 12])) * 2, dtype=np.int16)
        f.azimuth_heatmap_type = draw(st.sampled_from([4, 8]))
    if draw(st.integers(0, 3)) == 0:
        f.range_doppler_heatmap = rng.integers(0, 2**16, nr * 16, dtype=np.uint16)
    if draw(st.booleans()):
        f.stats = rng.integers(0, 2**32, 6, dtype=np.uint32)
        f.temperature = np.frombuffer(rng.bytes(TEMPERATURE_DTYPE.itemsize), TEMPERATURE_DTYPE).reshape(())
    return f


padding = st.binary(min_size=31, max_size=31).map(lambda b: (lambda n: b[:n]))


def encoded(frame: Frame, pad=None) -> bytes:
    data = encode_frame(frame, padding=pad)
    assume(data.find(MAGIC, 8) < 0)   # a payload that holds the magic word is undecodable on the wire too
    return data


def unpadded(frame: Frame) -> bytes:
    """Header and TLVs of the encoding of `frame`, without the padding."""
    data = encode_frame(frame)
    n_tlvs = struct.unpack_from("<I", data, 32)[0]
    off = HEADER_BYTES
    for _ in range(n_tlvs):
        off += 8 + struct.unpack_from("<I", data, off + 4)[0]
    return data[:off]


def decode_all(stream: bytes, cuts: list[int] = ()) -> tuple[list[Frame], FrameDecoder]:
    decoder = FrameDecoder()
    out: list[Frame] = []
    last = 0
    for cut in sorted(set(cuts)) + [len(stream)]:
        out += decoder.feed(stream[last:cut], arrival_time=float(cut))
        last = cut
    out += decoder.finish()
    return out, decoder


def assert_consistent(frames_out: list[Frame], stream: bytes, decoder: FrameDecoder) -> None:
    """Each delivered frame is self-consistent and lies byte for byte in the stream; every byte is accounted for."""
    accepted = 0
    for f in frames_out:
        n = f.detected_objects
        if f.points is not None:
            assert f.points.shape == (n, 4) and f.points.dtype == np.float32
        if f.side_info is not None:
            assert f.side_info.shape == (n, 2) and f.side_info.dtype == np.int16
        if f.range_profile is not None and f.noise_profile is not None:
            assert f.range_profile.shape == f.noise_profile.shape
        body = unpadded(f)
        assert stream.find(body) >= 0
        accepted += struct.unpack_from("<I", body, 12)[0]
    c = decoder.counters
    assert c.frames == len(frames_out)
    assert c.bytes == len(stream) == accepted + c.bytes_skipped and decoder.pending_bytes == 0


@SETTINGS
@given(frames(), padding)
def test_random_frames_encode_and_decode_equal(frame, pad):
    data = encoded(frame, pad)
    assert len(data) % 32 == 0 and len(data) - len(unpadded(frame)) < 32
    out, decoder = decode_all(data)
    assert out == [frame]
    assert decoder.counters.bytes_skipped == 0 and decoder.counters.rejected == {}


@SETTINGS
@given(st.lists(frames(), min_size=1, max_size=6), st.lists(st.integers(0, 20000), max_size=12))
def test_chunking_at_arbitrary_points_gives_the_same_frames(frame_list, cuts):
    stream = b"".join(encoded(f) for f in frame_list)
    whole, _ = decode_all(stream)
    chunked, decoder = decode_all(stream, [c % (len(stream) + 1) for c in cuts])
    assert whole == chunked == frame_list
    assert decoder.counters.bytes_skipped == 0


@settings(max_examples=120)
@given(st.lists(frames(), min_size=2, max_size=7), st.lists(corruption_ops, min_size=1, max_size=6),
       st.lists(st.integers(0, 20000), max_size=8))
@example(   # a flipped type bit turns the noise profile into the points of numDetectedObj = 2, after the range profile
    [Frame(7, num_detected_obj=2, range_profile=np.arange(16, dtype=np.uint16),
           noise_profile=np.arange(16, dtype=np.uint16)), Frame(8, points=np.zeros((1, 4), np.float32))],
    [("flip", 80.5 / 192, 1)], [])
def test_corruption_never_raises_never_yields_inconsistent_frames_and_keeps_untouched_ones(frame_list, ops, cuts):
    parts = [encoded(f) for f in frame_list]
    stream = b"".join(parts)
    offsets = np.cumsum([0] + [len(p) for p in parts])
    spans = list(zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True))
    bad, origin = corrupt(stream, spans, ops)
    out, decoder = decode_all(bad)
    assert_consistent(out, bad, decoder)
    kept = [frame_list[k] for k in untouched(spans, origin)]
    assert is_subsequence(kept, out)
    chunked, _ = decode_all(bad, [c % (len(bad) + 1) for c in cuts])
    assert chunked == out


@SETTINGS
@given(st.binary(max_size=4096))
def test_random_bytes_never_raise(data):
    out, decoder = decode_all(data)
    assert_consistent(out, data, decoder)


@SETTINGS
@given(st.lists(st.one_of(st.binary(max_size=64), st.just(MAGIC), st.just(MAGIC + struct.pack("<I", 0x03050004)),
                          frames().map(encode_frame)), max_size=12))
def test_hostile_streams_of_magic_words_headers_and_frames_never_raise(pieces):
    data = b"".join(pieces)
    out, decoder = decode_all(data)
    assert_consistent(out, data, decoder)
