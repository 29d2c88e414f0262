"""Data port of an IWR6843 running TI's 3D People Counting lab (Industrial Toolbox 4.x): the second frame format.

Same magic word and baud as the out-of-box demo, but a 48-byte header: magic, then u32 version, totalPacketLen,
platform, frameNumber, subFrameNumber, chirpProcessingMargin, frameProcessingTimeInUsec, trackingProcessingTimeInUsec,
uartSendingTimeInUsec, and u16 numTLVs, u16 checksum (`~((s >> 16) + (s & 0xFFFF))` over the header's 24 u16 words,
computed with the checksum zero). TLV lengths *include* their 8-byte header, and there is no padding. TLVs:
6 point cloud (5 float units, then N x 8-byte compressed points), 7 target list (N x 112 bytes), 8 target index (one
byte per point of the previous frame; 253-255 = not associated), 11 presence (u32). The compressed point and the
target record are the 3D People Tracking demo's too (`hil.radar.tracking3d`).

The decoder follows the same rules as `hil.radar.frames.FrameDecoder` (it shares its stream machinery): resync on the
magic word, validate every frame, treat a magic word inside a claimed frame as lost bytes, never raise on bad bytes.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

import numpy as np

from hil.radar.frames import (
    MAGIC,
    MAX_PACKET_BYTES,
    PLATFORM,
    SDK_VERSION,
    Reject,
    StreamDecoder,
)

HEADER_BYTES = 48
TLV_HEADER_BYTES = 8


class PplTlvType(enum.IntEnum):
    POINT_CLOUD = 6
    TARGET_LIST = 7
    TARGET_INDEX = 8
    PRESENCE = 11


#: Compressed point: multiply by the frame's `point_units` to get elevation, azimuth [rad], doppler [m/s], range [m], snr.
POINT_DTYPE = np.dtype([("elevation", "i1"), ("azimuth", "i1"), ("doppler", "<i2"), ("range", "<u2"), ("snr", "<u2")])
UNITS_DTYPE = np.dtype("<f4")   # elevation, azimuth, doppler, range, snr units
TARGET_DTYPE = np.dtype([
    ("tid", "<u4"), ("pos", "<f4", (3,)), ("vel", "<f4", (3,)), ("acc", "<f4", (3,)), ("ec", "<f4", (16,)),
    ("g", "<f4"), ("confidence", "<f4"),
])
NOT_ASSOCIATED = (253, 254, 255)   # target index values of points no track claimed
assert POINT_DTYPE.itemsize == 8 and TARGET_DTYPE.itemsize == 112

_HEADER = struct.Struct("<8s9I2H")
_TLV = struct.Struct("<2I")
_UNITS_BYTES = 5 * UNITS_DTYPE.itemsize


@dataclass(eq=False)
class PeopleCountingFrame:
    """One 3D People Counting frame; arrays are None when their TLV is absent."""

    frame_number: int
    subframe_number: int = 0
    version: int = SDK_VERSION
    platform: int = PLATFORM
    chirp_processing_margin: int = 0
    frame_processing_time_us: int = 0
    tracking_processing_time_us: int = 0
    uart_sending_time_us: int = 0
    point_units: np.ndarray | None = None   # (5,) float32: elevation, azimuth, doppler, range, snr
    points: np.ndarray | None = None        # (N,) POINT_DTYPE, in units of `point_units`
    targets: np.ndarray | None = None       # (M,) TARGET_DTYPE
    target_index: np.ndarray | None = None  # (K,) uint8, per point of the previous frame
    presence: int | None = None
    arrival_time: float | None = None       # monotonic time of the frame's last byte (set by the decoder)

    def spherical(self) -> np.ndarray:
        """(N, 5) float32 range [m], azimuth [rad], elevation [rad], doppler [m/s], snr."""
        return spherical_points(self.points, self.point_units)

    def cartesian(self) -> np.ndarray:
        """(N, 4) float32 x, y, z [m], v [m/s] in the module frame (y along boresight, as the lab's GUI does)."""
        return cartesian_points(self.spherical())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PeopleCountingFrame):
            return NotImplemented
        return encode_people_counting(self) == encode_people_counting(other)


def spherical_points(points: np.ndarray | None, units: np.ndarray | None) -> np.ndarray:
    """(N, 5) float32 range [m], azimuth [rad], elevation [rad], doppler [m/s], snr of compressed points (POINT_DTYPE)
    times their units (elevation, azimuth, doppler, range, snr); empty without either."""
    if points is None or units is None:
        return np.zeros((0, 5), np.float32)
    u, p = units, points
    return np.stack([p["range"] * u[3], p["azimuth"] * u[1], p["elevation"] * u[0], p["doppler"] * u[2],
                     p["snr"] * u[4]], axis=1).astype(np.float32)


def cartesian_points(spherical: np.ndarray) -> np.ndarray:
    """(N, 4) float32 x, y, z [m], v [m/s] of `spherical_points` in the module frame (y along boresight)."""
    r, az, el, v, _ = spherical.T
    return np.stack([r * np.cos(el) * np.sin(az), r * np.cos(el) * np.cos(az), r * np.sin(el), v],
                    axis=1).astype(np.float32)


def header_checksum(header: bytes) -> int:
    """The checksum of a 48-byte header whose checksum field is zero."""
    s = sum(struct.unpack("<24H", header))
    return ~((s >> 16) + (s & 0xFFFF)) & 0xFFFF


