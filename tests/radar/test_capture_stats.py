"""The reference's figures of a capture: the mounting, the person cluster, counts, stray points, timing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.radar.capture_stats import CloudStats, Mounting, person_mask


def frame(xyz, doppler=0.0, snr_db=10.0) -> np.ndarray:
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    return np.column_stack([xyz, np.broadcast_to(doppler, len(xyz)), np.broadcast_to(snr_db, len(xyz))])


def person_at(y_m: float, n: int, *, height_m: float = 0.4, v: float = -0.4) -> np.ndarray:
    """`n` points on a vertical line `height_m` tall at `y_m` along boresight, 0.05 m apart or closer."""
    z = np.linspace(-height_m / 2, height_m / 2, n)
    return frame(np.column_stack([np.zeros(n), np.full(n, y_m), z]), doppler=v, snr_db=15.0)


def test_the_mounting_puts_boresight_points_below_the_sensor_when_tilted_down():
    level = Mounting(2.0, 0.0).world(np.array([[0.0, 3.0, 0.0]]))
    assert level[0].tolist() == pytest.approx([0.0, 3.0, 2.0])
    tilted = Mounting(2.0, 30.0).world(np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]))
    assert tilted[0].tolist() == pytest.approx([0.0, 2 * math.cos(math.radians(30)), 1.0])
    assert tilted[1].tolist() == pytest.approx([0.0, math.sin(math.radians(30)), 2 + math.cos(math.radians(30))])


def test_the_person_is_the_largest_single_linkage_cluster_beyond_the_near_field():
    body = person_at(2.0, 8)[:, :3]
    other = person_at(4.0, 6)[:, :3]        # a second, smaller cluster 2 m behind
    near = np.array([[0.0, 0.2, 0.0]] * 7)  # a dense near-field blob never counts
    mask = person_mask(np.vstack([near, other, body]))
    assert mask is not None and mask.tolist() == [False] * 13 + [True] * 8
    assert person_mask(np.vstack([near, body[:4]])) is None   # 4 points: too few
    chain = np.column_stack([np.zeros(6), 2 + 0.45 * np.arange(6), np.zeros(6)])   # hops of 0.45 m: one cluster
    assert person_mask(chain).all()
    assert person_mask(np.column_stack([np.zeros(6), 2 + 0.55 * np.arange(6), np.zeros(6)])) is None


def test_figures_of_known_frames():
    stats = CloudStats(Mounting(2.0, 0.0, given=True), period_ms=50.0)
    clutter = frame([[0.0, 0.3, 0.0], [1.0, 5.0, -2.5], [0.0, 6.0, 0.05]], doppler=0.02, snr_db=5.0)
    times = [0.0, 0.05, 0.1, 0.15, 0.2, 0.31, 0.35, 0.4, 0.45, 0.5, 0.55]   # one frame 60 ms late
    for k in range(10):
        stats.add(np.vstack([person_at(2.2, 20 if k % 2 else 10), clutter]), arrival_time=times[k])
    stats.add(clutter, arrival_time=times[10])   # the person lost: only clutter
    f = stats.figures()
    assert f["frames"] == 11 and f["mounting"] == {"height_m": 2.0, "tilt_deg": 0.0, "given": True}
    assert f["points_per_frame"]["p50"] == 13 and f["points_per_frame"]["mean"] == pytest.approx(183 / 11, 1e-3)
    assert f["frames_under_10_points"] == pytest.approx(1 / 11, abs=1e-4) and f["frames_under_5_points"] == \
        pytest.approx(1 / 11, abs=1e-4)
    assert f["near_field_per_frame"] == 1 and f["below_floor_or_above_2_6_m_per_frame"] == 1   # z 2 - 2.5 < 0
    assert f["slow_share"] == pytest.approx(33 / 183, abs=1e-4)
    p = f["person"]
    assert p["frames_share"] == pytest.approx(10 / 11, abs=1e-4)
    assert p["points_per_frame"]["mean"] == pytest.approx(150 / 11, abs=1e-3) and p["frames_under_5_points"] == \
        pytest.approx(1 / 11, abs=1e-4)
    assert p["points_by_range_m"]["2-2.5"] == 15 and p["points_by_range_m"]["0.4-1"] is None
    assert p["height_span_m"]["p50"] == pytest.approx(0.4) and p["xy_span_m_p50"] == pytest.approx(0.0)
    assert p["doppler_spread_mps_by_speed"] == {"0.2-0.5": 0.0, "0.5-0.8": None}
    assert p["snr_db"]["p50"] == 15.0
    s = f["stray"]
    assert s["per_frame_with_person"]["mean"] == 3 and s["per_frame_without_person"] == 3
    assert s["near_person_doppler_share"] == 0.0 and s["snr_db_p50"] == 5.0
    iv = f["intervals"]
    assert iv["p50_ms"] == pytest.approx(50.0) and iv["period_ms"] == 50.0 and iv["period_given"]
    assert iv["over_1_5_periods"] == pytest.approx(0.1) and iv["under_half_period"] == 0.0   # 110 ms, then 40


def test_a_capture_without_times_or_points_has_no_figures_but_does_not_fail():
    stats = CloudStats()
    stats.add(np.zeros((0, 5)))
    stats.add(frame([[np.nan, 1.0, 0.0]]))
    f = stats.figures()
    assert f["intervals"] is None and f["non_finite_points"] == 1 and f["person"]["frames_share"] == 0.0
    assert f["snr_db"] == {"p5": None, "p50": None, "p95": None} and f["doppler_spread_mps"] is None
    assert CloudStats().figures()["frames"] == 0
