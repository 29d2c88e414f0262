import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.robot.stopping import (
    BRAKING_DELAY_S,
    CATEGORY0_STOPPING_TIME_S,
    MONITORED_RAMP_S,
    monitored_fraction,
    stopping_distance_m,
    stopping_time_s,
)


@pytest.mark.parametrize("limit, time", CATEGORY0_STOPPING_TIME_S)
def test_category0_reproduces_the_manual_table(limit, time):
    assert stopping_time_s(limit, category=0) == pytest.approx(time)
    assert stopping_distance_m(limit, category=0) == pytest.approx(limit * time)


def test_category0_below_the_table_uses_its_first_row_and_extends_above_it():
    assert stopping_time_s(0.2, category=0) == pytest.approx(0.45)
    assert stopping_time_s(4.0, category=0) == pytest.approx(0.75)


@pytest.mark.parametrize("category", [1, 2])
def test_monitored_stop_ends_24_ms_plus_500_ms_after_the_event(category):
    assert stopping_time_s(0.7, category=category) == pytest.approx(0.524)


def test_monitored_envelope_holds_then_ramps():
    assert monitored_fraction(0.0) == 1.0
    assert monitored_fraction(BRAKING_DELAY_S) == 1.0
    assert monitored_fraction(BRAKING_DELAY_S + MONITORED_RAMP_S / 2) == pytest.approx(0.5)
    assert monitored_fraction(1.0) == 0.0


def test_distance_at_the_limit_is_the_hold_plus_the_whole_ramp():
    assert stopping_distance_m(1.0, speed_limit_mps=1.0) == pytest.approx(1.0 * 0.024 + 0.5 * 1.0 * 0.5)


@settings(max_examples=100)
@given(st.floats(0, 3), st.floats(0, 3), st.sampled_from([0, 1, 2]))
def test_distance_grows_with_speed_and_never_exceeds_full_speed_for_the_whole_time(v1, v2, category):
    lo, hi = sorted((v1, v2))
    assert stopping_distance_m(lo, category=category) <= stopping_distance_m(hi, category=category) + 1e-12
    assert stopping_distance_m(hi, category=category) <= hi * stopping_time_s(hi, category=category) + 1e-12


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_impossible_speeds_are_refused(bad):
    with pytest.raises(ValueError, match="TCP speed"):
        stopping_time_s(bad)


def test_unknown_category_is_refused():
    with pytest.raises(ValueError, match="category"):
        stopping_distance_m(1.0, category=3)
