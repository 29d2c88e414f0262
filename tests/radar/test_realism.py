"""The emulator against the real sensor: `hil capture stats`'s figures of an emulated walk held against the
reference recordings' (`hil.scenes.realism`), each within a stated band, and the ideal world kept clean."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.board import PROFILES_DIR, load_board
from hil.radar.capture_stats import CloudStats, Mounting
from hil.radar.firmware import run_lines
from hil.scenes import offline
from hil.scenes.catalog import make_scene
from hil.scenes.poses import StaticPose
from hil.scenes.realism import RECORDING_HOST_LATE_READS, Realism, Surface, body_fade, late_read_s
from hil.scenes.sensing import Sensing

BOARD = load_board()
RING = run_lines((PROFILES_DIR / "ring_ssm.cfg").read_text().splitlines()).running
SENSING = Sensing.of(RING.subframes[0], fov_azimuth_deg=BOARD.radar.fov_azimuth_deg,
                     fov_elevation_deg=BOARD.radar.fov_elevation_deg)
PERIOD_S = RING.frame_period_ms / 1e3
POSE = StaticPose().flange_pose(0.0) @ BOARD.ring.ring_to_flange() @ BOARD.slot(0).extrinsic()


def walk_figures(seed: int, seconds: float = 40.0, realism: str = "real") -> dict:
    """`hil capture stats`'s figures of slot 0 watching the default scene's walker for `seconds`, read by a host as
    late now and then as the reference's recording host."""
    scene = make_scene("default", t0=0.0, realism=realism, seed=seed)
    if scene.realism is not None:
        scene.realism = dataclasses.replace(scene.realism, late_read_share=RECORDING_HOST_LATE_READS)
    stats = CloudStats(Mounting(float(POSE[2, 3]), 0.0, given=True), period_ms=PERIOD_S * 1e3)
    for arrival, cloud in offline.frames(scene, SENSING, POSE, PERIOD_S, seconds, np.random.default_rng([seed, 0])):
        stats.add(cloud, arrival)
    return stats.figures()


@pytest.fixture(scope="module", params=[1, 2])
def real(request) -> dict:
    return walk_figures(request.param)


#: (what, the reference's figure, how to read it from the figures, the band the emulator must lie in). Bands are
#: the reference's figure with room for the demo's different processing; each holds for the seeds above with margin.
BANDS = [
    ("frames with the walker under 10 points", 0.21, lambda f: f["person"]["frames_under_10_points"], (0.10, 0.35)),
    ("walker point count CV", 0.71, lambda f: f["person"]["count_cv"], (0.5, 1.2)),
    ("walker count's frame-to-frame change / mean", 0.48, lambda f: f["person"]["count_mean_change"], (0.3, 0.8)),
    ("stray points per frame", 9.7, lambda f: f["stray"]["per_frame_with_person"]["mean"], (5.0, 15.0)),
    ("points below the floor or above 2.6 m per frame", 2.4, lambda f: f["below_floor_or_above_2_6_m_per_frame"],
     (1.0, 8.0)),
    ("near-field points per frame (the ring cfg looks from 0.2 m)", 1.6, lambda f: f["near_field_per_frame"],
     (0.3, 3.0)),
    ("stray points with the walker's Doppler", 0.32, lambda f: f["stray"]["near_person_doppler_share"],
     (0.08, 0.6)),
    ("walker cloud height span p50 [m]", 0.51, lambda f: f["person"]["height_span_m"]["p50"], (0.3, 0.8)),
    ("walker points 3-3.5 m over 1.5-2 m", 0.57,
     lambda f: f["person"]["points_by_range_m"]["3-3.5"] / f["person"]["points_by_range_m"]["1.5-2"], (0.3, 0.8)),
    ("intervals over 1.5 periods", 0.018, lambda f: f["intervals"]["over_1_5_periods"], (0.002, 0.05)),
]


#: One worker takes every band (xdist would otherwise walk each seed's 40 s again on every worker it sends one to).
@pytest.mark.xdist_group("realism_bands")
@pytest.mark.parametrize(("what", "reference", "figure", "band"), BANDS, ids=[b[0] for b in BANDS])
def test_the_emulated_walk_lies_within_the_reference_band(real, what, reference, figure, band):
    value = figure(real)
    assert band[0] <= value <= band[1], f"{what}: emulated {value:.3g}, reference {reference:g}, band {band}"


def test_the_ideal_world_is_the_clean_one():
    f = walk_figures(1, seconds=20.0, realism="ideal")
    assert f["person"]["frames_under_10_points"] < 0.02 and f["person"]["count_cv"] < 0.4
    assert f["near_field_per_frame"] < 0.1 and f["below_floor_or_above_2_6_m_per_frame"] < 0.3
    assert f["intervals"]["over_1_5_periods"] == 0.0


def test_realism_names_resolve_and_unknown_ones_are_refused():
    assert Realism.resolve("ideal") is None and Realism.resolve("real") == Realism()
    custom = Realism(body_fade_db=0.0)
    assert Realism.resolve(custom) is custom
    with pytest.raises(ValueError, match="realism 'noisy'"):
        Realism.resolve("noisy")


def test_the_body_fade_has_unit_mean_and_the_set_spread():
    r = Realism()
    times = np.arange(0, 400, 0.0667)
    db = 10 * np.log10([body_fade(r, 3, 0, 0.4, t) for t in times])
    assert np.mean(10 ** (db / 10)) == pytest.approx(1.0, abs=0.1)
    assert np.std(db) == pytest.approx(r.body_fade_db, rel=0.25)
    assert body_fade(r, 3, 0, 0.4, 1.0) == body_fade(r, 3, 0, 0.4, 1.0) != body_fade(r, 4, 0, 0.4, 1.0)


def test_a_surface_mirrors_points_and_directions():
    wall = Surface((2.0, 0.0, 0.0), (-1.0, 0.0, 0.0))
    assert wall.mirror(np.array([[1.5, 1.0, 1.0]])).tolist() == [[2.5, 1.0, 1.0]]
    assert wall.mirror_vectors(np.array([[1.0, 0.5, 0.0]])).tolist() == [[-1.0, 0.5, 0.0]]


def test_late_reads_come_at_their_share_and_within_their_periods():
    rng = np.random.default_rng(5)
    r = Realism(late_read_share=RECORDING_HOST_LATE_READS)
    late = np.array([late_read_s(r, 0.1, rng) for _ in range(20000)])
    assert np.mean(late > 0) == pytest.approx(r.late_read_share, rel=0.2)
    assert late[late > 0].min() >= 0.1 * r.late_read_periods[0] and late.max() <= 0.1 * r.late_read_periods[1]
    assert late_read_s(None, 0.1, rng) == 0.0 and late_read_s(Realism(), 0.1, rng) == 0.0   # off by default
