"""The figures of `hil capture stats`: what the reference measured on real IWR6843AOP recordings, for any capture.

The definitions are the reference's (public 3D People Tracking recordings, measured to calibrate the emulator):
- the person is a cluster: single linkage at 0.5 m over the points at range >= 0.4 m, kept with >= 5 points. This
  module takes the largest such cluster in a frame as the person; a frame without one has 0 person points, and every
  count figure is over all frames. The reference also keeps the cluster inside its room: a capture says nothing of
  the room, so that bound is not applied.
- near field: range < 0.4 m from the sensor. Below the floor or above 2.6 m: world z < 0 or > 2.6 m, with the
  sensor `Mounting` (height above the floor, tilt down about its x axis); the default is the reference recording's,
  2 m up and 15° down, and is flagged as not given when the capture's own is not known.
- SNR in dB (`hil.radar.cloud`); Doppler spread p90 - p10; slow points |v| < 0.08 m/s; a person's radial speed is
  the |median| of its Dopplers, its range the median of its points' ranges, its height span max - min of world z.
- ⚠ "x + y span" is read as the sum of the cluster's extents along world x and world y.
- frame intervals from the arrival times of accepted frames (a recording has them, a raw dump not), the period
  given or, ⚠ without it, the median interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage

LINK_M = 0.5
MIN_RANGE_M = 0.4
MIN_PERSON_POINTS = 5
CEILING_M = 2.6
SLOW_MPS = 0.08
SAME_DOPPLER_MPS = 0.15
RANGE_BANDS_M = ((0.4, 1.0), (1.0, 1.5), (1.5, 2.0), (2.0, 2.5), (2.5, 3.0), (3.0, 3.5), (3.5, 4.5))
SPEED_BANDS_MPS = ((0.2, 0.5), (0.5, 0.8))


@dataclass(frozen=True)
class Mounting:
    """Where the sensor is: `height_m` above the floor, boresight tilted `tilt_deg` down. `given`: by the user."""

    height_m: float = 2.0
    tilt_deg: float = 15.0
    given: bool = False

    def world(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) sensor-frame points (y boresight, z up) in the room: x as is, y forward level, z above the floor."""
        t = math.radians(self.tilt_deg)
        x, y, z = xyz.T
        up = self.height_m - y * math.sin(t) + z * math.cos(t)
        return np.column_stack([x, y * math.cos(t) + z * math.sin(t), up])


def person_mask(xyz: np.ndarray) -> np.ndarray | None:
    """Which points are the person (the largest single-linkage cluster at LINK_M beyond MIN_RANGE_M with at least
    MIN_PERSON_POINTS points), or None when no cluster qualifies."""
    far = np.flatnonzero(np.linalg.norm(xyz, axis=1) >= MIN_RANGE_M)
    if len(far) < MIN_PERSON_POINTS:
        return None
    labels = fcluster(linkage(xyz[far], method="single"), LINK_M, criterion="distance")
    sizes = np.bincount(labels)
    best = int(sizes.argmax())
    if sizes[best] < MIN_PERSON_POINTS:
        return None
    mask = np.zeros(len(xyz), bool)
    mask[far[labels == best]] = True
    return mask


@dataclass
class _Person:
    """One frame's person cluster."""

    points: int
    range_m: float
    speed_mps: float
    doppler_spread_mps: float
    height_span_m: float
    xy_span_m: float


