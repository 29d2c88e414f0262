"""Streaming percentiles: within their stated error of numpy's on the same samples, in constant memory."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.quantiles import Quantiles


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(min_value=1e-5, max_value=1e3, allow_nan=False), min_size=1, max_size=400),
       st.sampled_from([0.01, 0.5, 0.9, 0.99]))
def test_a_percentile_is_within_the_stated_error_of_the_sample_of_its_rank(values, q):
    h = Quantiles()
    h.extend(values)
    exact = float(np.percentile(values, 100 * q, method="lower"))
    got = h.quantile(q)
    assert got is not None and abs(got - exact) <= h.relative_error * exact * (1 + 1e-9)
    assert h.count == len(values) and h.max == max(values) and h.min == min(values)


def test_windows_merge_into_the_run_and_memory_does_not_grow_with_the_samples():
    rng = np.random.default_rng(3)
    run, windows = Quantiles(), []
    for _ in range(6):
        w = Quantiles()
        w.extend(rng.lognormal(0.0, 1.0, 50_000))
        windows.append(w)
    for w in windows:
        run.merge(w)
    assert run.count == 300_000
    assert run._counts.nbytes == windows[0]._counts.nbytes < 20_000
    assert run.quantile(0.5) == pytest.approx(1.0, rel=0.02)


def test_no_values_no_percentiles_and_non_finite_values_are_left_out():
    h = Quantiles()
    assert h.quantile(0.99) is None and h.summary()["n"] == 0
    h.extend([float("nan"), float("inf"), 2.0])
    assert h.count == 1 and h.quantile(0.99) == 2.0
    with pytest.raises(ValueError):
        Quantiles().merge(Quantiles(ratio=1.02))
