"""Data port of an IWR6843 running TI's 3D People Tracking demo (Radar Toolbox): the third frame format.

The frame header is the SDK 3.5 out-of-box demo's (40 bytes: magic, then eight u32: version, totalPacketLen,
platform, frameNumber, timeCpuCycles, numDetectedObj (= points), numTLVs, subFrameNumber) and, as there, a TLV's
length counts its payload only. The TLVs are the tracker's:

    1020 compressed point cloud  5 x f32 units (elevation, azimuth, Doppler, range, SNR), then per point i8 elevation,
                                 i8 azimuth, i16 Doppler, u16 range, u16 SNR (`pplcount.POINT_DTYPE`); each value
                                 times its unit, angles in rad, SNR a linear ratio
    1010 target list             112 bytes per track (`pplcount.TARGET_DTYPE`: tid u32, pos, vel, acc 3 x f32 each,
                                 ec[16] f32 error covariance, g f32, confidence f32)
    1011 target index            one u8 per point (253-255: no track, ⚠ as in the People Counting lab)
    1012 target height           12 bytes per track: tid u32, maxZ f32, minZ f32
    1021 presence                u32

⚠ Best reading, not confirmed on a real stream (kept here and nowhere else): the firmware's TLV order (the encoder
writes `TLV_ORDER`; the decoder accepts any order), whether frames are padded to 32 bytes as the SDK 3.5 demo's are
(the encoder pads, the decoder takes padded and unpadded frames), and which frame's points 1011 indexes (its length is
not checked against numDetectedObj).

`encode_tracking3d` writes a frame; `Tracking3dDecoder` decodes a stream with the rules and counters of
`hil.radar.frames.FrameDecoder` (it shares the stream machinery). This module knows the byte format only.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hil.radar.frames import (
    HEADER_BYTES,
    MAGIC,
    MAX_PACKET_BYTES,
    MAX_SUBFRAMES,
    PLATFORM,
    SDK_VERSION,
    TLV_HEADER_BYTES,
    Reject,
    StreamDecoder,
    padding_bytes,
    stack_garbage,
)
from hil.radar.pplcount import POINT_DTYPE, TARGET_DTYPE, UNITS_DTYPE, cartesian_points, spherical_points


class TrackingTlvType(enum.IntEnum):
    TARGET_LIST = 1010
    TARGET_INDEX = 1011
    TARGET_HEIGHT = 1012
    POINT_CLOUD = 1020
    PRESENCE = 1021


#: ⚠ The order the encoder writes its TLVs in (the firmware's is not confirmed; the decoder takes any).
TLV_ORDER = (1020, 1010, 1011, 1012, 1021)
HEIGHT_DTYPE = np.dtype([("tid", "<u4"), ("max_z", "<f4"), ("min_z", "<f4")])
assert HEIGHT_DTYPE.itemsize == 12

_HEADER = struct.Struct("<8s8I")
_TLV = struct.Struct("<2I")
_UNITS_BYTES = 5 * UNITS_DTYPE.itemsize


@dataclass(eq=False)
class Tracking3dFrame:
    """One 3D People Tracking frame; arrays are None when their TLV is absent. Equality compares the wire bytes."""

    frame_number: int
    subframe_number: int = 0
    time_cpu_cycles: int = 0
    version: int = SDK_VERSION
    platform: int = PLATFORM
    point_units: np.ndarray | None = None   # (5,) float32: elevation, azimuth, doppler, range, snr
    points: np.ndarray | None = None        # (N,) POINT_DTYPE, in units of `point_units`
    targets: np.ndarray | None = None       # (M,) TARGET_DTYPE
    target_index: np.ndarray | None = None  # (K,) uint8
    heights: np.ndarray | None = None       # (M,) HEIGHT_DTYPE
    presence: int | None = None
    num_detected_obj: int | None = None     # header numDetectedObj; None: the number of points (0 without)
    arrival_time: float | None = None       # monotonic time of the frame's last byte (set by the decoder)

    @property
    def detected_objects(self) -> int:
        """numDetectedObj as the header carries it."""
        if self.num_detected_obj is not None:
            return self.num_detected_obj
        return 0 if self.points is None else len(self.points)

    def spherical(self) -> np.ndarray:
        """(N, 5) float32 range [m], azimuth [rad], elevation [rad], doppler [m/s], snr (linear)."""
        return spherical_points(self.points, self.point_units)

    def cartesian(self) -> np.ndarray:
        """(N, 4) float32 x, y, z [m], v [m/s] in the module frame (y along boresight)."""
        return cartesian_points(self.spherical())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Tracking3dFrame):
            return NotImplemented
        return encode_tracking3d(self) == encode_tracking3d(other)


def _tlvs(frame: Tracking3dFrame) -> list[tuple[int, bytes]]:
    out: dict[int, bytes] = {}
    if frame.points is not None:
        units = np.zeros(5, UNITS_DTYPE) if frame.point_units is None else np.asarray(frame.point_units, UNITS_DTYPE)
        if units.shape != (5,):
            raise ValueError("point_units must be 5 floats: elevation, azimuth, doppler, range, snr")
        out[TrackingTlvType.POINT_CLOUD] = units.tobytes() + np.asarray(frame.points, POINT_DTYPE).tobytes()
    if frame.targets is not None:
        out[TrackingTlvType.TARGET_LIST] = np.asarray(frame.targets, TARGET_DTYPE).tobytes()
    if frame.target_index is not None:
        out[TrackingTlvType.TARGET_INDEX] = np.asarray(frame.target_index, np.uint8).tobytes()
    if frame.heights is not None:
        out[TrackingTlvType.TARGET_HEIGHT] = np.asarray(frame.heights, HEIGHT_DTYPE).tobytes()
    if frame.presence is not None:
        out[TrackingTlvType.PRESENCE] = struct.pack("<I", frame.presence)
    return [(t, out[t]) for t in TLV_ORDER if t in out]


def encode_tracking3d(frame: Tracking3dFrame, *, padding: Callable[[int], bytes] | None = None) -> bytes:
    """The bytes the demo sends for `frame`: the header with totalPacketLen, numDetectedObj and numTLVs filled in,
    the TLVs in `TLV_ORDER`, and `padding(n)` bytes up to a multiple of 32 (default: `frames.stack_garbage`)."""
    tlvs = _tlvs(frame)
    body = b"".join(_TLV.pack(t, len(p)) + p for t, p in tlvs)
    used = HEADER_BYTES + len(body)
    pad_n = padding_bytes(used)
    pad = (padding or stack_garbage)(pad_n) if pad_n else b""
    if len(pad) != pad_n:
        raise ValueError(f"padding({pad_n}) returned {len(pad)} bytes")
    header = _HEADER.pack(MAGIC, frame.version, used + pad_n, frame.platform, frame.frame_number,
                          frame.time_cpu_cycles, frame.detected_objects, len(tlvs), frame.subframe_number)
    return header + body + pad


class Tracking3dDecoder(StreamDecoder[Tracking3dFrame]):
    """Streaming decoder of 3D People Tracking frames; same interface and counters as `FrameDecoder`."""

    header_bytes = HEADER_BYTES

    def _check_header(self, buf: bytearray, start: int) -> tuple | Reject:
        header = _HEADER.unpack_from(buf, start)
        _, version, total, platform, _, _, _, n_tlvs, subframe = header
        if version >> 24 != 3:
            return Reject.VERSION
        if platform >> 16 != 0xA:
            return Reject.PLATFORM
        if subframe >= MAX_SUBFRAMES:
            return Reject.SUBFRAME
        if not HEADER_BYTES <= total <= MAX_PACKET_BYTES:
            return Reject.LENGTH
        if n_tlvs > len(TLV_ORDER) or HEADER_BYTES + n_tlvs * TLV_HEADER_BYTES > total:
            return Reject.NUM_TLVS
        return header

    def _build(self, buf: bytearray, start: int, header: tuple) -> Tracking3dFrame | Reject:
        _, version, total, platform, number, cycles, n_obj, n_tlvs, subframe = header
        raw = buf[start:start + total]   # the one copy: every array of the frame is a view into it
        spans: dict[int, tuple[int, int]] = {}
        off = HEADER_BYTES
        for _ in range(n_tlvs):
            if off + TLV_HEADER_BYTES > total:
                return Reject.TLV_LENGTH
            t, length = _TLV.unpack_from(raw, off)
            off += TLV_HEADER_BYTES
            if t not in TrackingTlvType._value2member_map_:
                return Reject.TLV_TYPE
            if t in spans:
                return Reject.TLV_DUPLICATE
            if length > total - off or not _size_ok(t, length):
                return Reject.TLV_LENGTH
            if t == TrackingTlvType.POINT_CLOUD and (length - _UNITS_BYTES) // POINT_DTYPE.itemsize != n_obj:
                return Reject.POINT_COUNT
            spans[t] = (off, length)
            off += length
        if total - off not in (0, padding_bytes(off)):
            return Reject.PADDING   # ⚠ unpadded, or padded to 32 as the SDK 3.5 demo pads
        frame = Tracking3dFrame(number, subframe, cycles, version, platform, num_detected_obj=n_obj)
        self._count_tlvs(sum(1 << t for t in spans))
        for t, (o, n) in spans.items():
            if t == TrackingTlvType.POINT_CLOUD:
                frame.point_units = np.frombuffer(raw, UNITS_DTYPE, 5, o)
                frame.points = np.frombuffer(raw, POINT_DTYPE, n_obj, o + _UNITS_BYTES)
            elif t == TrackingTlvType.TARGET_LIST:
                frame.targets = np.frombuffer(raw, TARGET_DTYPE, n // TARGET_DTYPE.itemsize, o)
            elif t == TrackingTlvType.TARGET_INDEX:
                frame.target_index = np.frombuffer(raw, np.uint8, n, o)
            elif t == TrackingTlvType.TARGET_HEIGHT:
                frame.heights = np.frombuffer(raw, HEIGHT_DTYPE, n // HEIGHT_DTYPE.itemsize, o)
            else:
                frame.presence = struct.unpack_from("<I", raw, o)[0]
        return frame


def _size_ok(t: int, payload: int) -> bool:
    if t == TrackingTlvType.POINT_CLOUD:
        return payload >= _UNITS_BYTES and (payload - _UNITS_BYTES) % POINT_DTYPE.itemsize == 0
    if t == TrackingTlvType.TARGET_LIST:
        return payload % TARGET_DTYPE.itemsize == 0
    if t == TrackingTlvType.TARGET_HEIGHT:
        return payload % HEIGHT_DTYPE.itemsize == 0
    if t == TrackingTlvType.PRESENCE:
        return payload == 4
    return True
