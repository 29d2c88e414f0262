"""The judge on recordings written here, in the logs' own formats: a moving arm, a person walking at it, stops that
arrive in time, late or never; its geometry against brute force; the S_p rules around a stop."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hil.board import load_board
from hil.robot.kinematics import UR10E
from hil.robot.stopping import stopping_time_s
from hil.safety.config import load_safety_config
from hil.safety.distance import DistanceModel, radar_figures
from hil.scenarios.baseline import fair_scanner, simulate, size_fields, work_done_rad
from hil.scenarios.catalog import SCENARIOS, Fault
from hil.scenarios.geometry import segment_pair_distances
from hil.scenarios.judge import (
    Judge,
    arm_point_speeds,
    is_subsequence,
    mode_changes,
)
from hil.scenarios.logs import SAFEGUARD_STOP
from hil.scenarios.motion import home, waypoints
from hil.scenarios.world import InjectedFault, Recording
from hil.scenes.bodies import Person
from hil.scenes.catalog import make_scene
from hil.scenes.paths import Route
from hil.scenes.scene import Scene

BOARD = load_board()
CONFIG = load_safety_config()
JUDGE = Judge(BOARD, UR10E, CONFIG, radar_figures(BOARD, CONFIG))
T0 = 1000.0
PERIOD_S = 0.008
BASE_RAD_S = 0.45


def write_lines(path, records) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def arm_log(path, duration_s: float, *, stop_at: float | None = None, brake_s: float = 0.4, extra=()) -> None:
    """The UR emulator's log of an arm turning its base at BASE_RAD_S, braking linearly over `brake_s` once a
    protective stop arrives at `stop_at` (scene seconds)."""
    q = np.array(home(UR10E))
    records, omega = [], BASE_RAD_S
    for k in range(int(duration_s / PERIOD_S)):
        tau = k * PERIOD_S
        if stop_at is not None and tau >= stop_at:
            omega = max(0.0, BASE_RAD_S * (1 - (tau - stop_at) / brake_s))
        q[0] += omega * PERIOD_S
        records.append({"t": T0 + tau, "event": "state", "timestamp": tau, "q": q.tolist(), "qd": [omega] + [0] * 5,
                        "safety_mode": 3 if stop_at is not None and tau >= stop_at else 1,
                        "speed_fraction": 1.0})
    if stop_at is not None:
        records.append({"t": T0 + stop_at, "event": "command", "source": "rtde", "name": "triggerProtectiveStop",
                        "args": {}})
    records.extend(extra)
    records.sort(key=lambda r: r["t"])
    write_lines(path, records)


def decision_log(path, modes) -> None:
    """Decisions as the path logs them: (scene seconds, mode, reason), each stating T_r."""
    records = [{"kind": "header", "version": 1}]
    records += [{"kind": "decision", "t": T0 + t, "event": "frame", "mode": mode, "speed_fraction": 1.0,
                 "commands": [{"kind": "protective_stop", "value": None}] if mode == "STOP" else [],
                 "reason": reason, "inputs": {"t_r": {"total_s": 0.1}}} for t, mode, reason in modes]
    write_lines(path, records)


def recording(tmp_path, scenario="approach_leave", duration_s=4.0, faults=(), people=None) -> Recording:
    """A recording of the scenario's scene (or of `people` alone) with the logs the test wrote in `tmp_path`."""
    s = SCENARIOS[scenario]
    scene = make_scene(s.scene, t0=T0) if people is None else Scene(people, [], name="test", t0=T0)
    return Recording(s, scene, T0, T0 + duration_s, tmp_path / "decisions.jsonl", tmp_path / "ur.jsonl",
                     tmp_path / "frames.jsonl", list(faults))


