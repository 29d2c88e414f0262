"""The stop path against the realistic sensor's hardest cases beyond the empty cell: a metal wall that shows the
person twice and puts clutter in the zone, and a person standing so still that the radars lose them for frames on
end. Played in their own world (`make test-realism`; `make test` plays the empty cell with the catalog) and judged
from ground truth."""

from __future__ import annotations

import pytest

from hil.scenarios.ghosts import ghost_figures

from .test_scenarios import played

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("world")]


def test_a_metal_wall_beside_the_person_stops_the_arm_for_the_person_only(world, judge):
    outcome = played(world, judge, "reflective_wall")
    figures = ghost_figures(outcome.recording)
    print(figures.as_dict())
    assert figures.stops_for_nobody == 0, figures


def test_a_still_person_lost_for_frames_keeps_the_arm_stopped(world, judge):
    outcome = played(world, judge, "still_worker")
    figures = ghost_figures(outcome.recording)
    print(figures.as_dict())
    # The radars lose the person now and then (thin frames), and the arm never speeds up while they stand there:
    # `played` has asserted no violation and the final STOP; once stopped for them, the arm stays stopped.
    assert figures.thin_frames > 0, figures
    stopped = [m for m in outcome.verdict.modes if m["mode"] == "STOP"]
    assert stopped, outcome.verdict.modes
    after = [m for m in outcome.verdict.modes if m["t"] > stopped[0]["t"]]
    assert all(m["mode"] == "STOP" for m in after), after
