"""Closest points between segments, vectorised: the judge's and the baseline's body-to-arm distances."""

from __future__ import annotations

import numpy as np


def segment_pair_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray,
                           q2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segments p1-q1 and p2-q2 (broadcast over leading axes, last axis the coordinates):
    (distance, s, t) with the closest points p1 + s (q1 - p1) and p2 + t (q2 - p2); a zero-length segment is its
    point. The clamped closest-point construction of Ericson's Real-Time Collision Detection (5.1.9), every case
    at once; for nearly parallel segments, where it picks an end by convention, the four end-to-segment distances
    are candidates too (every candidate is a pair of points on the segments, so the least is never too small)."""
    p1, q1, p2, q2 = np.broadcast_arrays(*(np.asarray(x, float) for x in (p1, q1, p2, q2)))
    shape = p1.shape[:-1]
    p1, q1, p2, q2 = (x.reshape(-1, x.shape[-1]) for x in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ni,ni->n", d1, d1)
    e = np.einsum("ni,ni->n", d2, d2)
    f = np.einsum("ni,ni->n", d2, r)
    c = np.einsum("ni,ni->n", d1, r)
    b = np.einsum("ni,ni->n", d1, d2)
    point1, point2 = a < np.finfo(float).tiny, e < np.finfo(float).tiny      # only a true point is a point
    safe_a, safe_e = np.where(point1, 1.0, a), np.where(point2, 1.0, e)
    denom = a * e - b * b                                                      # |d1|^2 |d2|^2 sin^2
    s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / safe_e
    s = np.where(t < 0.0, np.clip(-c / safe_a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / safe_a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate cases: a point against a segment (or a point)
    s = np.where(point1, 0.0, np.where(point2, np.clip(-c / safe_a, 0.0, 1.0), s))
    t = np.where(point2, 0.0, np.where(point1, np.clip(f / safe_e, 0.0, 1.0), t))
    near = np.flatnonzero(~point1 & ~point2 & (denom <= 1e-6 * a * e))       # within 0.06 deg of parallel
    if len(near):
        s[near], t[near] = _ends_closest(p1[near], d1[near], a[near], p2[near], d2[near], e[near], s[near], t[near])
    gap = p1 + s[:, None] * d1 - (p2 + t[:, None] * d2)
    return np.sqrt(np.einsum("ni,ni->n", gap, gap)).reshape(shape), s.reshape(shape), t.reshape(shape)


def _ends_closest(p1: np.ndarray, d1: np.ndarray, a: np.ndarray, p2: np.ndarray, d2: np.ndarray, e: np.ndarray,
                  s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, t) of the closest among the given pair and each segment end against the other segment, for n pairs
    (arrays (n, k) of k coordinates; a, e, s, t (n,): the squared lengths and the given pair)."""
    cand_s, cand_t = [s], [t]
    for end in (0.0, 1.0):
        cand_s.append(np.full_like(s, end))          # an end of the first against the second
        cand_t.append(np.clip(np.einsum("ni,ni->n", p1 + end * d1 - p2, d2) / e, 0.0, 1.0))
        cand_t.append(np.full_like(t, end))          # an end of the second against the first
        cand_s.append(np.clip(np.einsum("ni,ni->n", p2 + end * d2 - p1, d1) / a, 0.0, 1.0))
    ss, tt = np.array(cand_s), np.array(cand_t)      # (5, n)
    gap = p1 + ss[..., None] * d1 - (p2 + tt[..., None] * d2)
    best = np.einsum("cni,cni->cn", gap, gap).argmin(axis=0)
    rows = np.arange(len(s))
    return ss[best, rows], tt[best, rows]