def _tlvs(frame: PeopleCountingFrame) -> list[tuple[int, bytes]]:
    out: list[tuple[int, bytes]] = []
    if frame.points is not None:
        units = np.zeros(5, UNITS_DTYPE) if frame.point_units is None else np.asarray(frame.point_units, UNITS_DTYPE)
        if units.shape != (5,):
            raise ValueError("point_units must be 5 floats: elevation, azimuth, doppler, range, snr")
        out.append((PplTlvType.POINT_CLOUD, units.tobytes() + np.asarray(frame.points, POINT_DTYPE).tobytes()))
    if frame.targets is not None:
        out.append((PplTlvType.TARGET_LIST, np.asarray(frame.targets, TARGET_DTYPE).tobytes()))
    if frame.target_index is not None:
        out.append((PplTlvType.TARGET_INDEX, np.asarray(frame.target_index, np.uint8).tobytes()))
    if frame.presence is not None:
        out.append((PplTlvType.PRESENCE, struct.pack("<I", frame.presence)))
    return out


def encode_people_counting(frame: PeopleCountingFrame) -> bytes:
    """The bytes the People Counting firmware sends for `frame` (header with length, numTLVs and checksum)."""
    body = b"".join(_TLV.pack(t, TLV_HEADER_BYTES + len(p)) + p for t, p in _tlvs(frame))
    fields = (frame.version, HEADER_BYTES + len(body), frame.platform, frame.frame_number, frame.subframe_number,
              frame.chirp_processing_margin, frame.frame_processing_time_us, frame.tracking_processing_time_us,
              frame.uart_sending_time_us)
    n_tlvs = len(_tlvs(frame))
    checksum = header_checksum(_HEADER.pack(MAGIC, *fields, n_tlvs, 0))
    return _HEADER.pack(MAGIC, *fields, n_tlvs, checksum) + body


class PeopleCountingDecoder(StreamDecoder[PeopleCountingFrame]):
    """Streaming decoder of 3D People Counting frames; same interface and counters as `FrameDecoder`."""

    header_bytes = HEADER_BYTES

    def _check_header(self, buf: bytearray, start: int) -> tuple | Reject:
        header = _HEADER.unpack_from(buf, start)
        total, platform, n_tlvs, checksum = header[2], header[3], header[10], header[11]
        zeroed = bytes(buf[start:start + HEADER_BYTES - 2]) + b"\0\0"
        if header_checksum(zeroed) != checksum:
            return Reject.CHECKSUM
        if platform >> 16 != 0xA:
            return Reject.PLATFORM
        if not HEADER_BYTES <= total <= MAX_PACKET_BYTES:
            return Reject.LENGTH
        if n_tlvs > len(PplTlvType) or HEADER_BYTES + n_tlvs * TLV_HEADER_BYTES > total:
            return Reject.NUM_TLVS
        return header

    def _build(self, buf: bytearray, start: int, header: tuple) -> PeopleCountingFrame | Reject:
        _, version, total, platform, number, subframe, margin, proc_us, track_us, uart_us, n_tlvs, _ = header
        end = start + total
        off = start + HEADER_BYTES
        spans: list[tuple[int, int, int]] = []
        for _ in range(n_tlvs):
            if off + TLV_HEADER_BYTES > end:
                return Reject.TLV_LENGTH
            t, length = _TLV.unpack_from(buf, off)
            if t not in PplTlvType._value2member_map_:
                return Reject.TLV_TYPE
            if any(t == s[0] for s in spans):
                return Reject.TLV_DUPLICATE
            payload = length - TLV_HEADER_BYTES
            if length < TLV_HEADER_BYTES or length > end - off or not _size_ok(t, payload):
                return Reject.TLV_LENGTH
            spans.append((t, off + TLV_HEADER_BYTES - start, payload))
            off += length
        if off != end:
            return Reject.LENGTH   # this format has no padding: the TLVs fill the frame exactly
        raw = buf[start:end]
        frame = PeopleCountingFrame(number, subframe, version, platform, margin, proc_us, track_us, uart_us)
        self._count_tlvs(sum(1 << t for t, _, _ in spans))
        for t, o, n in spans:
            if t == PplTlvType.POINT_CLOUD:
                frame.point_units = np.frombuffer(raw, UNITS_DTYPE, 5, o)
                frame.points = np.frombuffer(raw, POINT_DTYPE, (n - _UNITS_BYTES) // 8, o + _UNITS_BYTES)
            elif t == PplTlvType.TARGET_LIST:
                frame.targets = np.frombuffer(raw, TARGET_DTYPE, n // TARGET_DTYPE.itemsize, o)
            elif t == PplTlvType.TARGET_INDEX:
                frame.target_index = np.frombuffer(raw, np.uint8, n, o)
            else:
                frame.presence = struct.unpack_from("<I", raw, o)[0]
        return frame


def _size_ok(t: int, payload: int) -> bool:
    if t == PplTlvType.POINT_CLOUD:
        return payload >= _UNITS_BYTES and (payload - _UNITS_BYTES) % POINT_DTYPE.itemsize == 0
    if t == PplTlvType.TARGET_LIST:
        return payload % TARGET_DTYPE.itemsize == 0
    if t == PplTlvType.PRESENCE:
        return payload == 4
    return True
