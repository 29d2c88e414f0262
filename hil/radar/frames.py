"""Data port of an IWR6843 running the mmWave SDK 3.x out-of-box demo: the frame format, an encoder and a decoder.

A frame is a 40-byte header (magic `02 01 04 03 06 05 08 07`, then eight little-endian u32: version, totalPacketLen,
platform, frameNumber, timeCpuCycles, numDetectedObj, numTLVs, subFrameNumber), TLVs whose length counts the payload
only, and padding to a multiple of 32 bytes taken from an uninitialised stack (garbage, not zeros; none when the frame
is already aligned). The TLVs come in the firmware's order: 1 points, 7 side info, 2 range profile, 3 noise profile,
4 or 8 azimuth heatmap, 5 range-Doppler heatmap, 6 stats, 9 temperature.

`encode_frame` builds the bytes the firmware sends; `FrameDecoder` is a streaming decoder that takes whatever bytes
the port gave and returns the frames they complete. The decoder never raises on bad bytes and never delivers an
inconsistent frame: it resynchronises on the magic word, validates every frame, treats a magic word inside a claimed
frame as lost bytes (and resynchronises there, so the frame that follows damage is not lost), and counts what it
rejected and why. This module knows the byte format and nothing about ports, threads or emulators.
"""

from __future__ import annotations

import abc
import enum
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

import numpy as np

MAGIC = bytes.fromhex("0201040306050807")
HEADER_BYTES = 40
TLV_HEADER_BYTES = 8
PADDING_ALIGN_BYTES = 32
SDK_VERSION = 0x03050004
PLATFORM = 0xA6843
#: Larger than any frame the demo can build (its whole L3 memory is 768 KB); a bigger claim is a corrupted header.
MAX_PACKET_BYTES = 1 << 20
MAX_SUBFRAMES = 4


class TlvType(enum.IntEnum):
    POINTS = 1
    RANGE_PROFILE = 2
    NOISE_PROFILE = 3
    AZIMUTH_STATIC_HEATMAP = 4
    RANGE_DOPPLER_HEATMAP = 5
    STATS = 6
    SIDE_INFO = 7
    AZIMUTH_ELEVATION_STATIC_HEATMAP = 8
    TEMPERATURE = 9


#: The order in which the firmware writes its TLVs.
TLV_ORDER = (1, 7, 2, 3, 4, 8, 5, 6, 9)

POINT_DTYPE = np.dtype("<f4")            # x, y, z [m], v [m/s]: 4 per point
SIDE_INFO_DTYPE = np.dtype("<i2")        # snr, noise [0.1 dB]: 2 per point
PROFILE_DTYPE = np.dtype("<u2")          # Q9 log2 magnitude per range bin
HEATMAP_DTYPE = np.dtype("<i2")          # cmplx16 {imag, real}
RANGE_DOPPLER_DTYPE = np.dtype("<u2")
STATS_DTYPE = np.dtype("<u4")
STATS_FIELDS = ("inter_frame_proc_time_us", "transmit_output_time_us", "inter_frame_margin_us",
                "inter_chirp_margin_us", "active_frame_cpu_load", "inter_frame_cpu_load")
#: TLV 9: tempReportValid (0 = valid) and rlRfTempData_t (time, Rx0-3, Tx0-2, PM, Dig0-1 in degC).
TEMPERATURE_DTYPE = np.dtype([
    ("report_valid", "<i4"), ("time_ms", "<u4"), ("rx_degc", "<i2", (4,)), ("tx_degc", "<i2", (3,)),
    ("pm_degc", "<i2"), ("dig_degc", "<i2", (2,)),
])
assert TEMPERATURE_DTYPE.itemsize == 28

_HEADER = struct.Struct("<8s8I")
_TLV = struct.Struct("<2I")
_FRAME_FIELDS = ("version", "platform", "frame_number", "time_cpu_cycles", "subframe_number")


def temperature_array(time_ms: int = 0, degc: tuple[int, ...] = (40,) * 10, *, report_valid: int = 0) -> np.ndarray:
    """A TLV 9 record (0-d array of `TEMPERATURE_DTYPE`): `degc` is Rx0-3, Tx0-2, PM, Dig0, Dig1."""
    if len(degc) != 10:
        raise ValueError(f"temperature needs 10 sensor values (Rx0-3, Tx0-2, PM, Dig0-1), got {len(degc)}")
    rec = np.zeros((), TEMPERATURE_DTYPE)
    rec["report_valid"], rec["time_ms"] = report_valid, time_ms
    rec["rx_degc"], rec["tx_degc"], rec["pm_degc"], rec["dig_degc"] = degc[0:4], degc[4:7], degc[7], degc[8:10]
    return rec


