"""Stream corruption for the decoders' property tests, with byte origins to say which frames stayed untouched.

The corrupted stream is built from the original by flips, drops, inserts (garbage bursts), fake magic words, fake
headers (the first bytes of a real frame) and truncations; every byte remembers the original index it came from
(inserted or flipped bytes have none). A frame is *untouched* when all its original bytes are still there, unmodified
and contiguous, so nothing in the stream before it can be blamed for losing it.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from hil.radar.frames import MAGIC, Frame

corruption_ops = st.one_of(
    st.tuples(st.just("flip"), st.floats(0, 1), st.integers(0, 7)),
    st.tuples(st.just("drop"), st.floats(0, 1), st.integers(1, 64)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=80)),
    st.tuples(st.just("fake_magic"), st.floats(0, 1), st.binary(max_size=48)),
    st.tuples(st.just("fake_header"), st.floats(0, 1), st.integers(8, 200)),
    st.tuples(st.just("truncate"), st.floats(0, 1), st.floats(0, 1)),
)


def corrupt(stream: bytes, spans: list[tuple[int, int]], ops) -> tuple[bytes, np.ndarray]:
    """Apply `ops`; returns the corrupted bytes and, per byte, its original index (-1: inserted or modified)."""
    values = np.frombuffer(stream, np.uint8).copy()
    origin = np.arange(len(stream))
    for kind, where, arg in ops:
        at = int(where * len(values))
        if kind == "flip" and len(values):
            at = min(at, len(values) - 1)
            values[at] ^= 1 << arg
            origin[at] = -1
        elif kind == "drop":
            values, origin = np.delete(values, slice(at, at + arg)), np.delete(origin, slice(at, at + arg))
        elif kind in ("insert", "fake_magic", "fake_header"):
            if kind == "insert":
                junk = arg
            elif kind == "fake_magic":
                junk = MAGIC + arg
            else:   # the first bytes of a real frame, as if the rest of it were lost
                s, e = spans[int(where * len(spans)) % len(spans)]
                junk = stream[s:min(e, s + arg)]
            values = np.insert(values, at, np.frombuffer(junk, np.uint8))
            origin = np.insert(origin, at, np.full(len(junk), -1))
        elif kind == "truncate":   # a frame loses its tail
            s, e = spans[int(where * len(spans)) % len(spans)]
            cut = s + int(arg * (e - s))
            keep = (origin < cut) | (origin >= e)
            values, origin = values[keep], origin[keep]
    return values.tobytes(), origin


def untouched(spans: list[tuple[int, int]], origin: np.ndarray) -> list[int]:
    where = {int(o): i for i, o in enumerate(origin) if o >= 0}
    out = []
    for k, (s, e) in enumerate(spans):
        p = where.get(s)
        if p is not None and p + (e - s) <= len(origin) and np.array_equal(origin[p:p + e - s], np.arange(s, e)):
            out.append(k)
    return out


def is_subsequence(needles: list[Frame], haystack: list[Frame]) -> bool:
    it = iter(haystack)
    return all(any(n == h for h in it) for n in needles)