def test_an_arm_that_never_stops_for_a_person_walking_up_to_it_is_a_violation(tmp_path):
    arm_log(tmp_path / "ur.jsonl", 4.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    v = JUDGE.judge(recording(tmp_path))
    assert v.states == 500 and len(v.violations) > 100
    assert all(x.separation_m < x.s_p_m and x.arm_speed_mps > 0.05 for x in v.violations)
    assert not v.passed and not v.modes_ok and "violation" in v.problems()[0]
    assert v.min_separation_m < 1.5


def test_a_stop_in_time_leaves_no_violation_and_a_late_one_does(tmp_path):
    # The person enters 5.5 m out walking at 1.3 m/s; at full working speed S_p is about 3.7 m here.
    arm_log(tmp_path / "ur.jsonl", 4.0, stop_at=0.3)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear"), (0.29, "STOP", "person at 5.1 m")])
    in_time = JUDGE.judge(recording(tmp_path))
    assert in_time.violations == [] and [what for _, what in in_time.stops] == ["protective stop"]
    assert in_time.stops[0][0] == pytest.approx(0.3)
    assert in_time.stop_issued and in_time.modes_ok is False        # approach_leave also expects the resume
    late = tmp_path / "late"
    late.mkdir()
    arm_log(late / "ur.jsonl", 4.0, stop_at=2.9)
    decision_log(late / "decisions.jsonl", [(-0.5, "NORMAL", "clear"), (2.89, "STOP", "person at 1.7 m")])
    v = JUDGE.judge(recording(late))
    assert v.violations and min(x.t for x in v.violations) < 2.9 < max(x.t for x in v.violations)


def test_braking_is_judged_with_the_stopping_time_still_ahead(tmp_path):
    arm_log(tmp_path / "ur.jsonl", 2.0, stop_at=0.3, brake_s=0.45)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    v = JUDGE.judge(recording(tmp_path, duration_s=2.0))
    tl = v.timeline
    braking = (tl.t > 0.31) & (tl.t < 0.7) & (tl.arm_speed_mps > 0.05)
    assert braking.any()
    # owed S_p falls while braking: the reaction is spent and the stopping time counts down
    assert np.all(np.diff(tl.s_p_m[braking]) < 0.05)
    assert tl.s_p_m[braking][-1] < tl.s_p_m[tl.t < 0.29][-1] - 0.3


def speed_profile_log(path, omegas, *, stops=()) -> None:
    """The UR emulator's log of an arm turning its base at `omegas[k]` rad/s in controller period k (the fastest
    capsule point moves at 0.5 m/s per rad/s at home), with protective stops arriving at `stops` (scene seconds)."""
    q = np.array(home(UR10E))
    records = []
    for k, omega in enumerate(omegas):
        q[0] += omega * PERIOD_S
        records.append({"t": T0 + k * PERIOD_S, "event": "state", "timestamp": k * PERIOD_S, "q": q.tolist(),
                        "qd": [omega] + [0] * 5, "safety_mode": 1, "speed_fraction": 1.0})
    records += [{"t": T0 + t, "event": "command", "source": "rtde", "name": "triggerProtectiveStop", "args": {}}
                for t in stops]
    write_lines(path, sorted(records, key=lambda r: r["t"]))


def test_an_arm_creeping_at_4_cm_s_next_to_a_person_is_moving(tmp_path):
    """ISO/TS 15066 lets only an arm at rest owe nothing: one creeping at 0.04 m/s (a controller settling, or one
    that accelerates slowly out of a stop) while the person walks up to 1.2 m owes S_p like any moving arm."""
    speed_profile_log(tmp_path / "ur.jsonl", [0.08] * 500)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    v = JUDGE.judge(recording(tmp_path))
    assert v.timeline is not None and 0.035 < float(np.median(v.timeline.arm_speed_mps)) < 0.045
    assert len(v.violations) > 100 and max(x.arm_speed_mps for x in v.violations) < 0.05


def test_an_arm_that_moves_again_after_a_stop_owes_t_r_and_t_s_in_full(tmp_path):
    """A stop arrives at 2.28 s; the arm brakes for 80 ms, then re-accelerates (a stop that reset itself) to full
    speed until a second stop 0.3 s later brakes it for good, all within the first stop's 0.52 s stopping time.
    While it re-accelerates nothing of the first stop's braking is left: T_r and T_s are owed in full, and the
    person walking in (2.3 m away) is inside that S_p."""
    first, second = 2.28, 2.58

    def omega(t: float) -> float:
        if t < first:
            return BASE_RAD_S
        if t < first + 0.08:
            return BASE_RAD_S * (1 - 0.8 * (t - first) / 0.08)
        if t < first + 0.18:
            return BASE_RAD_S * (0.2 + 0.8 * (t - first - 0.08) / 0.1)
        if t < second:
            return BASE_RAD_S
        return max(0.0, BASE_RAD_S * (1 - (t - second) / 0.2))

    speed_profile_log(tmp_path / "ur.jsonl", [omega(k * PERIOD_S) for k in range(500)], stops=(first, second))
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    v = JUDGE.judge(recording(tmp_path))
    assert v.violations, "the re-accelerating arm was judged as if it were still braking"
    assert all(first + 0.08 < x.t < second + 0.2 for x in v.violations)
    # from the moment it moves again it owes what it would owe had the first stop never come
    unstopped = tmp_path / "unstopped"
    unstopped.mkdir()
    speed_profile_log(unstopped / "ur.jsonl", [omega(k * PERIOD_S) for k in range(500)], stops=(second,))
    decision_log(unstopped / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    free = JUDGE.judge(recording(unstopped)).timeline
    assert v.timeline is not None and free is not None
    again = v.timeline.t > first + 0.1
    assert np.allclose(v.timeline.s_p_m[again], free.s_p_m[again])


def test_s_p_follows_the_formula_and_the_stop_that_is_coming_or_under_way():
    model = DistanceModel(CONFIG)
    kw = dict(approach_mps=1.3, separation_m=2.0, speed_mps=0.4, z_d_m=0.5, t_r_s=0.1)
    free = JUDGE.protective_distance_m(**kw, t=10.0, arrivals=[], speed_at=lambda t: 0.4)
    expected = model.at_speed(approach_mps=1.3, separation_m=2.0, robot_speed_mps=0.4, t_r_s=0.1, z_d_m=0.5)
    assert free == pytest.approx(expected.total_m)
    soon = JUDGE.protective_distance_m(**kw, t=10.0, arrivals=[10.03], speed_at=lambda t: 0.4)
    assert free - soon == pytest.approx((1.6 + 0.4) * (0.1 - 0.03))            # only 30 ms of reaction left
    braking = JUDGE.protective_distance_m(**kw, t=10.2, arrivals=[10.0], speed_at=lambda t: 0.4)
    t_s = stopping_time_s(0.4, category=CONFIG.distance.stop_category)
    assert free - braking == pytest.approx(1.6 * (0.1 + 0.2) + 0.4 * 0.1)    # T_r spent, T_s 0.2 s shorter
    assert t_s > 0.2
    after = JUDGE.protective_distance_m(**kw, t=10.0 + t_s + 0.1, arrivals=[10.0], speed_at=lambda t: 0.4)
    assert after == pytest.approx(free)                                      # that stop is over


def test_a_fault_reaches_its_safe_state_only_by_its_deadline(tmp_path):
    slider = {"t": T0 + 0.45, "event": "command", "source": "rtde", "name": "speed_slider",
              "args": {"fraction": 0.5}}
    arm_log(tmp_path / "ur.jsonl", 1.0, extra=[slider])
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    reduced = Fault(0.2, "radar", "stall", {"seconds": 9.0}, slots=(0,), safe_state="reduced", deadline_s=0.3)
    quick = JUDGE.judge(recording(tmp_path, duration_s=1.0, faults=[InjectedFault(reduced, T0 + 0.2)]))
    assert quick.faults[0].ok and quick.faults[0].latency_s == pytest.approx(0.25) and quick.fail_safe
    slow = JUDGE.judge(recording(tmp_path, duration_s=1.0, faults=[InjectedFault(reduced, T0 + 0.1)]))
    assert not slow.faults[0].ok and not slow.fail_safe
    stop = Fault(0.2, "robot", "drop", {}, deadline_s=0.2)
    never = JUDGE.judge(recording(tmp_path, duration_s=1.0, faults=[InjectedFault(stop, T0 + 0.2)]))
    assert never.faults[0].reached_t is None and "never" in never.problems()[-1]
    stopped = tmp_path / "stopped"
    stopped.mkdir()
    arm_log(stopped / "ur.jsonl", 1.0, stop_at=0.1)
    decision_log(stopped / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    already = JUDGE.judge(recording(stopped, duration_s=1.0, faults=[InjectedFault(stop, T0 + 0.2)]))
    assert already.faults[0].latency_s == 0.0 and already.faults[0].ok     # the arm was stopped before it came


def test_a_safeguard_stop_is_one_arrival_however_many_of_its_channels_go_low(tmp_path):
    lines = [(1.0, "safeguard_a", False), (1.002, "safeguard_b", False), (2.0, "safeguard_a", True),
             (2.001, "safeguard_b", True), (3.0, "safeguard_b", False), (3.5, "reduced_a", False)]
    arm_log(tmp_path / "ur.jsonl", 4.0, extra=[{"t": T0 + t, "event": "safety_input", "line": line, "level": level}
                                               for t, line, level in lines])
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    v = JUDGE.judge(recording(tmp_path))
    assert v.stops == [pytest.approx((1.0, SAFEGUARD_STOP)), pytest.approx((3.0, SAFEGUARD_STOP))]


def test_an_empty_window_is_no_verdict(tmp_path):
    (tmp_path / "ur.jsonl").write_text('{"t": 1.0, "event": "state", "timestamp": 0.0, "q": [0,0,0,0,0,0], "saf')
    decision_log(tmp_path / "decisions.jsonl", [])
    v = JUDGE.judge(recording(tmp_path))
    assert v.states == 0 and not v.passed and "no arm state" in v.problems()[0]


def test_arm_point_speeds_are_the_fastest_capsule_end():
    omega = 0.5
    qs = [np.array(home(UR10E)) + [omega * k * 0.01, 0, 0, 0, 0, 0] for k in range(5)]
    poses = [JUDGE.capsules.pose(q) for q in qs]
    start, end = np.stack([p.start for p in poses]), np.stack([p.end for p in poses])
    speed = arm_point_speeds(start, end, np.arange(5) * 0.01)
    reach = np.hypot(*np.concatenate((start[0], end[0]))[:, :2].T).max()
    assert speed == pytest.approx(omega * reach, rel=1e-3)


_vec = st.lists(st.floats(-2, 2, allow_nan=False), min_size=3, max_size=3).map(np.array)


@settings(max_examples=80)
@given(_vec, _vec, _vec, _vec, st.sampled_from(["segments", "point", "points", "parallel"]))
# a segment 3e-32 m long touching the other, either way round; nearly parallel segments sharing an end
@example(np.array([0.0, 1.0, 0.0]), np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 3e-32]), "segments")
@example(np.zeros(3), np.array([0.0, 0.0, 3e-32]), np.array([0.0, 1.0, 0.0]), np.zeros(3), "segments")
@example(np.array([0.0, 0.0, 6.103515625e-05]), np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]),
         np.array([0.015625, 0.0, 6.103515625e-05]), "segments")
