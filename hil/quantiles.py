"""Percentiles of a stream in constant memory: a histogram of geometric buckets.

A value lands in the bucket `floor(log(x / low) / log(ratio))`; a percentile is read as the geometric middle of the
bucket that holds its rank, so it is within `relative_error` (half a bucket, 0.5 % with the default ratio 1.01) of a
sample of that rank, however many values came. Values at or below `low` share the first bucket and are reported as
`low`; the exact minimum and maximum are kept beside. The rank is numpy's `method="lower"`: the sample of rank
floor(q (n - 1)), no interpolation between neighbours (a percentile is a value that was seen, to within its
bucket; on a few hundred samples numpy's default can differ by the gap between two of them). Memory is the bucket table: about 1600
counters for 1 µs .. 10 000 s at 1 %. Two histograms with the same buckets add (`merge`), so a run's figures are
the sum of its windows'.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

#: Default bucket ratio (1 % wide buckets: a percentile within 0.5 %).
RATIO = 1.01


class Quantiles:
    """Streaming percentiles of positive values (seconds, milliseconds: any unit, the same one throughout)."""

    def __init__(self, low: float = 1e-6, high: float = 1e4, ratio: float = RATIO) -> None:
        if not (0 < low < high and ratio > 1):
            raise ValueError(f"need 0 < low < high and ratio > 1, got {low}, {high}, {ratio}")
        self.low, self.high, self.ratio = float(low), float(high), float(ratio)
        self._log_ratio = math.log(ratio)
        self._counts = np.zeros(int(math.ceil(math.log(high / low) / self._log_ratio)) + 2, dtype=np.int64)
        self.count = 0
        self.min = math.inf
        self.max = -math.inf

    @property
    def relative_error(self) -> float:
        """The most a percentile can be off from a sample of its rank, relative to it (above `low`)."""
        return math.sqrt(self.ratio) - 1.0

    def _bucket(self, values: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            b = np.floor(np.log(np.maximum(values, self.low) / self.low) / self._log_ratio) + 1
        b[values <= self.low] = 0
        return np.clip(b, 0, len(self._counts) - 1).astype(np.int64)

    def add(self, value: float) -> None:
        self.extend((value,))

    def extend(self, values: Iterable[float] | np.ndarray) -> None:
        a = np.asarray(values if isinstance(values, np.ndarray) else list(values), dtype=float).ravel()
        a = a[np.isfinite(a)]
        if not len(a):
            return
        np.add.at(self._counts, self._bucket(a), 1)
        self.count += len(a)
        self.min = min(self.min, float(a.min()))
        self.max = max(self.max, float(a.max()))

    def merge(self, other: Quantiles) -> Quantiles:
        """Add `other`'s values to these (the same buckets); returns self."""
        if (other.low, other.high, other.ratio) != (self.low, self.high, self.ratio):
            raise ValueError("histograms with different buckets do not add")
        self._counts += other._counts
        self.count += other.count
        self.min, self.max = min(self.min, other.min), max(self.max, other.max)
        return self

    def quantile(self, q: float) -> float | None:
        """The `q`-quantile (0..1), None with no values; the exact min and max at 0 and 1."""
        if not self.count:
            return None
        if q <= 0:
            return self.min
        if q >= 1:
            return self.max
        rank = q * (self.count - 1)                   # numpy's index of the q-quantile, rounded down
        b = int(np.searchsorted(np.cumsum(self._counts), math.floor(rank) + 1))
        value = self.low if b == 0 else self.low * self.ratio ** (b - 0.5)
        return min(max(value, self.min), self.max)

    def percentile(self, p: float) -> float | None:
        return self.quantile(p / 100.0)

    def summary(self, digits: int = 3) -> dict[str, float | None]:
        """p50, p99, max and the count, as `hil.scenarios.latency.summary_ms` gives them."""
        def r(v: float | None) -> float | None:
            return None if v is None else round(v, digits)
        return {"p50": r(self.quantile(0.5)), "p99": r(self.quantile(0.99)), "max": r(self.max if self.count
                                                                                         else None),
                "n": self.count}
