"""The ISO/TS 15066 protective separation distance against hand-computed cases; the reaction budget's terms."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.radar.frames import Frame, encode_frame
from hil.robot.stopping import stopping_distance_m, stopping_time_s
from hil.safety.config import load_safety_config, safety_config_from_text
from hil.safety.distance import (
    DistanceModel,
    RadarFigures,
    ReactionTime,
    frame_wire_bytes,
    frame_wire_time_s,
    human_speed_mps,
    position_uncertainty_m,
    radar_figures_for_cfg,
    radar_figures_from_derived,
    reaction_time,
)

CONFIG = load_safety_config()
FIG = RadarFigures(0.1, 0.0375, math.radians(28.6), math.radians(28.6))


def test_s_p_by_hand_at_full_speed():
    # v_h 1.6 (measured 0.4 is below ISO 13855's walking speed), T_r 0.150, arm at 1.0 m/s: category 2 stops in
    # 24 ms + 500 ms and travels 1.0 x 0.024 + 0.5 x 1.0 x 0.5 = 0.274 m; C 0.85, Z_d 0.3, Z_r 0.05.
    sp = DistanceModel(CONFIG).at_speed(approach_mps=0.4, separation_m=2.0, robot_speed_mps=1.0, t_r_s=0.150,
                                        z_d_m=0.3)
    assert sp.v_h_mps == 1.6 and sp.t_s_s == pytest.approx(0.524) and sp.b_m == pytest.approx(0.274)
    assert sp.s_h_m == pytest.approx(1.6 * (0.150 + 0.524))
    assert sp.s_r_m == pytest.approx(0.150)
    assert sp.total_m == pytest.approx(1.6 * 0.674 + 0.150 + 0.274 + 0.85 + 0.3 + 0.05)
    assert sp.as_dict()["s_p_m"] == pytest.approx(sp.total_m, abs=1e-5)


def test_s_p_by_hand_near_the_arm_and_for_a_fast_person():
    model = DistanceModel(CONFIG)
    near = model.at_speed(approach_mps=0.0, separation_m=0.4, robot_speed_mps=0.0, t_r_s=0.1, z_d_m=0.0)
    assert near.v_h_mps == 2.0 and near.b_m == 0.0
    assert near.total_m == pytest.approx(2.0 * (0.1 + 0.524) + 0.85 + 0.05)
    fast = model.at_speed(approach_mps=2.7, separation_m=3.0, robot_speed_mps=0.5, t_r_s=0.1, z_d_m=0.2)
    assert fast.v_h_mps == 2.7
    assert fast.total_m == pytest.approx(2.7 * 0.624 + 0.5 * 0.1 + stopping_distance_m(0.5) + 0.85 + 0.2 + 0.05)


def test_category_0_uses_its_own_stopping_time():
    model = DistanceModel(replace(CONFIG, distance=replace(CONFIG.distance, stop_category=0)))
    sp = model.at_speed(approach_mps=0.0, separation_m=2.0, robot_speed_mps=1.5, t_r_s=0.1, z_d_m=0.0)
    assert sp.t_s_s == pytest.approx(stopping_time_s(1.5, category=0)) == pytest.approx(0.5)
    assert sp.b_m == pytest.approx(1.5 * 0.5)


@pytest.mark.parametrize("measured, separation, expected", [
    (0.0, 2.0, 1.6), (1.0, 0.6, 1.6), (0.0, 0.5, 2.0), (1.9, 0.3, 2.0), (2.4, 0.3, 2.4), (3.0, 4.0, 3.0),
])
def test_human_speed_floors(measured, separation, expected):
    assert human_speed_mps(measured, separation, CONFIG) == expected


def test_position_uncertainty_is_the_resolution_cell_at_that_range():
    # half a cell at 2 m: range 37.5 mm, and 2 m x 28.6 degrees across in azimuth and in elevation
    cross = 2.0 * math.radians(28.6)
    assert position_uncertainty_m(2.0, FIG, 0.5) == pytest.approx(0.5 * math.sqrt(0.0375 ** 2 + 2 * cross ** 2))
    assert position_uncertainty_m(0.0, FIG, 1.0) == pytest.approx(0.0375)


def test_reaction_time_adds_its_bounds_and_the_longer_of_deadline_and_watchdog():
    t = ReactionTime(sampling_s=0.1, wire_s=0.012, deadline_s=0.02, watchdog_s=0.05, command_s=0.008)
    assert t.total_s == pytest.approx(0.1 + 0.012 + 0.008 + 0.05)
    assert t.as_dict()["total_s"] == pytest.approx(t.total_s)
    assert ReactionTime(0.1, 0.0, 0.06, 0.05, 0.0).total_s == pytest.approx(0.16)


def test_reaction_time_follows_the_configured_bounds():
    t = reaction_time(CONFIG, 0.0667, 0.02)
    assert t.sampling_s == pytest.approx(CONFIG.radar.lost_after_periods * 0.0667)
    assert t.deadline_s == CONFIG.reaction.deadline_ms / 1000 and t.command_s == CONFIG.reaction.command_ms / 1000
    assert t.watchdog_s == pytest.approx(1 / CONFIG.robot.watchdog_hz)


@pytest.mark.parametrize("n", [0, 1, 7, 100])
def test_wire_bytes_match_the_encoded_frame(n):
    rng = np.random.default_rng(n)
    frame = Frame(3, points=rng.normal(size=(n, 4)).astype(np.float32),
                  side_info=rng.integers(0, 300, (n, 2)).astype(np.int16),
                  stats=np.arange(6, dtype=np.uint32))
    if n == 100:
        frame.range_profile = np.arange(256, dtype=np.uint16)
        frame.noise_profile = np.arange(256, dtype=np.uint16)
    assert frame_wire_bytes(frame) == len(encode_frame(frame))
    assert frame_wire_time_s(frame, 921600) == pytest.approx(len(encode_frame(frame)) * 10 / 921600)


def test_a_hundred_points_with_side_info_take_about_23_ms_at_921600_baud():
    frame = Frame(1, points=np.zeros((100, 4), np.float32), side_info=np.zeros((100, 2), np.int16))
    assert frame_wire_time_s(frame, 921600) == pytest.approx(0.0226, abs=0.001)


def test_the_grid_agrees_with_the_single_speed_formula():
    model = DistanceModel(CONFIG)
    grid = model.over_grid(approach_mps=0.7, separation_m=1.9, t_r_s=0.13, z_d_m=0.4)
    for f, s_p in zip(model.fractions, grid, strict=True):
        one = model.at_speed(approach_mps=0.7, separation_m=1.9, robot_speed_mps=f * CONFIG.robot.max_speed_mps,
                             t_r_s=0.13, z_d_m=0.4)
        assert s_p == pytest.approx(one.total_m)
    assert model.fractions[0] == CONFIG.modes.min_speed_fraction and model.fractions[-1] == 1.0
    assert np.all(np.diff(grid) > 0)


def test_allowed_fraction_is_the_fastest_speed_that_keeps_the_separation():
    model = DistanceModel(CONFIG)
    kw = dict(approach_mps=0.0, t_r_s=0.12, z_d_m=0.3, lookahead_s=0.1, extra_m=0.1)
    for f in model.fractions:
        v = f * CONFIG.robot.max_speed_mps
        needed = model.at_speed(approach_mps=0.0, separation_m=3.0, robot_speed_mps=v, t_r_s=0.12,
                                z_d_m=0.3).total_m + (1.6 + v) * 0.1 + 0.1
        assert model.allowed_fraction(separation_m=needed + 1e-9, **kw) == pytest.approx(f)
        below = model.allowed_fraction(separation_m=needed - 1e-6, **kw)
        assert below < f
    assert model.allowed_fraction(separation_m=0.5, **kw) == 0.0
    assert model.allowed_fraction(separation_m=10.0, **kw) == 1.0


@settings(max_examples=100)
@given(st.floats(0.8, 6.0), st.floats(0.8, 6.0), st.floats(0.0, 4.0))
def test_more_separation_never_allows_less_speed(a, b, approach):
    model = DistanceModel(CONFIG)
    lo, hi = sorted((a, b))
    kw = dict(approach_mps=approach, t_r_s=0.12, z_d_m=0.3, lookahead_s=0.1, extra_m=0.1)
    if lo > 0.5 or hi <= 0.5:          # v_h steps up at 0.5 m; compare on one side of it
        assert model.allowed_fraction(separation_m=lo, **kw) <= model.allowed_fraction(separation_m=hi, **kw)


def test_figures_from_a_cfg_derived_set():
    derived = {"frame_period_ms": 100.0, "range_resolution_m": 0.0375, "azimuth_resolution_deg": 14.3}
    fig = radar_figures_from_derived(derived, CONFIG)
    assert fig.frame_period_s == 0.1 and fig.range_resolution_m == 0.0375
    assert fig.azimuth_resolution_rad == pytest.approx(math.radians(14.3))
    assert fig.elevation_resolution_rad == pytest.approx(math.radians(CONFIG.radar.elevation_resolution_deg))
    with pytest.raises(ValueError, match="frame_period_ms"):
        radar_figures_from_derived({"range_resolution_m": 0.04}, CONFIG)


def test_grid_follows_the_configured_step():
    config = safety_config_from_text("[modes]\nmin_speed_fraction = 0.2\nfraction_step = 0.1\n")
    np.testing.assert_allclose(DistanceModel(config).fractions, [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])


def test_figures_of_the_ring_cfg_come_from_the_firmware_model():
    from hil.board import load_board
    fig = radar_figures_for_cfg(load_board().slot(0).cfg, CONFIG)
    assert 0.02 < fig.frame_period_s <= 0.1
    assert 0.01 < fig.range_resolution_m < 0.2
    assert fig.azimuth_resolution_rad == pytest.approx(0.5, abs=0.01)        # 2/N rad, N = 4 virtual columns


def test_a_refused_cfg_gives_no_figures(tmp_path):
    from hil.errors import ConfigurationError
    cfg = tmp_path / "bad.cfg"
    cfg.write_text("sensorStop\nflushCfg\nsensorStart\n")
    with pytest.raises(ConfigurationError, match="bad.cfg"):
        radar_figures_for_cfg(cfg, CONFIG)
