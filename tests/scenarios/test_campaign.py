"""The catalog's table and totals (`hil demo --catalog`), from plays made up here; the plays themselves are the
scenario tests' (`test_scenarios.py` checks a real play's row)."""

from __future__ import annotations

import json

import pytest

from hil.scenarios.campaign import Campaign, Play, measures_work, playable
from hil.scenarios.catalog import SCENARIOS


def play(name: str, run: int, path: float, fair: float, *, fair_violations: int = 0, violations: int = 0,
         two_field: float = 0.5) -> Play:
    return Play(scenario=name, run=run, passed=not violations, violations=violations, path=path,
                fair_scanner=0.0 if fair_violations else fair, fair_scanner_work=fair, two_field_baseline=two_field,
                fair_violations=fair_violations, two_field_violations=0, path_stopped_s=1.0, fair_stopped_s=2.0,
                problems=(f"{violations} violation(s)",) if violations else ())


def campaign(*plays: Play, names=("approach_leave", "fast_approach", "radar_loss"), runs: int = 2) -> Campaign:
    c = Campaign("can", runs, [SCENARIOS[n] for n in names])
    c.plays.extend(plays)
    return c


def test_what_counts_in_the_totals_is_a_person_in_the_cell_and_no_fault():
    assert measures_work(SCENARIOS["approach_leave"]) and measures_work(SCENARIOS["two_people"])
    assert not measures_work(SCENARIOS["empty_cell"])                 # nobody: 1.0 for everyone
    assert not measures_work(SCENARIOS["radar_loss"]) and not measures_work(SCENARIOS["can_loss"])


def test_a_can_fault_is_skipped_without_the_can_channel_and_says_why():
    assert "CAN" in playable(SCENARIOS["can_loss"], can=False)
    assert playable(SCENARIOS["can_loss"], can=True) is None
    assert playable(SCENARIOS["radar_loss"], can=False) is None
    c = Campaign("rtde", 1, [SCENARIOS["can_loss"], SCENARIOS["walk_away"]])
    c.skip_unplayable(can=False)
    assert list(c.skipped) == ["can_loss"] and c.counted() == ["walk_away"]
    assert "skipped can_loss: a CAN channel fault" in c.table()


def test_totals_are_per_run_over_the_counted_scenarios_with_the_ratio_to_each_baseline():
    c = campaign(play("approach_leave", 1, 0.6, 0.4), play("fast_approach", 1, 0.4, 0.5, fair_violations=3),
                 play("radar_loss", 1, 0.1, 1.0),
                 play("approach_leave", 2, 0.5, 0.4), play("fast_approach", 2, 0.3, 0.5, fair_violations=2),
                 play("radar_loss", 2, 0.1, 1.0))
    totals = c.totals()
    # the fair scanner's fast_approach counts as 0 (its arm broke S_p); radar_loss (a fault) is not counted
    assert [(t["path"], t["fair_scanner"], t["two_field_baseline"]) for t in totals] == [
        (pytest.approx(1.0), pytest.approx(0.4), pytest.approx(1.0)), (pytest.approx(0.8), pytest.approx(0.4),
                                                                       pytest.approx(1.0))]
    assert [t["ratio_fair"] for t in totals] == [2.5, 2.0]
    doc = c.as_json()
    assert doc["min_ratio_fair"] == 2.0 and doc["counted"] == ["approach_leave", "fast_approach"]
    assert doc["passed"] and doc["violations"] == 0
    assert json.loads(json.dumps(doc)) == doc


def test_the_worst_shortfall_is_the_runs_largest_and_the_table_marks_an_unsafe_scanner():
    c = campaign(play("approach_leave", 1, 0.38, 0.40), play("approach_leave", 2, 0.45, 0.40),
                 play("fast_approach", 1, 0.4, 0.5, fair_violations=3), play("fast_approach", 2, 0.4, 0.5,
                                                                             fair_violations=1),
                 names=("approach_leave", "fast_approach"))
    assert c.worst_shortfall("approach_leave") == pytest.approx(0.02)
    assert c.worst_shortfall("fast_approach") == pytest.approx(-0.4)
    table = c.table()
    row = next(line for line in table.splitlines() if line.startswith("fast_approach"))
    assert "0.50*, 0.50*" in row and "+0.40" in row
    assert next(line for line in table.splitlines() if line.startswith("approach_leave")).count("-0.02") == 1


def test_a_violation_fails_the_campaign_and_names_the_scenario():
    c = campaign(play("approach_leave", 1, 0.5, 0.4), play("fast_approach", 1, 0.4, 0.5, violations=2), runs=1)
    assert not c.passed
    assert "FAIL (fast_approach)" in c.table() and c.as_json()["violations"] == 2
    assert "FAIL run 1 fast_approach: 2 violation(s)" in c.table()


def test_an_empty_campaign_does_not_pass():
    assert not Campaign("rtde", 1, []).passed
