"""The SDK 3.x frame codec: the bytes of the reference layout, every rejection reason, resynchronisation, counters."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from hil.radar.frames import (
    HEADER_BYTES,
    MAGIC,
    PLATFORM,
    SDK_VERSION,
    TEMPERATURE_DTYPE,
    Frame,
    FrameDecoder,
    TlvType,
    decode_frames,
    encode_frame,
    padding_bytes,
    stack_garbage,
    temperature_array,
)


def hand_built(tlvs: list[tuple[int, bytes]], *, n_obj: int, number: int = 7, pad: bytes | None = None,
               total: int | None = None, n_tlvs: int | None = None, version: int = SDK_VERSION,
               platform: int = PLATFORM, subframe: int = 0) -> bytes:
    """A frame laid out by the reference (header, payload-only TLV lengths, pad to 32), without `encode_frame`."""
    body = b"".join(struct.pack("<II", t, len(p)) + p for t, p in tlvs)
    used = HEADER_BYTES + len(body)
    if pad is None:
        pad = b"\xaa" * (-used % 32)
    header = MAGIC + struct.pack("<8I", version, total if total is not None else used + len(pad), platform, number,
                                 123456, n_obj, len(tlvs) if n_tlvs is None else n_tlvs, subframe)
    return header + body + pad


def points_payload(pts: list[tuple[float, float, float, float]]) -> bytes:
    return b"".join(struct.pack("<4f", *p) for p in pts)


PTS = [(0.5, 1.5, -0.25, 0.75), (-1.0, 2.0, 0.125, -0.5)]
SIDE = struct.pack("<4h", 120, 30, 95, 31)


def test_a_hand_built_frame_decodes_into_arrays():
    data = hand_built([(1, points_payload(PTS)), (7, SIDE), (2, struct.pack("<4H", 1, 2, 3, 4)),
                       (6, struct.pack("<6I", *range(6)))], n_obj=2)
    (frame,) = decode_frames(data)
    assert frame.frame_number == 7 and frame.time_cpu_cycles == 123456 and frame.detected_objects == 2
    assert frame.points.dtype == np.float32 and frame.points.shape == (2, 4)
    assert frame.points.tolist() == [list(p) for p in PTS]
    assert frame.side_info.dtype == np.int16 and frame.side_info.tolist() == [[120, 30], [95, 31]]
    assert frame.range_profile.tolist() == [1, 2, 3, 4] and frame.noise_profile is None
    assert frame.stats.tolist() == list(range(6))
    assert frame.tlv_types() == [1, 7, 2, 6]


def test_encode_frame_matches_the_reference_layout():
    frame = Frame(7, time_cpu_cycles=123456, points=np.array(PTS, np.float32),
                  side_info=np.array([[120, 30], [95, 31]]), range_profile=np.array([1, 2, 3, 4]),
                  stats=np.arange(6))
    expected = hand_built([(1, points_payload(PTS)), (7, SIDE), (2, struct.pack("<4H", 1, 2, 3, 4)),
                           (6, struct.pack("<6I", *range(6)))], n_obj=2, pad=stack_garbage(padding_bytes(144)))
    assert encode_frame(frame) == expected


def test_header_fields_and_padding():
    data = encode_frame(Frame(3, points=np.zeros((1, 4), np.float32)))
    magic, version, total, platform, number, _, n_obj, n_tlvs, subframe = struct.unpack_from("<8s8I", data)
    assert (magic, version, platform, number, n_obj, n_tlvs, subframe) == (MAGIC, 0x03050004, 0xA6843, 3, 1, 1, 0)
    assert total == len(data) == 64
    padding = data[HEADER_BYTES + 8 + 16:]
    assert len(padding) == 0 or all(padding)   # 40 + 8 + 16 = 64: aligned, so no padding at all
    data = encode_frame(Frame(3, points=np.zeros((2, 4), np.float32)))
    assert len(data) == 96 and len(data[80:]) == 16 and all(data[80:])   # garbage, not zeros


def test_default_padding_never_looks_like_the_start_of_a_magic_word():
    garbage = stack_garbage(31)
    assert len(garbage) == 31 and all(garbage) and not set(garbage) & set(MAGIC)


def test_custom_padding_and_its_length_is_checked():
    data = encode_frame(Frame(1, points=np.zeros((2, 4), np.float32)), padding=lambda n: b"\x55" * n)
    assert data.endswith(b"\x55" * 16)
    with pytest.raises(ValueError, match="padding"):
        encode_frame(Frame(1, points=np.zeros((2, 4), np.float32)), padding=lambda n: b"\x55")


def test_tlvs_in_the_firmware_order():
    frame = Frame(1, points=np.zeros((1, 4), np.float32), side_info=np.zeros((1, 2)), range_profile=np.ones(8),
                  noise_profile=np.ones(8), azimuth_heatmap=np.ones(8 * 12 * 2), range_doppler_heatmap=np.ones(8 * 16),
                  stats=np.ones(6), temperature=temperature_array(100))
    assert frame.tlv_types() == [1, 7, 2, 3, 8, 5, 6, 9]
    (decoded,) = decode_frames(encode_frame(frame))
    assert decoded == frame and decoded.tlv_types() == [1, 7, 2, 3, 8, 5, 6, 9]


def test_the_empty_points_tlv_quirk_round_trips():
    frame = Frame(9, points=np.zeros((0, 4), np.float32), stats=np.zeros(6))
    data = encode_frame(frame)
    assert struct.unpack_from("<II", data, HEADER_BYTES) == (TlvType.POINTS, 0)
    (decoded,) = decode_frames(data)
    assert decoded.points.shape == (0, 4) and decoded.side_info is None


def test_num_detected_obj_without_points_tlv():
    (decoded,) = decode_frames(encode_frame(Frame(2, num_detected_obj=5, stats=np.zeros(6))))
    assert decoded.points is None and decoded.detected_objects == 5


def test_heatmaps_take_their_shape_when_the_bins_are_known():
    nr, nd, nva = 8, 16, 12
    frame = Frame(1, azimuth_heatmap=np.arange(nr * nva * 2), range_doppler_heatmap=np.arange(nr * nd))
    (flat,) = decode_frames(encode_frame(frame))
    assert flat.azimuth_heatmap.shape == (nr * nva * 2,) and flat.range_doppler_heatmap.shape == (nr * nd,)
    (shaped,) = decode_frames(encode_frame(frame), range_bins=nr, doppler_bins=nd)
    assert shaped.azimuth_heatmap.shape == (nr, nva, 2) and shaped.range_doppler_heatmap.shape == (nr, nd)
    assert shaped.range_doppler_heatmap[1, 0] == nd   # range-major
    assert shaped == frame


def test_tlv_4_on_the_68xx_build():
    frame = Frame(1, azimuth_heatmap=np.arange(16), azimuth_heatmap_type=4)
    (decoded,) = decode_frames(encode_frame(frame))
    assert decoded.azimuth_heatmap_type == 4 and decoded.tlv_types() == [4]


def test_temperature_record():
    rec = temperature_array(1234, (41, 42, 43, 44, 50, 51, 52, 45, 46, 47))
    assert rec.dtype == TEMPERATURE_DTYPE and rec.dtype.itemsize == 28
    (decoded,) = decode_frames(encode_frame(Frame(1, stats=np.zeros(6), temperature=rec)))
    assert decoded.temperature["time_ms"] == 1234 and decoded.temperature["tx_degc"].tolist() == [50, 51, 52]
    assert decoded.temperature["report_valid"] == 0


def test_decoded_arrays_are_writeable():
    (decoded,) = decode_frames(encode_frame(Frame(1, points=np.ones((3, 4), np.float32))))
    decoded.points[:, 0] += 1
    assert decoded.points[0, 0] == 2


@pytest.mark.parametrize("frame, message", [
    (Frame(1, points=np.zeros((2, 3))), "points"),
    (Frame(1, points=np.zeros((2, 4)), side_info=np.zeros((3, 2))), "side_info"),
    (Frame(1, side_info=np.array([[40000, 0]])), "do not fit"),
    (Frame(1, range_profile=np.array([], np.uint16)), "empty"),
    (Frame(1, stats=np.zeros(5)), "stats"),
    (Frame(1, azimuth_heatmap=np.zeros(4), azimuth_heatmap_type=5), "azimuth_heatmap_type"),
    (Frame(1, temperature=np.zeros(7, np.int32)), "temperature"),
])
def test_encode_refuses_inconsistent_frames(frame, message):
    with pytest.raises(ValueError, match=message):
        encode_frame(frame)


GOOD = hand_built([(1, points_payload(PTS)), (7, SIDE)], n_obj=2, number=100)


@pytest.mark.parametrize("bad, reason", [
    (hand_built([(1, points_payload(PTS))], n_obj=2, version=0x02010000), "version"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, platform=0x12345), "platform"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, subframe=4), "subframe"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, total=100), "length"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, total=1 << 24), "length"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, n_tlvs=9), "num_tlvs"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, n_tlvs=2), "tlv_type"),
    (hand_built([(1, points_payload(PTS[:1]))], n_obj=1, n_tlvs=2), "tlv_length"),
    (hand_built([(1, points_payload(PTS))], n_obj=3), "point_count"),
    (hand_built([(1, points_payload(PTS)), (7, SIDE[:4])], n_obj=2), "point_count"),
    (hand_built([(1, points_payload(PTS)), (12, b"\0" * 8)], n_obj=2), "tlv_type"),
    (hand_built([(1, points_payload(PTS)), (1, points_payload(PTS))], n_obj=2), "tlv_duplicate"),
    (hand_built([(4, b"\0" * 16), (8, b"\0" * 16)], n_obj=0), "tlv_duplicate"),
    (hand_built([(7, SIDE), (1, points_payload(PTS))], n_obj=2), "tlv_order"),
    (hand_built([(2, b"\0" * 32), (1, points_payload(PTS))], n_obj=2), "tlv_order"),
    (hand_built([(6, b"\0" * 20)], n_obj=0), "tlv_length"),
    (hand_built([(9, b"\0" * 24)], n_obj=0), "tlv_length"),
    (hand_built([(2, b"\0" * 3)], n_obj=0), "tlv_length"),
    (hand_built([(2, b"\0" * 8), (3, b"\0" * 10)], n_obj=0), "tlv_length"),
    (hand_built([(1, points_payload(PTS))], n_obj=2, pad=b"\xaa" * 48), "padding"),
])
def test_each_bad_frame_is_rejected_with_its_reason_and_the_next_frame_survives(bad, reason):
    decoder = FrameDecoder()
    frames = decoder.feed(bad + GOOD)
    assert [f.frame_number for f in frames] == [100]
    assert decoder.counters.rejected == {reason: 1}
    assert decoder.counters.bytes_skipped == len(bad)


def test_profile_sizes_are_checked_against_known_range_bins():
    data = encode_frame(Frame(1, range_profile=np.ones(16)))
    assert len(decode_frames(data, range_bins=16)) == 1
    decoder = FrameDecoder(range_bins=32)
    assert decoder.feed(data) == [] and decoder.counters.rejected == {"tlv_length": 1}


def test_resync_after_garbage_and_partial_magic():
    garbage = b"\x02\x01\x04\x03\x06" + bytes(range(200)) + MAGIC[:5]
    decoder = FrameDecoder()
    assert [f.frame_number for f in decoder.feed(garbage + GOOD + garbage + GOOD)] == [100, 100]
    assert decoder.counters.bytes_skipped == 2 * len(garbage) and decoder.counters.rejected == {}


def test_a_frame_cut_short_by_the_next_one_is_rejected_and_the_next_one_kept():
    first = encode_frame(Frame(1, points=np.ones((40, 4), np.float32)))
    second = encode_frame(Frame(2, points=np.ones((3, 4), np.float32)))
    decoder = FrameDecoder()
    frames = decoder.feed(first[:300] + second)
    assert [f.frame_number for f in frames] == [2]
    assert decoder.counters.rejected == {"magic_inside": 1} and decoder.counters.bytes_skipped == 300


def test_lost_padding_bytes_count_as_lost_bytes():
    first = encode_frame(Frame(1, points=np.ones((2, 4), np.float32)))
    second = encode_frame(Frame(2, points=np.ones((2, 4), np.float32)))
    frames = decode_frames(first[:-3] + second)
    assert [f.frame_number for f in frames] == [2]


def test_byte_by_byte_feeding_gives_the_same_frames_and_arrival_times():
    stream = b"junk" + GOOD + encode_frame(Frame(5, stats=np.ones(6)))
    decoder = FrameDecoder()
    got = []
    for i in range(len(stream)):
        for frame in decoder.feed(stream[i:i + 1], arrival_time=float(i)):
            got.append((frame.frame_number, frame.arrival_time))
    assert got == [(100, 4.0 + len(GOOD) - 1), (5, float(len(stream) - 1))]
    assert decoder.counters.bytes == len(stream) and decoder.counters.bytes_skipped == 4


def test_arrival_time_defaults_to_now():
    import time
    before = time.monotonic()
    (frame,) = FrameDecoder().feed(GOOD)
    assert before <= frame.arrival_time <= time.monotonic()


def test_counters_account_for_every_byte_and_finish_flushes_a_truncated_frame():
    decoder = FrameDecoder()
    decoder.feed(b"abc" + GOOD + GOOD[:50])
    c = decoder.counters
    assert c.frames == 1 and c.bytes == 3 + len(GOOD) + 50
    assert c.bytes == len(GOOD) + c.bytes_skipped + decoder.pending_bytes
    decoder.finish()
    assert c.rejected == {"truncated": 1} and decoder.pending_bytes == 0
    assert c.bytes_skipped == 53 and c.tlv_types == {1: 1, 7: 1}


def test_a_huge_claimed_length_does_not_stall_the_stream():
    liar = hand_built([(1, points_payload(PTS))], n_obj=2, total=512 * 1024)
    decoder = FrameDecoder()
    assert decoder.feed(liar) == []
    assert [f.frame_number for f in decoder.feed(GOOD)] == [100]
    assert decoder.counters.rejected == {"magic_inside": 1}


def test_frame_equality_compares_wire_content():
    a = Frame(1, points=np.array(PTS, np.float32))
    b = Frame(1, points=np.array(PTS, np.float64), arrival_time=5.0)
    assert a == b
    assert a != Frame(2, points=np.array(PTS, np.float32))
    assert a != Frame(1, points=np.array(PTS[:1], np.float32))


def test_a_frame_ending_like_the_start_of_a_magic_word_waits_for_the_next_bytes():
    ambiguous = encode_frame(Frame(1, points=np.ones((2, 4), np.float32)), padding=lambda n: b"\xaa" * (n - 2) + MAGIC[:2])
    decoder = FrameDecoder()
    assert decoder.feed(ambiguous, arrival_time=1.0) == []
    assert decoder.feed(b"\x04", arrival_time=1.5) == []          # still could be a magic word
    frames = decoder.feed(GOOD, arrival_time=2.0)
    assert [(f.frame_number, f.arrival_time) for f in frames] == [(1, 1.0), (100, 2.0)]


def test_idle_line_releases_a_held_frame_with_its_own_arrival_time():
    ambiguous = encode_frame(Frame(1, points=np.ones((2, 4), np.float32)), padding=lambda n: b"\xaa" * (n - 1) + b"\x02")
    decoder = FrameDecoder()
    assert decoder.feed(ambiguous, arrival_time=1.0) == [] and decoder.idle() != []
    assert decoder.idle() == []
    assert decoder.feed(ambiguous, arrival_time=3.0) == []
    (frame,) = decoder.finish()
    assert frame.arrival_time == 3.0 and decoder.counters.frames == 2 and decoder.counters.bytes_skipped == 0


def test_a_straddling_magic_word_rejects_the_frame_before_it():
    first = encode_frame(Frame(1, points=np.ones((2, 4), np.float32)))
    for lost in range(1, 8):
        decoder = FrameDecoder()
        damaged = first[:-lost]
        frames = decoder.feed(damaged + GOOD[:4]) + decoder.feed(GOOD[4:])
        assert [f.frame_number for f in frames] == [100], lost
        assert decoder.counters.rejected == {"magic_inside": 1}
