"""Every scenario of the catalog, played in the shared emulated world and judged from ground truth.

Each test asserts what the catalog promises (no violation against the scene's truth and the UR emulator's logged
arm, the expected modes from the decision log, each fault's safe state within its deadline) and what is particular
to its scenario. The last test blinds the path on purpose: the judge must then find violations.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from fixtures.waits import machine_load, wait_for
from hil.safety.config import safety_config_from_text
from hil.scenarios import logs
from hil.scenarios.campaign import Play
from hil.scenarios.catalog import SCENARIOS
from hil.scenarios.ghosts import ghost_figures
from hil.scenarios.judge import MOVING_MPS
from hil.scenarios.latency import summary_ms
from hil.scenarios.report import Outcome, as_json, summary
from hil.scenarios.run import play

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("world")]

STOP_LATENCIES: list = []
#: (scenario, path, two-field baseline, min true separation, S_p there, path stopped s, baseline stopped s): the
#: figures, printed by the last test (measured, not asserted: docs/measurements/ssm-productivity.md)
PRODUCTIVITY: list = []


#: How far the path's work may exceed the simulated nominal run's (see `played`).
NOMINAL_TOLERANCE = 0.05


def _stopped_at_once_for_a_person(modes: list[dict]) -> str | None:
    """The reason of a first mode change that went from NORMAL straight to a stop for a person, else None."""
    first = modes[0] if modes else None
    return first["reason"] if first is not None and first["mode"] == "STOP" and "person" in first["reason"] else None


def played(world, judge, name: str, **options) -> Outcome:
    """Play `name`, print its summary, and assert what every scenario promises."""
    outcome = play(world, SCENARIOS[name], judge=judge, **options)
    STOP_LATENCIES.extend(outcome.latencies)
    v = outcome.verdict
    print("\n" + summary(outcome))
    print(f"ghosts and thin frames: {ghost_figures(outcome.recording).as_dict()}")
    assert v.states > 100, "the UR emulator logged no arm states in the window"
    assert v.mode_at_start == "NORMAL"
    assert not v.violations, "; ".join(v.problems())
    # The safety responses a scenario expects must show (a stop, a slowdown, a stop that holds to the end); the way
    # back up is the speed choice's, whose timing varies from run to run, and is printed, not asserted.
    seen = [v.mode_at_start] + [m["mode"] for m in v.modes]
    for mode in set(v.expected_modes) - {"NORMAL"}:
        if mode == "REDUCED" and mode not in seen and (at_once := _stopped_at_once_for_a_person(v.modes)):
            # Stopping at once is safe, and the estimate may call for it: from full speed every slower fraction
            # owes about the same S_p (the slider's ramp, not the new fraction, sets the speed at the next
            # decision), so a separation that falls below it leaves only the stop. A productivity matter,
            # printed; a path that skips the slowdown for anything else fails.
            print(f"{name}: no REDUCED: the path stopped at once for a person ({at_once})")
            continue
        assert mode in seen, f"{name}: no {mode} in {' -> '.join(seen)}; " + "; ".join(v.problems())
    if v.final_mode == "STOP":
        assert seen[-1] == "STOP", f"{name}: the stop did not hold to the end ({' -> '.join(seen)})"
    assert v.fail_safe, "; ".join(v.problems())
    for lat in outcome.latencies:
        assert lat.last_byte_t < lat.decided_t < lat.arrived_t
    p = v.productivity
    # The nominal run (nobody in the cell) is simulated from the logged start state; the emulated arm, whose
    # controller periods jitter with the machine, may do a little more work than that simulation (1.009 seen).
    assert p is not None and 0.0 <= p.path <= 1.0 + NOMINAL_TOLERANCE
    assert all(0.0 <= run.credited <= run.productivity <= 1.0 + 1e-6 for run in p.scanners)
    PRODUCTIVITY.append((name, p.path, p.fair_scanner, p.two_field_baseline, v.min_separation_m, v.s_p_at_min_m,
                         p.path_stopped_s, p.fair.stopped_s))
    return outcome


def window_decisions(outcome: Outcome) -> list[dict]:
    rec = outcome.recording
    return logs.decisions(rec.decision_log, rec.t0, rec.t_end)


def first_stop(outcome: Outcome) -> dict:
    """The first decision that stopped the arm: a protective stop or the slider scaled to 0."""
    return next(r for r in window_decisions(outcome) if r["mode"] == "STOP")


def person_stop(outcome: Outcome) -> dict:
    """The first STOP decision that names a person: a late frame or robot state on a busy host may have stopped the
    arm for a fault before it (safe, and not what the scenario is about)."""
    stop = next((r for r in window_decisions(outcome) if r["mode"] == "STOP" and "person at" in r["reason"]
                 and r["inputs"].get("persons")), None)
    assert stop is not None, "no stop for the person: " + "; ".join(m["reason"] for m in outcome.verdict.modes)
    return stop


def test_approach_and_leave(world, judge):
    outcome = played(world, judge, "approach_leave")      # the picture: tests/scenarios/test_demo.py
    stop = person_stop(outcome)
    if not outcome.verdict.stop_issued:                   # the slider's ramp kept S_p: nothing to unlock
        rec = outcome.recording
        assert "speed scaled to 0" in stop["reason"]
        assert not logs.ur_events(rec.ur_log, rec.t0, rec.t_end, "command", name="unlock protective stop")
    # `hil demo --json`'s document, exactly the issue's shape
    doc = json.loads(json.dumps(as_json(outcome)))
    assert list(doc) == ["scenario", "radars", "frames", "violations", "stop_issued", "fail_safe",
                         "min_separation_m", "stop_latency_ms", "stop_channel", "stop_latency_by_channel_ms", "modes",
                         "productivity", "baseline_violations", "scanners", "report", "realtime"]
    assert doc["stop_channel"] == world.config.stop.channel
    assert doc["scenario"] == "approach_leave" and doc["radars"] == 6 and doc["violations"] == 0
    assert set(doc["frames"]) == {str(s) for s in range(6)} and min(doc["frames"].values()) > 50
    assert doc["fail_safe"] is True
    assert 0 < doc["min_separation_m"] < 2.0
    assert set(doc["stop_latency_ms"]) == {"p50", "p99", "max"}
    assert all(set(m) == {"t", "mode", "reason"} for m in doc["modes"])
    # printed; docs/measurements/ssm-productivity.md
    assert set(doc["productivity"]) == {"path", "fair_scanner", "two_field_baseline"}
    p = outcome.verdict.productivity
    assert doc["baseline_violations"] == p.two_field.violations >= 0
    assert {k: d["violations"] for k, d in doc["scanners"].items()} == {"fair": p.fair.violations,
                                                                         "two_field": p.two_field.violations}
    assert doc["scanners"]["fair"]["fields"]["c_m"] == pytest.approx(1.08)
    row = Play.of(outcome, 1)                              # its row in `hil demo --catalog`
    assert (row.path, row.fair_scanner, row.two_field_baseline) == (p.path, p.fair_scanner, p.two_field_baseline)
    assert row.passed and row.violations == 0
    assert doc["report"] is None                           # no picture asked for


def test_straight_pass_by_at_1_m(world, judge):
    outcome = played(world, judge, "pass_by_1m")
    slots = {p["slot"] for r in window_decisions(outcome) for p in r["inputs"].get("persons", [])}
    assert len(slots) >= 3, f"the walk across the ring is seen by one module after another, got slots {slots}"


@pytest.mark.long       # the moving walker's cover: approach_leave, pass_by_1m and two_people in make test
def test_double_figure_eight(world, judge):
    outcome = played(world, judge, "figure_eight")
    rec = outcome.recording
    assert rec.t_end - rec.t0 >= 10.0 + 2.0, "a whole 10 s lap after walking in"


def test_a_person_standing_still_keeps_the_arm_stopped(world, judge):
    outcome = played(world, judge, "standing")
    rec, v = outcome.recording, outcome.verdict
    stop = first_stop(outcome)
    if any(c["kind"] == "protective_stop" for c in stop["commands"]):   # a slider stop has no unlock to wait for
        assert rec.t_end - stop["t"] > world.config.modes.unlock_delay_s, "the stand outlasts the unlock delay"
    assert not logs.ur_events(rec.ur_log, rec.t0, rec.t_end, "command", name="unlock protective stop")
    person = rec.scene.people_at(rec.t_end - rec.t0)[0]
    assert np.hypot(*person.velocity[:2]) < 0.05, "standing still at the end"
    assert v.timeline is not None and v.timeline.arm_speed_mps[-50:].max() <= 0.05


def test_two_people(world, judge):
    outcome = played(world, judge, "two_people")
    rec, v = outcome.recording, outcome.verdict
    assert max(len(r["inputs"].get("persons", [])) for r in window_decisions(outcome)) >= 2
    stopped = next(m["t"] for m in v.modes if m["mode"] == "STOP")
    resume = next((m for m in v.modes if m["mode"] == "NORMAL" and m["t"] > stopped), None)
    if resume is not None:                      # full speed again (a slowdown may come while they are farther)
        first, second = rec.scene.people_at(resume["t"])
        assert np.hypot(*second.centre[:2]) > 3.5, "the arm resumed full speed only after the second person left"


def test_a_person_faster_than_2_m_s(world, judge):
    outcome = played(world, judge, "fast_approach")
    stop = person_stop(outcome)
    v_h = max(p["s_p"]["v_h_mps"] for p in stop["inputs"]["persons"])
    assert v_h > 2.0, "the measured approach speed, above ISO 13855's 1.6 m/s, went into S_p"


def test_radar_loss_in_the_persons_sector(world, judge):
    outcome = played(world, judge, "radar_loss")
    v = outcome.verdict
    assert any("slot 1 lost" in r["reason"] for r in window_decisions(outcome) if r["mode"] == "REDUCED")
    # The person stops the arm, or holds it stopped when a late frame on this busy host stopped it first (a
    # neighbour's frame 64 ms late counted as two adjacent radars lost once): either way seen by slot 1's neighbours.
    by_person = [r for r in window_decisions(outcome) if r["mode"] == "STOP" and "person at" in r["reason"]
                 and "persons" in r["inputs"]]                  # assessed: not a tick that only kicked
    assert by_person, ("the neighbours of the lost module saw the person and stopped the arm; the stops: "
                       + "; ".join(m["reason"] for m in v.modes if m["mode"] == "STOP"))
    assert all(p["slot"] != 1 for r in by_person for p in r["inputs"]["persons"])


def test_a_data_stall(world, judge):
    outcome = played(world, judge, "data_stall")
    stop = first_stop(outcome)
    assert "lost" in stop["reason"] or "stale" in stop["reason"]


def test_a_garbage_burst(world, judge):
    before = world.decoders[0].counters.rejected_total
    outcome = played(world, judge, "garbage_burst")
    assert world.decoders[0].counters.rejected_total - before >= world.config.radar.reject_burst_count
    assert any("rejected frames" in r["reason"] for r in window_decisions(outcome) if r["mode"] == "STOP")
    assert outcome.recording.frames[0] > 50, "the decoder recovered at the next intact frame"


def test_robot_link_loss(world, judge):
    outcome = played(world, judge, "robot_link_loss")
    rec, v = outcome.recording, outcome.verdict
    assert "robot state stale" in next(m for m in v.modes if m["mode"] == "STOP")["reason"]
    dropped = rec.faults[0].t
    # On RTDE alone the link is back within the scenario; with a CAN stop the arm is in Safeguard Stop meanwhile,
    # and ur_rtde's own reconnect of the control interface first waits out its 5 s for a script that cannot start
    wait_for(lambda: any(e.t > dropped and e.kind in ("connected", "reconnected") for e in world.link.events()),
             20.0, "the link to connect again after the drop")


#: What the path stops for when its own host is late (the robot state it last read gone stale, a decision past its
#: deadline): the right response, and nothing the sensor did; on a loaded machine it comes and goes with the load
HOST_LATE = ("robot state stale", "overran its")


def test_a_starved_path_is_stopped_by_the_watchdog_before_it_runs_again(world, judge):
    """The path stops deciding for 0.5 s: nothing it sends may keep the arm moving (the world's own speedJ stream
    included), so the controller's watchdog, and on CAN the module's SCT, stop the arm while the path is still
    stalled; the path's own stop comes after, for what it finds when it runs again (the frames' overrun, or the
    robot state it last read, gone stale meanwhile)."""
    outcome = played(world, judge, "starved_path")
    v = outcome.verdict
    stall_ends = v.faults[0].injected_t + SCENARIOS["starved_path"].faults[0].params["seconds"]
    first_t, first = v.stops[0]
    assert first in ("program stopped (watchdog)", logs.SAFEGUARD_STOP) and first_t < stall_ends, \
        f"the first stop at the controller came at {first_t:.2f} s ({first!r}), the stall ended at " \
        f"{stall_ends:.2f} s: {v.stops}"
    reason = first_stop(outcome)["reason"]
    assert any(late in reason for late in HOST_LATE), reason


def test_nobody_in_the_cell_never_slows_or_stops_the_arm(world, judge):
    """The realistic sensor's clutter residue, wall band, near-field leakage and CFAR false alarms, with nobody
    there: no stop and no slowdown for nobody, and the arm at full speed throughout (but for a stop the host's own
    lateness called: at load 6.5-7 a robot state came 101 ms old once)."""
    outcome = played(world, judge, "empty_cell")
    figures = ghost_figures(outcome.recording)
    assert figures.stops_for_nobody == 0 and figures.slowdowns_for_nobody == 0, figures
    modes = outcome.verdict.modes
    host_late = [m for m in modes if any(r in m["reason"] for r in HOST_LATE)]
    for_the_scene = [m for m in modes if m["mode"] != "NORMAL" and m not in host_late]
    assert for_the_scene == [] and (host_late or not modes), modes
    if host_late:
        print(f"empty_cell: the host's own lateness stopped the arm ({machine_load()}): {host_late}")


@pytest.mark.long       # a cell's everyday scenes, for the productivity figures more than for a new safety response
@pytest.mark.parametrize("name", ["bench_worker", "pass_by_2m", "door_to_bench", "walk_away"])
def test_a_working_cell(world, judge, name):
    outcome = played(world, judge, name)
    p = outcome.verdict.productivity
    print(f"{name}: productivity path {p.path:.3f}, fair scanner {p.fair_scanner:.3f}, two-field scanner "
          f"{p.two_field_baseline:.3f}; stopped path {p.path_stopped_s:.1f} s, fair scanner {p.fair.stopped_s:.1f} s")


#: The restart scenes beyond the shortest cost the world group more than make test can afford (each ~10-20 s with
#: its settling): `make test-restart` plays them, and `make test-all`.
LONG_RESTART = pytest.mark.long


def _lenient_violations(judge, recording) -> int:
    """The violations a lenient judge finds (at rest under 0.05 m/s, the braking credit kept while the arm
    re-accelerates): the figure the restart scenes are compared by."""
    from hil.scenarios import judge as strictness
    saved = strictness.MOVING_MPS, strictness.resumed_after
    strictness.MOVING_MPS, strictness.resumed_after = 0.05, lambda t, speed, arrival: None
    try:
        return len(judge.judge(recording).violations)
    finally:
        strictness.MOVING_MPS, strictness.resumed_after = saved


@pytest.mark.parametrize("name", ["still_3s",
                                  pytest.param("still_and_walker", marks=LONG_RESTART),
                                  pytest.param("still_3s_breathing", marks=LONG_RESTART),
                                  pytest.param("still_10s", marks=LONG_RESTART),
                                  pytest.param("still_10s_breathing", marks=LONG_RESTART),
                                  pytest.param("still_slow_step", marks=LONG_RESTART)])
def test_a_person_lost_near_the_arm_is_held_until_evidence_clears_them(world, judge, name):
    """A person standing still near the arm for longer than any memory: while they stand (and until they are seen
    again) the arm never leaves STOP; every clearance names its evidence."""
    outcome = played(world, judge, name)
    rec, v = outcome.recording, outcome.verdict
    records = window_decisions(outcome)
    still = rec.scene.people[0]
    standing = [r for r in records if r["t"] - rec.t0 > 4.0 and still.path.at(r["t"] - rec.t0).speed_mps == 0.0]
    assert standing and all(r["mode"] == "STOP" for r in standing), \
        f"{name}: the arm left STOP while the person stood still: " + "; ".join(
            f"{r['t'] - rec.t0:.2f} s {r['mode']} {r['reason']}" for r in standing if r["mode"] != "STOP")[:600]
    held = [r for r in records if r["inputs"].get("interlock", {}).get("held")]
    cleared = {(c["lost_at"], c["evidence"], c["cleared_at"]) for r in records
               for c in r["inputs"].get("interlock", {}).get("cleared", []) if c["cleared_at"] >= rec.t0}
    p = v.productivity
    print(f"{name}: violations strict {len(v.violations)}, lenient judge {_lenient_violations(judge, rec)}; "
          f"stopped path {p.path_stopped_s:.1f} s, fair scanner {p.fair.stopped_s:.1f} s; productivity path "
          f"{p.path:.3f}, fair scanner {p.fair_scanner:.3f}; held in {len(held)} decisions from "
          f"{(held[0]['t'] - rec.t0) if held else float('nan'):.2f} s; cleared: "
          + (", ".join(f"{evidence} at {at - rec.t0:.2f} s (lost at {lost - rec.t0:.2f} s)"
                       for lost, evidence, at in sorted(cleared)) or "not in the window"))
    if name == "still_and_walker":
        assert held and held[-1]["mode"] == "STOP", "the still person is held to the end"


def test_the_judge_finds_the_violations_of_a_blinded_path(world, judge):
    """Blind the path on purpose (it ignores every point beyond 1 cm, and a busy host's late frames and robot states
    stay within limits ten times the defaults): the arm keeps working while the person walks up to it, and the
    ground truth must say so."""
    blind = safety_config_from_text("[radar]\nmax_range_m = 0.01\nlost_after_periods = 15\n\n"
                                    "[robot]\nstate_max_age_s = 1.0\n\n[reaction]\ndeadline_ms = 1000\n\n"
                                    "[speed]\ndetection_range_m = 12.0\n", "blind.toml")
    world.restart_path(blind, log_name="blinded")
    try:
        walk_in = dataclasses.replace(SCENARIOS["approach_leave"], duration_s=3.0)
        outcome = play(world, walk_in, judge=judge)
    finally:
        world.restart_path(judge.config, log_name="decisions-after-blind")
    v = outcome.verdict
    print("\n" + summary(outcome))
    stops = [r["reason"] for r in logs.decisions(outcome.recording.decision_log, outcome.recording.t0,
                                                 outcome.recording.t_end) if r["mode"] == "STOP"]
    assert not any("person" in reason for reason in stops), stops
    assert len(v.violations) > 10
    worst = max(v.violations, key=lambda x: x.deficit_m)
    # moving, as the judge counts it: the worst deficit can fall where the arm slows to turn at a waypoint
    assert worst.separation_m < worst.s_p_m and worst.arm_speed_mps > MOVING_MPS
    assert not v.passed
    latency = summary_ms(STOP_LATENCIES)
    if latency["n"]:
        print(f"\nstop latency over the scenario stops: p50 {latency['p50']:.1f} ms, p99 {latency['p99']:.1f} ms, "
              f"max {latency['max']:.1f} ms ({latency['n']} stops)")
    assert math.isfinite(v.min_separation_m)
    print("\nscenario           path  fair scanner  two-field  min sep  S_p there  stopped: path  fair scanner")
    for row in PRODUCTIVITY:
        print(f"{row[0]:<17} {row[1]:5.2f}  {row[2]:12.2f}  {row[3]:9.2f}  {row[4]:6.2f} m  {row[5]:7.2f} m  "
              f"{row[6]:11.1f} s  {row[7]:10.1f} s")
