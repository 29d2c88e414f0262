"""Benchmark: SDK 3.x frame decoding, `FrameDecoder` against a per-point `struct.unpack` loop, in the same run.

The stream: frames with 100 points, side info, range and noise profiles (256 bins) - about 3 KB each, the frame the
design's reaction-time budget takes as its example - with some corruption (bit flips, truncated frames, garbage
bursts). `FrameDecoder` is fed in 4 KiB chunks (what a port read gives) and in 1 MiB blocks (a file). Two baselines
decode the same stream with a `struct.unpack_from` per point and per side-info pair:

- "struct loop -> Frame": the same decoder and checks, with points and side info decoded point by point into lists
  and then into the Frame's arrays (like for like: the same output);
- "struct loop, tuples": a bare loop with the framing checks that keeps Python tuples and builds no arrays (a floor).

Rounds are interleaved and the speed-up is the median of per-round ratios, because the machine is shared.

    .venv/bin/python bench/bench_decode.py [--frames N] [--rounds R]
"""

from __future__ import annotations

import argparse
import statistics
import struct
import time

import numpy as np

from hil.radar.frames import HEADER_BYTES, MAGIC, Frame, FrameDecoder, encode_frame

_HEADER = struct.Struct("<8s8I")
_TLV = struct.Struct("<2I")
_POINT = struct.Struct("<4f")
_SIDE = struct.Struct("<2h")


def make_stream(n_frames: int, seed: int = 1) -> tuple[bytes, int]:
    """The corrupted stream and how many of its frames are intact."""
    rng = np.random.default_rng(seed)
    parts, intact = [], 0
    for k in range(n_frames):
        n = 100
        frame = Frame(k, points=rng.normal(0, 3, (n, 4)).astype(np.float32),
                      side_info=rng.integers(0, 500, (n, 2)).astype(np.int16),
                      range_profile=rng.integers(0, 2**16, 256, dtype=np.uint16),
                      noise_profile=rng.integers(0, 2**16, 256, dtype=np.uint16))
        data = bytearray(encode_frame(frame))
        fault = k % 50
        if fault == 10:
            data[12 + int(rng.integers(0, 2))] ^= 0x10           # a flip in totalPacketLen
        elif fault == 20:
            data = data[: int(rng.integers(40, len(data)))]      # truncated
        elif fault == 30:
            data += rng.bytes(int(rng.integers(1, 200)))        # a garbage burst after it
            intact += 1
        else:
            intact += 1
        parts.append(bytes(data))
    return b"".join(parts), intact


def struct_loop_decode(stream: bytes) -> int:
    """The baseline: the same framing rules, a `struct.unpack_from` per point and per side-info pair."""
    frames = 0
    pos = 0
    size = len(stream)
    while True:
        start = stream.find(MAGIC, pos)
        if start < 0 or size - start < HEADER_BYTES:
            return frames
        _, version, total, platform, number, cycles, n_obj, n_tlvs, subframe = _HEADER.unpack_from(stream, start)
        end = start + total
        if version >> 24 != 3 or total % 32 or not HEADER_BYTES < total <= 1 << 20 or end > size \
                or stream.find(MAGIC, start + 8, min(end + 7, size)) >= 0:
            pos = start + 8
            continue
        off = start + HEADER_BYTES
        points, side, profiles, ok = [], [], {}, True
        for _ in range(n_tlvs):
            t, length = _TLV.unpack_from(stream, off)
            off += 8
            if off + length > end:
                ok = False
                break
            if t == 1:
                if length != 16 * n_obj:
                    ok = False
                    break
                for i in range(n_obj):
                    points.append(_POINT.unpack_from(stream, off + 16 * i))
            elif t == 7:
                for i in range(n_obj):
                    side.append(_SIDE.unpack_from(stream, off + 4 * i))
            elif t in (2, 3):
                profiles[t] = struct.unpack_from(f"<{length // 2}H", stream, off)
            off += length
        if ok and end - off == -(off - start) % 32:
            frames += 1
            pos = end
        else:
            pos = start + 8


class StructLoopDecoder(FrameDecoder):
    """`FrameDecoder` whose points and side info come from a per-point `struct.unpack_from` loop."""

    def _build(self, buf, start, header):
        frame = super()._build(buf, start, header)
        if isinstance(frame, Frame) and frame.points is not None:
            n = header[6]
            off = start + HEADER_BYTES + 8   # TLV 1 comes first
            frame.points = np.array([_POINT.unpack_from(buf, off + 16 * i) for i in range(n)], np.float32)
            if frame.side_info is not None:
                off += 16 * n + 8
                frame.side_info = np.array([_SIDE.unpack_from(buf, off + 4 * i) for i in range(n)], np.int16)
        return frame


def decoder_decode(stream: bytes, chunk: int, decoder_class=FrameDecoder) -> int:
    decoder = decoder_class()
    frames = 0
    view = memoryview(stream)
    t = time.monotonic()
    for i in range(0, len(stream), chunk):
        frames += len(decoder.feed(view[i:i + chunk], t))
    frames += len(decoder.finish())
    return frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=7, help="rounds; each runs every decoder once, in turn")
    args = ap.parse_args()
    stream, intact = make_stream(args.frames)
    mb = len(stream) / 1e6
    print(f"stream: {args.frames} frames ({intact} intact), {mb:.1f} MB, {len(stream) / args.frames:.0f} B/frame; "
          f"{args.rounds} interleaved rounds")
    rows = {
        "FrameDecoder, 4 KiB chunks": lambda: decoder_decode(stream, 4096),
        "FrameDecoder, 1 MiB blocks": lambda: decoder_decode(stream, 1 << 20),
        "struct loop -> Frame": lambda: decoder_decode(stream, 4096, StructLoopDecoder),
        "struct loop, tuples": lambda: struct_loop_decode(stream),
    }
    times: dict[str, list[float]] = {name: [] for name in rows}
    for _ in range(args.rounds):
        for name, fn in rows.items():
            t0 = time.perf_counter()
            frames = fn()
            times[name].append(time.perf_counter() - t0)
            if frames != intact:
                raise SystemExit(f"{name}: decoded {frames} frames, expected the {intact} intact ones")
    for name, ts in times.items():
        best, median = min(ts), statistics.median(ts)
        print(f"  {name:28s} best {mb / best:7.1f} MB/s {intact / best:8.0f} frames/s   "
              f"median {mb / median:7.1f} MB/s {intact / median:8.0f} frames/s")
    for base_name in ("struct loop -> Frame", "struct loop, tuples"):
        for name in list(rows)[:2]:
            ratios = sorted(b / t for b, t in zip(times[base_name], times[name], strict=True))
            print(f"  {name} vs {base_name}: {statistics.median(ratios):.1f}x (median of rounds; "
                  f"range {ratios[0]:.1f}-{ratios[-1]:.1f}x)")
    print("  targets: >= 5x a per-point struct loop, >= 50 MB/s")


if __name__ == "__main__":
    main()