def test_segment_pair_distance_is_the_closest_approach(p1, q1, p2, q2, kind):
    if kind == "point":
        q1 = p1.copy()
    elif kind == "points":
        q1, q2 = p1.copy(), p2.copy()
    elif kind == "parallel":
        q2 = p2 + (q1 - p1) * 0.5
    d, s, t = segment_pair_distances(p1, q1, p2, q2)
    grid = np.linspace(0, 1, 401)
    a = p1 + grid[:, None] * (q1 - p1)
    b = p2 + grid[:, None] * (q2 - p2)
    brute = np.linalg.norm(a[:, None] - b[None], axis=2).min()
    assert 0 <= s <= 1 and 0 <= t <= 1
    assert np.linalg.norm(p1 + s * (q1 - p1) - p2 - t * (q2 - p2)) == pytest.approx(float(d), abs=1e-9)
    step = 2 * (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 400
    assert brute - step - 1e-9 <= d <= brute + 1e-9


def test_mode_changes_start_from_the_mode_in_force_and_expectations_are_ordered():
    records = [{"t": 1.0, "mode": "STOP", "reason": "a"}, {"t": 2.0, "mode": "NORMAL", "reason": "b"},
               {"t": 3.0, "mode": "NORMAL", "reason": "c"}, {"t": 4.0, "mode": "REDUCED", "reason": "d"},
               {"t": 5.0, "mode": "STOP", "reason": "e"}]
    changes, at_start = mode_changes(records, 2.5)
    assert at_start == "NORMAL" and [(c["t"], c["mode"]) for c in changes] == [(4.0, "REDUCED"), (5.0, "STOP")]
    assert is_subsequence(("NORMAL", "STOP"), ["NORMAL", "REDUCED", "STOP"])
    assert not is_subsequence(("NORMAL", "STOP", "NORMAL"), ["NORMAL", "REDUCED", "STOP"])
    assert not is_subsequence(("STOP", "NORMAL"), ["NORMAL", "STOP"])


# -- productivity and the two-field baseline -------------------------------------------------------------------------

def worked_log(path, duration_s: float, *, freeze_at: float | None = None, slider: float = 1.0) -> np.ndarray:
    """The UR emulator's log of the arm doing its work as the motion model does it with nobody in the cell (the
    baseline module's own simulation, from home, heading for the far end), at `slider`, frozen still from
    `freeze_at` on. Returns the logged q."""
    stamps = np.arange(int(duration_s / PERIOD_S)) * PERIOD_S
    set_slider = (lambda k, arm: setattr(arm, "speed_fraction", slider)) if slider != 1.0 else None
    q, fractions = simulate(UR10E, waypoints(UR10E), np.array(home(UR10E)), np.zeros(6), stamps, set_slider)
    if freeze_at is not None:
        q[stamps >= freeze_at] = q[np.searchsorted(stamps, freeze_at) - 1]
    qd = np.vstack([np.zeros((1, 6)), np.diff(q, axis=0) / PERIOD_S])      # it starts at rest
    write_lines(path, [{"t": T0 + tau, "event": "state", "timestamp": tau, "q": q[k].tolist(), "qd": qd[k].tolist(),
                        "safety_mode": 1, "speed_fraction": 0.0 if freeze_at is not None and tau >= freeze_at
                        else float(fractions[k])} for k, tau in enumerate(stamps)])
    return q


def standing_at(tmp_path, distance_m: float | None, duration_s: float = 4.0, *, walk_off_at: float | None = None):
    """A recording of one person standing `distance_m` ahead of the working area's footprint in front of slot 0
    (nobody when None), walking off out of reach at `walk_off_at`."""
    people = []
    if distance_m is not None:
        start = (footprint_edge() + distance_m + 0.12, 0.0)                      # the shanks' radius and spread
        legs = [(start, 0.0, walk_off_at)] if walk_off_at is not None else [(start, 0.0, duration_s + 1.0)]
        if walk_off_at is not None:
            legs.append(((12.0, 0.0), 9.0, 0.0))
        people.append(Person(Route(start, legs), id=0))
    return recording(tmp_path, duration_s=duration_s, people=people)


def footprint_edge() -> float:
    """The working area's footprint's far end on +x (m from the base)."""
    return float(np.max(np.hypot(*JUDGE.baseline.area[0][:, :2].T)))


def test_the_scanner_fields_are_s_p_at_reduced_speed_and_the_slowdown_before_it_by_hand():
    f = size_fields(CONFIG, 0.1)
    # B(0.25 m/s) = 0.25 x 0.399 + 0.5 x 0.25 x 0.125
    assert f.protective_m == pytest.approx(1.6 * 0.624 + 0.25 * 0.1 + 0.115375 + 0.85 + 0.1 + 0.05)
    # S_p(full) = 1.6 x 0.624 + 1.0 x 0.1 + B(1 m/s) 0.274 + 0.85 + 0.1 + 0.05 = 2.3724 m is not enough: a person at
    # 1.6 m/s crosses it in T_r 0.1 s + the ramp from 1.0 to 0.25 (0.375 s) before the arm is at the reduced speed
    assert f.warning_m == pytest.approx(f.protective_m + 1.6 * (0.1 + 0.375))
    assert f.warning_m > 1.6 * 0.624 + 1.0 * 0.1 + 0.274 + 0.85 + 0.1 + 0.05
    assert f.reduced_fraction == pytest.approx(0.25)


def test_an_arm_working_as_with_nobody_in_the_cell_is_fully_productive(tmp_path):
    worked_log(tmp_path / "ur.jsonl", 4.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    p = JUDGE.judge(standing_at(tmp_path, None)).productivity
    assert p.path == pytest.approx(1.0, abs=1e-9) and p.two_field_baseline == pytest.approx(1.0, abs=1e-9)
    assert p.nominal_rad > 4.0 * 0.3 and p.path_stopped_s == 0.0 and p.two_field.stopped_s == 0.0
    assert p.fair_scanner == pytest.approx(1.0, abs=1e-9) and p.fair.violations == 0


def test_work_stops_counting_when_the_arm_stands_still(tmp_path):
    q = worked_log(tmp_path / "ur.jsonl", 4.0, freeze_at=1.5)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    p = JUDGE.judge(standing_at(tmp_path, None)).productivity
    full = worked_log(tmp_path / "full.jsonl", 4.0)
    assert p.path == pytest.approx(work_done_rad(q) / work_done_rad(full), rel=1e-9)
    assert p.path == pytest.approx(work_done_rad(full[:int(np.ceil(1.5 / PERIOD_S))]) / work_done_rad(full), rel=1e-9)
    assert p.path_stopped_s == pytest.approx(4.0 - 1.5, abs=2 * PERIOD_S)


def test_half_the_slider_does_about_half_the_work(tmp_path):
    worked_log(tmp_path / "ur.jsonl", 6.0, slider=0.5)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    p = JUDGE.judge(standing_at(tmp_path, None, 6.0)).productivity
    assert 0.5 < p.path < 0.56            # the slider ramps down from 1.0 over its first 0.25 s


def test_the_baseline_slows_in_its_warning_field_and_stops_in_its_protective_field(tmp_path):
    worked_log(tmp_path / "ur.jsonl", 6.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    f = size_fields(CONFIG, JUDGE.reaction_budget_s([]))
    far = JUDGE.judge(standing_at(tmp_path, f.warning_m + 0.3, 6.0)).productivity
    assert far.two_field_baseline == pytest.approx(1.0, abs=1e-9)
    warned = JUDGE.judge(standing_at(tmp_path, (f.warning_m + f.protective_m) / 2, 6.0)).productivity
    assert 0.25 < warned.two_field_baseline < 0.32 and warned.two_field.stopped_s == 0.0
    assert np.all(warned.two_field.fraction[1:] == pytest.approx(0.25))
    stopped = JUDGE.judge(standing_at(tmp_path, f.protective_m - 0.3, 6.0)).productivity
    assert stopped.two_field_baseline < 0.05 and stopped.two_field.stopped_s > 5.9
    assert stopped.path == pytest.approx(1.0, abs=1e-9)        # the arm in the log kept working


def test_the_baselines_protective_stop_costs_the_unlock_delay(tmp_path):
    worked_log(tmp_path / "ur.jsonl", 8.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    f = size_fields(CONFIG, JUDGE.reaction_budget_s([]))
    p = JUDGE.judge(standing_at(tmp_path, f.protective_m - 0.3, 8.0, walk_off_at=0.5)).productivity
    # stopped at once, the person gone by 1 s, the unlock only 5 s after the stop: then back to work
    assert 5.0 - 0.1 < p.two_field.stopped_s < 5.0 + 0.3
    assert 0.3 < p.two_field_baseline < 0.45


def test_on_the_can_channel_alone_the_baselines_stop_resets_as_soon_as_the_field_is_clear(tmp_path):
    """Wired as the path's CAN stops are, to the Safeguard Stop input with automatic reset: no 5 s unlock."""
    can = replace(CONFIG, stop=replace(CONFIG.stop, channel="can"))
    judge = Judge(BOARD, UR10E, can, radar_figures(BOARD, can))
    worked_log(tmp_path / "ur.jsonl", 8.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    f = size_fields(can, judge.reaction_budget_s([]))
    p = judge.judge(standing_at(tmp_path, f.protective_m - 0.3, 8.0, walk_off_at=0.5)).productivity
    # stopped at once, the shanks out of the protective field about 0.2 s after the walk-off, seen T_r later
    assert 0.5 < p.two_field.stopped_s < 1.2
    assert p.two_field_baseline > 0.75
    assert JUDGE.judge(standing_at(tmp_path, f.protective_m - 0.3, 8.0, walk_off_at=0.5)).productivity \
        .two_field.stopped_s > 4.9                                   # the same walk, stops on RTDE: the unlock


def walking_in(tmp_path, speed_mps: float, duration_s: float = 6.0):
    """A recording of one person walking at `speed_mps` from 6 m ahead of the working area's footprint in front of
    slot 0 up to 0.3 m from it, and standing there."""
    edge = footprint_edge()
    route = Route((edge + 6.0, 0.0), [((edge + 0.3, 0.0), speed_mps, duration_s)])
    return recording(tmp_path, duration_s=duration_s, people=[Person(route, id=0)])


def test_the_baselines_own_arm_is_judged_by_the_same_truth(tmp_path):
    """Its scanner is sized for ISO 13855's K = 1.6 m/s: a walker meets a stopped arm, a runner a moving one."""
    worked_log(tmp_path / "ur.jsonl", 6.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    walker = JUDGE.judge(walking_in(tmp_path, 1.2)).productivity
    runner = JUDGE.judge(walking_in(tmp_path, 3.0)).productivity
    assert walker.two_field.stops and runner.two_field.stops
    assert walker.two_field.violations == 0
    assert runner.two_field.violations > 0


def test_the_fair_scanners_fields_are_sized_with_its_own_response_time_and_reach_by_hand():
    """T_r = the datasheet's 62 ms + the robot's 8 ms input reaction, C = 1200 - 0.4 x 300 mm = 1.08 m."""
    fair = fair_scanner(CONFIG, automatic_reset=False)
    assert fair.response_s == pytest.approx(0.070) and fair.reach_m == pytest.approx(1.08)
    f = size_fields(CONFIG, 0.5, fair)                     # the ring's T_r does not enter
    # T_s(0.25 m/s) = 0.524 s, B(0.25 m/s) = 0.115375 m (the two-field test above)
    assert f.protective_m == pytest.approx(1.6 * (0.070 + 0.524) + 0.25 * 0.070 + 0.115375 + 1.08 + 0.1 + 0.05)
    assert f.warning_m == pytest.approx(max(1.6 * (0.070 + 0.524) + 1.0 * 0.070 + 0.274 + 1.08 + 0.15,
                                            f.protective_m + 1.6 * (0.070 + 0.375)), abs=1e-3)
    assert (f.t_r_s, f.c_m) == (pytest.approx(0.070), pytest.approx(1.08))


@pytest.mark.parametrize(("plane_mm", "reach_m"), [(0.0, 1.2), (300.0, 1.08), (875.0, 0.85), (1000.0, 0.85)])
def test_the_fair_scanners_reach_follows_its_scan_plane_and_never_falls_below_850_mm(plane_mm, reach_m):
    assert replace(CONFIG.baseline, scan_plane_mm=plane_mm).reach_m == pytest.approx(reach_m)


def test_a_slower_scanner_in_the_safety_config_gets_larger_fields(tmp_path):
    (tmp_path / "slow.toml").write_text("[baseline]\nscanner_response_ms = 120.0\n")
    slow = load_safety_config(tmp_path / "slow.toml")
    quick, late = (size_fields(c, 0.2, fair_scanner(c, automatic_reset=False)) for c in (CONFIG, slow))
    assert late.protective_m - quick.protective_m == pytest.approx((1.6 + 0.25) * 0.058)


def test_the_fair_scanner_earns_nothing_where_its_own_arm_breaks_s_p(tmp_path):
    """A runner at 3 m/s is faster than the K its fields assume: its arm is judged too close, and its work counts as 0
    (kept as it was, and said); a walker's does not."""
    worked_log(tmp_path / "ur.jsonl", 6.0)
    decision_log(tmp_path / "decisions.jsonl", [(-0.5, "NORMAL", "clear")])
    walker = JUDGE.judge(walking_in(tmp_path, 1.2)).productivity
    runner = JUDGE.judge(walking_in(tmp_path, 3.0)).productivity
    assert walker.fair.stops and walker.fair.violations == 0 and walker.fair_scanner == walker.fair.productivity > 0
    assert runner.fair.violations > 0 and runner.fair.productivity > 0 and runner.fair_scanner == 0.0
    assert runner.as_dict()["fair_scanner"] == 0.0 and runner.fair.as_dict()["credited"] == 0.0
