"""The speed choice with the slider's ramp (`hil.safety.speed`) and the ramp in the stopping data, by hand."""

from __future__ import annotations

import pytest

from hil.robot.stopping import SLIDER_RAMP_S, slider_fraction_after, slider_ramp_time_s
from hil.safety.config import load_safety_config
from hil.safety.distance import DistanceModel
from hil.safety.speed import SliderRamp, SpeedChooser

CONFIG = load_safety_config()
MODEL = DistanceModel(CONFIG)
CMD_S = 0.008
CHOOSER = SpeedChooser(MODEL, CMD_S)
FREE = SpeedChooser(MODEL, CMD_S, keep_slider_stop=False)        # without the slider stop kept in reach
KW = dict(approach_mps=1.0, t_r_s=0.1, z_d_m=0.2, lookahead_s=0.0667)


def test_the_slider_ramps_at_full_scale_per_half_a_second_after_the_command_acts():
    assert SLIDER_RAMP_S == 0.5
    assert slider_fraction_after(1.0, 0.2, 0.005, delay_s=0.008) == 1.0
    assert slider_fraction_after(1.0, 0.2, 0.108, delay_s=0.008) == pytest.approx(0.8)
    assert slider_fraction_after(1.0, 0.2, 1.0, delay_s=0.008) == 0.2
    assert slider_fraction_after(0.2, 0.6, 0.1) == pytest.approx(0.4)
    assert slider_ramp_time_s(1.0, 0.0) == pytest.approx(0.5)


def test_the_ramp_model_credits_a_slowdown_only_after_the_command_delay_and_a_raise_at_once():
    ramp = SliderRamp(CMD_S)
    ramp.follow(1.0, 10.0)
    assert ramp.at(10.0) == 1.0
    ramp.follow(0.5, 10.0)
    assert ramp.at(10.008) == 1.0 and ramp.at(10.108) == pytest.approx(0.8) and ramp.at(20.0) == 0.5
    ramp.follow(0.9, 10.108)
    assert ramp.at(10.108) == 0.9


def s_p(v: float, sep: float) -> float:
    return MODEL.at_speed(approach_mps=1.0, separation_m=sep, robot_speed_mps=v, t_r_s=0.1, z_d_m=0.2).total_m


def test_what_is_owed_for_a_faster_speed_is_its_s_p_plus_a_frames_closing():
    owed = FREE.owed_m(f_now=0.5, v_now=0.5, f_new=0.8, separation_m=3.0, **KW)
    assert owed == pytest.approx(s_p(0.8, 3.0) + (1.6 + 0.8) * 0.0667)
    # keeping the slider stop in reach: from 0.8, its ramp to rest takes 8 ms + 0.4 s, the arm riding it 0.8 m/s
    # for 8 ms and then down the ramp (0.8 x 0.2 s), the person closing at 1.6 m/s all along
    kept = CHOOSER.owed_m(f_now=0.5, v_now=0.5, f_new=0.8, separation_m=3.0, **KW)
    assert kept == pytest.approx(max(owed, s_p(0.0, 3.0) + (1.6 + 0.8) * 0.0667 + 1.6 * 0.408 + 0.8 * 0.208))


def test_what_is_owed_for_a_slower_speed_is_s_p_at_the_speed_the_ramp_has_reached_by_the_next_frame():
    owed = FREE.owed_m(f_now=1.0, v_now=1.0, f_new=0.3, separation_m=3.0, **KW)
    reached = 1.0 - (0.0667 - CMD_S) / SLIDER_RAMP_S
    assert owed == pytest.approx(max(s_p(1.0, 3.0), s_p(reached, 3.0) + (1.6 + 1.0) * 0.0667))
    # stopping from a crawl: the ramp reaches 0 after the command delay and 0.05 s, before the next frame
    crawl = CHOOSER.owed_m(f_now=0.1, v_now=0.1, f_new=0.0, separation_m=3.0, **KW)
    assert crawl == pytest.approx(max(s_p(0.1, 3.0), s_p(0.0, 3.0) + (1.6 + 0.1) * (CMD_S + 0.05)))


def test_the_choice_is_the_fastest_that_fits_and_the_slider_stop_needs_no_protective_stop_while_it_fits():
    for sep in (2.0, 2.3, 2.6, 2.9, 3.5):
        choice, _ = CHOOSER.choose(f_now=1.0, v_now=1.0, separation_m=sep, extra_m=0.1, still=False, **KW)
        f = choice.allowed
        if f:
            assert sep >= CHOOSER.owed_m(f_now=1.0, v_now=1.0, f_new=f, separation_m=sep, **KW) + 0.1
        if f < 1.0:
            faster = min(1.0, f + CONFIG.modes.fraction_step) if f else CONFIG.modes.min_speed_fraction
            assert sep < CHOOSER.owed_m(f_now=1.0, v_now=1.0, f_new=faster, separation_m=sep, **KW) + 0.1
    near, _ = CHOOSER.choose(f_now=0.1, v_now=0.1, separation_m=2.3, extra_m=0.1, still=False, **KW)
    assert near.allowed == 0.0 and near.slider_stop_ok
    closer, _ = CHOOSER.choose(f_now=0.1, v_now=0.1, separation_m=1.5, extra_m=0.1, still=False, **KW)
    assert not closer.slider_stop_ok                              # only a protective stop keeps S_p now
    assert CHOOSER.choose(f_now=0.0, v_now=0.0, separation_m=0.5, extra_m=0.1, still=True, **KW)[0].slider_stop_ok


def test_the_sensing_range_ceiling():
    kw = dict(approach_mps=1.6, t_r_s=0.1, z_d_m=0.3, lookahead_s=0.0667, extra_m=0.1)
    assert CHOOSER.ceiling(detection_range_m=8.0, **kw) == 1.0
    tight = CHOOSER.ceiling(detection_range_m=2.8, **kw)
    assert CONFIG.modes.min_speed_fraction <= tight < 1.0
    owed = CHOOSER.owed_m(f_now=tight, v_now=tight, f_new=CONFIG.modes.min_speed_fraction, separation_m=2.8,
                          approach_mps=1.6, t_r_s=0.1, z_d_m=0.3, lookahead_s=0.0667, tracked=False)
    assert 2.8 >= owed + 0.1