@dataclass(eq=False, slots=True)
class Frame:
    """One data-port frame. Arrays are None when their TLV is absent; equality compares the bytes on the wire."""

    frame_number: int
    subframe_number: int = 0
    time_cpu_cycles: int = 0
    version: int = SDK_VERSION
    platform: int = PLATFORM
    points: np.ndarray | None = None            # (N, 4) float32 x, y, z [m], v [m/s]; (0, 4): the empty TLV 1
    side_info: np.ndarray | None = None         # (N, 2) int16 snr, noise [0.1 dB]
    range_profile: np.ndarray | None = None     # (Nr,) uint16 Q9 log2 magnitude
    noise_profile: np.ndarray | None = None     # (Nr,) uint16
    azimuth_heatmap: np.ndarray | None = None   # int16 pairs {imag, real}: flat, or (Nr, Nva, 2) when Nr is known
    azimuth_heatmap_type: int = 8               # TLV 8 (AOP build, all virtual antennas) or 4 (68xx, azimuth only)
    range_doppler_heatmap: np.ndarray | None = None  # uint16, range-major: flat, or (Nr, Nd) when both are known
    stats: np.ndarray | None = None             # (6,) uint32, see STATS_FIELDS
    temperature: np.ndarray | None = None       # 0-d TEMPERATURE_DTYPE record (see `temperature_array`)
    num_detected_obj: int | None = None         # header numDetectedObj; None: the number of points (0 without)
    arrival_time: float | None = None           # monotonic time of the frame's last byte (set by the decoder)

    @property
    def detected_objects(self) -> int:
        """numDetectedObj as the header carries it."""
        if self.num_detected_obj is not None:
            return self.num_detected_obj
        for arr in (self.points, self.side_info):
            if arr is not None:
                return len(arr)
        return 0

    def tlv_types(self) -> list[int]:
        """The TLV types this frame carries, in wire order."""
        return [t for t, _ in _payloads(self)]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Frame):
            return NotImplemented
        mine = [getattr(self, n) for n in _FRAME_FIELDS] + [self.detected_objects]
        theirs = [getattr(other, n) for n in _FRAME_FIELDS] + [other.detected_objects]
        return mine == theirs and _payloads(self) == _payloads(other)


def _wire(arr: np.ndarray, dtype: np.dtype, what: str, *, allow_empty: bool = False) -> bytes:
    """Bytes of `arr` as `dtype`; integer values that do not fit are refused rather than wrapped."""
    a = np.asarray(arr)
    if a.size == 0 and not allow_empty:
        raise ValueError(f"{what}: the firmware never sends an empty one (leave it None)")
    if a.dtype == dtype:
        return a.tobytes()
    out = a.astype(dtype)
    if dtype.kind in "iu" and not np.array_equal(out, a):
        raise ValueError(f"{what}: values do not fit {dtype}")
    return out.tobytes()