@dataclass
class CloudStats:
    """Takes a capture's frames one by one (`add`), then gives the figures (`figures`)."""

    mounting: Mounting = field(default_factory=Mounting)
    period_ms: float | None = None
    counts: list[int] = field(default_factory=list)
    near: list[int] = field(default_factory=list)
    outside: list[int] = field(default_factory=list)
    persons: list[_Person | None] = field(default_factory=list)
    strays: list[int] = field(default_factory=list)   # points not on the person, per frame
    strays_near_doppler: int = 0                      # of them, within SAME_DOPPLER_MPS of the person's
    strays_with_person: int = 0
    non_finite: int = 0
    times: list[float] = field(default_factory=list)
    _doppler: list[np.ndarray] = field(default_factory=list)
    _snr: list[np.ndarray] = field(default_factory=list)
    _person_snr: list[np.ndarray] = field(default_factory=list)
    _stray_snr: list[np.ndarray] = field(default_factory=list)

    def add(self, cloud: np.ndarray, arrival_time: float | None = None) -> None:
        """One frame: its (N, 5) cloud (`hil.radar.cloud.COLUMNS`) and arrival time [s], if known."""
        if arrival_time is not None:
            self.times.append(arrival_time)
        self.counts.append(len(cloud))
        finite = np.isfinite(cloud[:, :4]).all(axis=1)
        self.non_finite += int((~finite).sum())
        c = cloud[finite]
        xyz, doppler, snr = c[:, :3], c[:, 3], c[:, 4]
        world = self.mounting.world(xyz)
        self.near.append(int((np.linalg.norm(xyz, axis=1) < MIN_RANGE_M).sum()))
        self.outside.append(int(((world[:, 2] < 0) | (world[:, 2] > CEILING_M)).sum()))
        self._doppler.append(doppler)
        self._snr.append(snr)
        mask = person_mask(xyz)
        if mask is None:
            self.persons.append(None)
            self.strays.append(len(c))
            return
        v = doppler[mask]
        w = world[mask]
        v_person = float(np.median(v))
        self.persons.append(_Person(
            int(mask.sum()), float(np.median(np.linalg.norm(xyz[mask], axis=1))), abs(v_person),
            float(np.percentile(v, 90) - np.percentile(v, 10)), float(np.ptp(w[:, 2])),
            float(np.ptp(w[:, 0]) + np.ptp(w[:, 1]))))
        stray = ~mask
        self.strays.append(int(stray.sum()))
        self.strays_with_person += int(stray.sum())
        self.strays_near_doppler += int((np.abs(doppler[stray] - v_person) <= SAME_DOPPLER_MPS).sum())
        self._person_snr.append(snr[mask])
        self._stray_snr.append(snr[stray])

    def figures(self) -> dict[str, Any]:
        """The figures, as a JSON-ready dict (None where a capture has nothing to measure)."""
        doppler = _joined(self._doppler)
        present = [p for p in self.persons if p is not None]
        person_counts = [0 if p is None else p.points for p in self.persons]
        strays_present = [s for s, p in zip(self.strays, self.persons, strict=True) if p is not None]
        strays_absent = [s for s, p in zip(self.strays, self.persons, strict=True) if p is None]
        return {
            "frames": len(self.counts),
            "mounting": {"height_m": self.mounting.height_m, "tilt_deg": self.mounting.tilt_deg,
                         "given": self.mounting.given},
            **_count_figures(self.counts, (5, 25, 50, 75, 95)),
            "near_field_per_frame": _mean(self.near),
            "below_floor_or_above_2_6_m_per_frame": _mean(self.outside),
            "doppler_spread_mps": _spread(doppler),
            "slow_share": _share(np.abs(doppler) < SLOW_MPS) if len(doppler) else None,
            "snr_db": _percentiles(_finite(_joined(self._snr)), (5, 50, 95)),
            "non_finite_points": self.non_finite,
            "person": {
                "frames_share": _share(np.array([p is not None for p in self.persons])) if self.persons else None,
                **_count_figures(person_counts, (5, 50, 95)),
                "points_by_range_m": {f"{lo:g}-{hi:g}": _mean([p.points for p in present if lo <= p.range_m < hi])
                                      for lo, hi in RANGE_BANDS_M},
                "height_span_m": _percentiles(np.array([p.height_span_m for p in present]), (25, 50, 75)),
                "xy_span_m_p50": _median([p.xy_span_m for p in present]),
                "doppler_spread_mps_by_speed": {
                    f"{lo:g}-{hi:g}": _median([p.doppler_spread_mps for p in present if lo <= p.speed_mps < hi])
                    for lo, hi in SPEED_BANDS_MPS},
                "snr_db": _percentiles(_finite(_joined(self._person_snr)), (5, 50, 95)),
            },
            "stray": {
                "per_frame_with_person": {"mean": _mean(strays_present),
                                          **_percentiles(np.array(strays_present, float), (50, 95))},
                "per_frame_without_person": _mean(strays_absent),
                "near_person_doppler_share": (round(self.strays_near_doppler / self.strays_with_person, 4)
                                              if self.strays_with_person else None),
                "snr_db_p50": _median(_finite(_joined(self._stray_snr)).tolist()),
            },
            "intervals": self._intervals(),
        }

    def _intervals(self) -> dict[str, Any] | None:
        if len(self.times) < 2:
            return None
        ms = np.diff(np.array(self.times)) * 1000.0
        period = self.period_ms if self.period_ms is not None else float(np.median(ms))
        return {**_percentiles(ms, (1, 5, 50, 95, 99), "_ms"), "std_ms": round(float(ms.std()), 3),
                "period_ms": round(period, 3), "period_given": self.period_ms is not None,
                "over_1_5_periods": _share(ms > 1.5 * period), "under_half_period": _share(ms < 0.5 * period)}


def _count_figures(counts: list[int], qs: tuple[int, ...]) -> dict[str, Any]:
    c = np.array(counts, float)
    mean = float(c.mean()) if len(c) else 0.0
    return {
        "points_per_frame": {**_percentiles(c, qs), "mean": _mean(counts)},
        "frames_under_10_points": _share(c < 10) if len(c) else None,
        "frames_under_5_points": _share(c < 5) if len(c) else None,
        "count_cv": round(float(c.std() / mean), 4) if mean else None,
        "count_mean_change": round(float(np.abs(np.diff(c)).mean() / mean), 4) if mean and len(c) > 1 else None,
    }


def _percentiles(values: np.ndarray, qs: tuple[int, ...], suffix: str = "") -> dict[str, float | None]:
    if not len(values):
        return {f"p{q}{suffix}": None for q in qs}
    return {f"p{q}{suffix}": round(float(v), 4) for q, v in zip(qs, np.percentile(values, qs), strict=True)}


def _joined(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def _spread(values: np.ndarray) -> float | None:
    return round(float(np.percentile(values, 90) - np.percentile(values, 10)), 4) if len(values) else None


def _share(flags: np.ndarray) -> float:
    return round(float(np.mean(flags)), 4)


def _mean(values: list[int] | list[float]) -> float | None:
    return round(float(np.mean(values)), 4) if len(values) else None


def _median(values: list[float]) -> float | None:
    return round(float(np.median(values)), 4) if len(values) else None
