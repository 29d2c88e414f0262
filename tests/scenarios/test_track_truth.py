"""The tracker's velocity against the scene's truth (`hil.scenarios.track_truth`), on decision records made up here
from a known walk; the figures of real plays are `hil demo --catalog`'s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.scenarios.track_truth import track_figures
from hil.scenes.bodies import Person
from hil.scenes.paths import Route
from hil.scenes.scene import Scene

T0 = 1000.0
#: One walker from 5 m to 1 m along -x at 1.0 m/s.
SCENE = Scene([Person(Route((5.0, 0.0), [((1.0, 0.0), 1.0, 0.0)]), id=0)], [], name="test", t0=T0)


def records(error_mps: float, sigma: float, *, offset=(0.0, 0.0), tracked=True, n=40) -> list[dict]:
    """Decisions at 10 Hz over the walk, each with the walker's track off its true velocity by `error_mps` along
    the approach."""
    out = []
    for k in range(n):
        tau = 0.5 + k / 10
        truth = SCENE.people[0].truth(tau)
        v = truth.velocity[:2] + [-error_mps, 0.0]
        closest = truth.centre[:2] + [-0.2 + offset[0], offset[1]]
        out.append({"t": T0 + tau, "inputs": {"persons": [{
            "closest_point": [*closest, 1.0], "tracked": tracked,
            "track": {"velocity": v.tolist(), "toward": [-1.0, 0.0], "sigma_v": sigma,
                      "directed_mps": float(v @ [-1.0, 0.0])}}]}})
    return out


def test_a_track_on_the_walk_has_no_error_and_is_covered():
    f = track_figures(records(0.0, 0.1), SCENE, T0, 2.0)
    assert f.estimates == 40 and f.unmatched == 0
    assert f.rmse_mps == pytest.approx(0.0, abs=1e-9) and f.coverage == 1.0 and f.sigma_p50_mps == 0.1


def test_an_error_beyond_the_stated_sigmas_is_not_covered():
    assert track_figures(records(0.3, 0.1), SCENE, T0, 2.0).coverage == 0.0           # 0.3 > 2 x 0.1
    covered = track_figures(records(0.3, 0.2), SCENE, T0, 2.0)
    assert covered.coverage == 1.0 and covered.directed_rmse_mps == pytest.approx(0.3, abs=1e-9)
    assert covered.rmse_mps == pytest.approx(0.3, abs=1e-9)


def test_what_is_far_from_every_person_or_not_tracked_does_not_count():
    ghost = track_figures(records(0.0, 0.1, offset=(0.0, 2.0)), SCENE, T0, 2.0)
    assert ghost.estimates == 0 and ghost.unmatched == 40 and math.isnan(ghost.rmse_mps)
    assert track_figures(records(0.0, 0.1, tracked=False), SCENE, T0, 2.0).estimates == 0
    assert track_figures([], SCENE, T0, 2.0).as_dict()["rmse_mps"] is None
    assert np.isnan(track_figures(records(0.0, 0.1), Scene([], [], name="empty", t0=T0), T0, 2.0).coverage)