def _payloads(frame: Frame) -> list[tuple[int, bytes]]:
    """(type, payload) of every TLV of `frame`, in the firmware's order."""
    n = frame.detected_objects
    out: list[tuple[int, bytes]] = []
    if frame.points is not None:
        pts = np.asarray(frame.points)
        if pts.ndim != 2 or pts.shape[1] != 4 or len(pts) != n:
            raise ValueError(f"points must be ({n}, 4) x, y, z, v; got shape {pts.shape}")
        out.append((TlvType.POINTS, _wire(pts, POINT_DTYPE, "points", allow_empty=True)))
    if frame.side_info is not None:
        side = np.asarray(frame.side_info)
        if side.ndim != 2 or side.shape[1] != 2 or len(side) != n:
            raise ValueError(f"side_info must be ({n}, 2) snr, noise; got shape {side.shape}")
        out.append((TlvType.SIDE_INFO, _wire(side, SIDE_INFO_DTYPE, "side_info", allow_empty=True)))
    if frame.range_profile is not None:
        out.append((TlvType.RANGE_PROFILE, _wire(frame.range_profile, PROFILE_DTYPE, "range_profile")))
    if frame.noise_profile is not None:
        out.append((TlvType.NOISE_PROFILE, _wire(frame.noise_profile, PROFILE_DTYPE, "noise_profile")))
    if frame.azimuth_heatmap is not None:
        if frame.azimuth_heatmap_type not in (4, 8):
            raise ValueError(f"azimuth_heatmap_type must be 4 or 8, got {frame.azimuth_heatmap_type}")
        data = _wire(frame.azimuth_heatmap, HEATMAP_DTYPE, "azimuth_heatmap")
        if len(data) % 4:
            raise ValueError("azimuth_heatmap must hold {imag, real} pairs")
        out.append((frame.azimuth_heatmap_type, data))
    if frame.range_doppler_heatmap is not None:
        out.append((TlvType.RANGE_DOPPLER_HEATMAP,
                    _wire(frame.range_doppler_heatmap, RANGE_DOPPLER_DTYPE, "range_doppler_heatmap")))
    if frame.stats is not None:
        data = _wire(frame.stats, STATS_DTYPE, "stats")
        if len(data) != 24:
            raise ValueError(f"stats must be 6 uint32, got {len(data)} bytes")
        out.append((TlvType.STATS, data))
    if frame.temperature is not None:
        temp = np.asarray(frame.temperature)
        if temp.dtype != TEMPERATURE_DTYPE or temp.size != 1:
            raise ValueError("temperature must be one TEMPERATURE_DTYPE record (see temperature_array)")
        out.append((TlvType.TEMPERATURE, temp.tobytes()))
    return out


#: Non-zero bytes such as an uninitialised stack holds (return addresses, fill patterns). None of them is a byte of
#: the magic word, so a padded frame never ends in what could be the start of one (the decoder would hold it).
_STACK_GARBAGE = bytes.fromhex("3c9a7f0be4f1ffff5a5a5a5aa5ee9c47a0e2110cffffffff7f2d100e5d3b7a0d")


def stack_garbage(n: int) -> bytes:
    """The default padding: `n` bytes of non-zero garbage (n < 32)."""
    return _STACK_GARBAGE[:n]


def padding_bytes(packet_bytes: int) -> int:
    """How many padding bytes the firmware appends to a packet of `packet_bytes` (0 when aligned)."""
    return -packet_bytes % PADDING_ALIGN_BYTES


def encode_frame(frame: Frame, *, padding: Callable[[int], bytes] | None = None) -> bytes:
    """The bytes the firmware sends for `frame`: header with totalPacketLen, numDetectedObj and numTLVs filled in,
    the TLVs in the firmware's order, and `padding(n)` bytes up to a multiple of 32 (default: `stack_garbage`)."""
    tlvs = _payloads(frame)
    body = b"".join(_TLV.pack(t, len(p)) + p for t, p in tlvs)
    used = HEADER_BYTES + len(body)
    pad_n = padding_bytes(used)
    pad = (padding or stack_garbage)(pad_n) if pad_n else b""
    if len(pad) != pad_n:
        raise ValueError(f"padding({pad_n}) returned {len(pad)} bytes")
    header = _HEADER.pack(MAGIC, frame.version, used + pad_n, frame.platform, frame.frame_number,
                          frame.time_cpu_cycles, frame.detected_objects, len(tlvs), frame.subframe_number)
    return header + body + pad


class Reject(enum.StrEnum):
    """Why a decoder refused a candidate frame (the key in `DecoderCounters.rejected`)."""

    VERSION = "version"              # not an SDK 3.x version word
    PLATFORM = "platform"            # not an xWR platform id (0xA....)
    SUBFRAME = "subframe"            # subFrameNumber >= 4
    CHECKSUM = "checksum"            # header checksum wrong (People Counting format)
    LENGTH = "length"                # totalPacketLen out of bounds or not what the format allows
    NUM_TLVS = "num_tlvs"            # more TLVs than types, or more than fit
    MAGIC_INSIDE = "magic_inside"    # a magic word inside the claimed frame: bytes were lost
    TLV_TYPE = "tlv_type"            # unknown TLV type
    TLV_DUPLICATE = "tlv_duplicate"  # a TLV type twice (or both azimuth heatmaps)
    TLV_ORDER = "tlv_order"          # TLVs not in the order the firmware writes them
    TLV_LENGTH = "tlv_length"        # a TLV overruns the frame or has a size its type cannot have
    POINT_COUNT = "point_count"      # points or side info disagree with numDetectedObj
    PADDING = "padding"              # what follows the TLVs is not the firmware's padding (< 32 bytes, to align)
    TRUNCATED = "truncated"          # the stream ended inside a frame


@dataclass
class DecoderCounters:
    """What a decoder saw: every byte fed is in an accepted frame, skipped, or still pending."""

    frames: int = 0
    bytes: int = 0
    bytes_skipped: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    rejected_total: int = 0
    tlv_masks: dict[int, int] = field(default_factory=dict, repr=False)   # bit set of a frame's TLV types -> frames

    @property
    def tlv_types(self) -> dict[int, int]:
        """TLV type -> accepted frames carrying it."""
        out: dict[int, int] = {}
        for mask, n in list(self.tlv_masks.items()):
            t = 0
            while mask >> t:
                if mask >> t & 1:
                    out[t] = out.get(t, 0) + n
                t += 1
        return dict(sorted(out.items()))

    def as_dict(self) -> dict[str, object]:
        return {"frames": self.frames, "bytes": self.bytes, "bytes_skipped": self.bytes_skipped,
                "rejected": dict(self.rejected), "rejected_total": self.rejected_total, "tlv_types": self.tlv_types}


class _Stamped(Protocol):
    """A decoded frame: the decoder stamps it with the arrival time of its last byte."""

    arrival_time: float | None


F = TypeVar("F", bound=_Stamped)
_MAGIC_TAIL = len(MAGIC) - 1


class StreamDecoder(abc.ABC, Generic[F]):
    """The streaming machinery both data formats share: find the magic word, check the header, wait for the claimed
    length while watching for a magic word inside it (lost bytes: resynchronise there), then build or reject.

    A format supplies `header_bytes`, `_check_header` and `_build`. Every byte fed ends up in an accepted frame, in
    `counters.bytes_skipped`, or in `pending_bytes`.
    """

    header_bytes: int = HEADER_BYTES

    def __init__(self, *, name: str = "data") -> None:
        self.name = name
        self.counters = DecoderCounters()
        self._buf = bytearray()
        self._scan_resume = 0   # where the search for a magic word inside the pending frame at offset 0 resumes
        self._held_time: float | None = None   # arrival of the last byte of a complete frame held at offset 0
        self._pending: tuple | None = None     # header of the frame at offset 0 that is still arriving or held

    @property
    def holding(self) -> bool:
        """A complete frame is held only for its ambiguous tail: silence on the line (`idle`) releases it."""
        return self._held_time is not None

    @property
    def pending_bytes(self) -> int:
        """Bytes held back: a frame still arriving, or a tail that may start a magic word."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview, arrival_time: float | None = None) -> list[F]:
        """Take the next bytes of the stream; `arrival_time` (default: now, monotonic) is when the last one came.
        Returns the frames these bytes complete, each stamped with the arrival time of its last byte. Never raises
        on bad bytes.

        A complete frame whose last bytes could be the start of a magic word (a frame that lost bytes, with the
        next frame's magic straddling its claimed end) is held until the following bytes decide, or until `idle`."""
        if arrival_time is None:
            arrival_time = time.monotonic()
        self._buf += data
        self.counters.bytes += len(data)
        return self._run(arrival_time, line_idle=False)

    def idle(self) -> list[F]:
        """The line went quiet (a read timed out): deliver a frame held only for its ambiguous tail. A UART sends a
        frame's bytes back to back, so silence after its end means nothing of the next frame lies inside it."""
        if self._held_time is None:
            return []
        return self._run(self._held_time, line_idle=True)

    def finish(self) -> list[F]:
        """End of stream: deliver a held frame, then count what is left as skipped (a frame cut short counts as a
        rejected `truncated` one)."""
        frames = self.idle()
        if self._buf.startswith(MAGIC):
            self._reject(Reject.TRUNCATED)
        self.counters.bytes_skipped += len(self._buf)
        self._buf.clear()
        self._scan_resume = 0
        self._pending = None
        return frames

    def _run(self, arrival_time: float, line_idle: bool) -> list[F]:
        buf = self._buf
        size = len(buf)
        find = buf.find
        frames: list[F] = []
        pos = 0            # bytes before pos are accounted for (accepted or skipped)
        search = 0
        skipped = 0
        resume, self._scan_resume = self._scan_resume, 0
        held_time, self._held_time = self._held_time, None
        pending, self._pending = self._pending, None
        while True:
            start = find(MAGIC, search)
            if start < 0:
                keep = max(search, size - _MAGIC_TAIL)
                skipped += keep - pos
                pos = keep
                break
            skipped += start - pos
            pos = start
            if start == 0 and pending is not None:
                header = pending   # the frame still arriving when the last bytes came: its header passed
            else:
                if size - start < self.header_bytes:
                    break
                checked = self._check_header(buf, start)
                if isinstance(checked, Reject):
                    self._reject(checked)
                    search = start + 8   # the magic word has no self-overlap: no frame starts inside it
                    continue
                header = checked
            end = start + header[2]      # totalPacketLen: the third field of both formats' headers
            # a magic word that starts inside the claimed frame, even one running past its end, means lost bytes
            inner = find(MAGIC, resume if start == 0 and resume > 8 else start + 8, min(end + _MAGIC_TAIL, size))
            if 0 <= inner < end:
                self._reject(Reject.MAGIC_INSIDE)
                search = inner
                continue
            if end > size or (not line_idle and size - end < _MAGIC_TAIL and _may_start_magic(buf, end)):
                self._scan_resume = max(start + 8, size - _MAGIC_TAIL)
                self._pending = header
                if end <= size:   # complete, held for its tail: remember when its last byte came
                    self._held_time = held_time if start == 0 and held_time is not None else arrival_time
                break
            frame = self._build(buf, start, header)
            if isinstance(frame, Reject):
                self._reject(frame)
                search = start + 8
                continue
            frame.arrival_time = held_time if start == 0 and held_time is not None else arrival_time
            frames.append(frame)
            pos = search = end
        counters = self.counters
        counters.bytes_skipped += skipped
        counters.frames += len(frames)
        if pos:
            del buf[:pos]
            if self._scan_resume:
                self._scan_resume -= pos
        return frames

    def _reject(self, reason: Reject) -> None:
        counters = self.counters
        counters.rejected[reason.value] = counters.rejected.get(reason.value, 0) + 1
        counters.rejected_total += 1

    def _count_tlvs(self, mask: int) -> None:
        masks = self.counters.tlv_masks
        masks[mask] = masks.get(mask, 0) + 1

    @abc.abstractmethod
    def _check_header(self, buf: bytearray, start: int) -> tuple | Reject:
        """The header fields of the candidate at `start` (totalPacketLen third, after the magic and version), or
        why its header is refused."""

    @abc.abstractmethod
    def _build(self, buf: bytearray, start: int, header: tuple) -> F | Reject:
        """The frame of `header` at `buf[start:]` (all its bytes are there), or why it is refused."""


_TLV_RANK = {t: rank for rank, t in enumerate(TLV_ORDER)}   # the known types, by their place in the firmware's order
_AZIMUTH_BITS = 1 << 4 | 1 << 8   # TLV 4 and 8 are one heatmap in two builds: at most one of them


class FrameDecoder(StreamDecoder[Frame]):
    """Streaming decoder of SDK 3.x frames; `feed` returns the frames completed by the bytes given.

    `range_bins` and `doppler_bins` (Nr, Nd from the cfg) are optional: when given, profile and heatmap sizes are
    checked against them and heatmaps come back shaped (Nr, Nva, 2) and (Nr, Nd); otherwise they are flat.
    Arrays of a frame are writeable views into one copy of its bytes.
    """

    def __init__(self, *, name: str = "data", range_bins: int | None = None, doppler_bins: int | None = None) -> None:
        super().__init__(name=name)
        self.range_bins = range_bins
        self.doppler_bins = doppler_bins

    def _check_header(self, buf: bytearray, start: int) -> tuple | Reject:
        header = _HEADER.unpack_from(buf, start)
        _, version, total, platform, _, _, _, n_tlvs, subframe = header
        if version >> 24 != 3:
            return Reject.VERSION
        if platform >> 16 != 0xA:
            return Reject.PLATFORM
        if subframe >= MAX_SUBFRAMES:
            return Reject.SUBFRAME
        if total % PADDING_ALIGN_BYTES or not HEADER_BYTES < total <= MAX_PACKET_BYTES:
            return Reject.LENGTH
        if n_tlvs > len(TLV_ORDER) - 1 or HEADER_BYTES + n_tlvs * TLV_HEADER_BYTES > total:
            return Reject.NUM_TLVS
        return header

    def _build(self, buf: bytearray, start: int, header: tuple) -> Frame | Reject:
        _, version, total, platform, number, cycles, n_obj, n_tlvs, subframe = header
        raw = buf[start:start + total]   # the one copy: every array of the frame is a view into it
        frame = Frame(number, subframe, cycles, version, platform, num_detected_obj=n_obj)
        nr, nd = self.range_bins, self.doppler_bins
        seen = 0   # bit t set: TLV type t was in the frame
        rank = -1  # of the last TLV in TLV_ORDER: a TLV out of order is a corrupted type, not another layout
        profile_bytes = 0
        off = HEADER_BYTES
        for _ in range(n_tlvs):
            if off + TLV_HEADER_BYTES > total:
                return Reject.TLV_LENGTH
            t, length = _TLV.unpack_from(raw, off)
            off += TLV_HEADER_BYTES
            t_rank = _TLV_RANK.get(t)
            if t_rank is None:
                return Reject.TLV_TYPE
            bit = _AZIMUTH_BITS if t == 4 or t == 8 else 1 << t
            if seen & bit:
                return Reject.TLV_DUPLICATE
            if t_rank < rank:
                return Reject.TLV_ORDER
            rank = t_rank
            if length > total - off:
                return Reject.TLV_LENGTH
            seen |= 1 << t
            if t == 1:
                if length != 16 * n_obj:
                    return Reject.POINT_COUNT
                frame.points = np.ndarray((n_obj, 4), POINT_DTYPE, raw, off)
            elif t == 7:
                if length != 4 * n_obj:
                    return Reject.POINT_COUNT
                frame.side_info = np.ndarray((n_obj, 2), SIDE_INFO_DTYPE, raw, off)
            elif t == 2 or t == 3:
                if not length or length & 1 or (nr and length != 2 * nr) or (profile_bytes and length != profile_bytes):
                    return Reject.TLV_LENGTH
                profile_bytes = length
                profile = np.ndarray((length >> 1,), PROFILE_DTYPE, raw, off)
                if t == 2:
                    frame.range_profile = profile
                else:
                    frame.noise_profile = profile
            elif t == 4 or t == 8:
                if not length or length & 3 or (nr and length % (4 * nr)):
                    return Reject.TLV_LENGTH
                heat = np.frombuffer(raw, HEATMAP_DTYPE, length >> 1, off)
                frame.azimuth_heatmap = heat.reshape(nr, -1, 2) if nr else heat
                frame.azimuth_heatmap_type = t
            elif t == 5:
                if not length or length & 1 or (nr and length % (2 * nr)) or (nr and nd and length != 2 * nr * nd):
                    return Reject.TLV_LENGTH
                heat = np.frombuffer(raw, RANGE_DOPPLER_DTYPE, length >> 1, off)
                frame.range_doppler_heatmap = heat.reshape(nr, nd) if nr and nd else heat
            elif t == 6:
                if length != 24:
                    return Reject.TLV_LENGTH
                frame.stats = np.ndarray((6,), STATS_DTYPE, raw, off)
            else:
                if length != TEMPERATURE_DTYPE.itemsize:
                    return Reject.TLV_LENGTH
                frame.temperature = np.ndarray((), TEMPERATURE_DTYPE, raw, off)
            off += length
        if total - off != -off % PADDING_ALIGN_BYTES:
            return Reject.PADDING
        masks = self.counters.tlv_masks
        masks[seen] = masks.get(seen, 0) + 1
        return frame


_MAGIC_LAST_BYTES = frozenset(MAGIC[:_MAGIC_TAIL])


def _may_start_magic(buf: bytearray, end: int) -> bool:
    """Whether the bytes from some point before `end` to the end of `buf` are the start of a magic word that the
    bytes yet to come could complete (a prefix of MAGIC straddling `end`)."""
    if buf[end - 1] not in _MAGIC_LAST_BYTES and len(buf) == end:
        return False
    avail = len(buf)
    for k in range(1, _MAGIC_TAIL + 1):
        begin = end - k
        if avail - begin < len(MAGIC) and buf[begin:avail] == MAGIC[:avail - begin]:
            return True
    return False


def decode_frames(data: bytes, *, name: str = "data", range_bins: int | None = None,
                  doppler_bins: int | None = None) -> list[Frame]:
    """Every frame in a complete byte string (a convenience for tests and files); the options are `FrameDecoder`'s."""
    decoder = FrameDecoder(name=name, range_bins=range_bins, doppler_bins=doppler_bins)
    return decoder.feed(data) + decoder.finish()
