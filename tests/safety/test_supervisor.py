"""The supervisor: every mode transition and fail-safe rule, on synthetic frames and robot states."""

from __future__ import annotations

import numpy as np
import pytest

from hil.coverage import azimuth_coverage
from hil.robot.modes import SafetyMode
from hil.safety.commands import CommandKind, Decision, Mode
from hil.safety.config import load_safety_config, safety_config_from_text
from hil.safety.supervisor import RESET_GRACE_S, Supervisor
from hil.safety.transitions import Timers
from tests.safety.ring import (
    FIGURES,
    FRAME_PERIOD_S,
    HOME_Q,
    RingDriver,
    commanded,
    frame,
    make_supervisor,
    modes,
    robot_state,
)

CONFIG = load_safety_config()
M = CONFIG.modes
P = CONFIG.person
FLANGE_HEIGHT = 0.7
KICK_S = 1.0 / (3 * CONFIG.robot.watchdog_hz)


def walking(start_x: float, speed_mps: float, t0: float, stop_x: float | None = None):
    """A person on the line y = -0.17 at the flange's height, walking along x (toward the arm when speed > 0)."""
    def person(t):
        x = start_x + speed_mps * max(0.0, t - t0)
        if stop_x is not None:
            x = min(x, stop_x) if speed_mps > 0 else max(x, stop_x)
        return np.array([x, -0.17, FLANGE_HEIGHT]), np.array([speed_mps, 0.0, 0.0])
    return person


def standing(x: float):
    return lambda t: (np.array([x, -0.17, FLANGE_HEIGHT]), np.zeros(3))


def walks_out(driver: RingDriver, x: float = -1.5) -> None:
    """The person at `x` walks straight out of the ring's range at 3 m/s, seen all the way (a person who vanishes
    close by is held by the restart interlock)."""
    driver.person = walking(x, -3.0, driver.t)


REDUCED_X = -3.85      # a person walking in and standing here leaves the arm at a reduced speed


def approach_and_stand(driver: RingDriver, x: float = REDUCED_X) -> list:
    driver.person = walking(-6.5, 1.0, driver.t, stop_x=x)
    return driver.run(abs(x + 6.5) + 0.3 + M.raise_hold_s)


def running_driver(**kw) -> RingDriver:
    """A driver past start-up: every radar has reported and the arm runs at full speed."""
    driver = RingDriver(make_supervisor(kw.pop("config", None)), **kw)
    driver.run(M.clear_hold_s + 0.3)
    assert driver.supervisor.mode is Mode.NORMAL
    return driver


def test_start_arms_the_watchdog_and_holds_the_arm():
    sup = make_supervisor()
    d = sup.start(10.0)
    assert d.mode is Mode.STOP and d.speed_fraction == 0.0
    kinds = [c.kind for c in d.commands]
    assert kinds == [CommandKind.SET_WATCHDOG, CommandKind.SET_SPEED_FRACTION, CommandKind.KICK_WATCHDOG]
    assert d.commands[0].value == CONFIG.robot.watchdog_hz and d.commands[1].value == 0.0


def test_events_before_start_are_refused():
    with pytest.raises(RuntimeError, match="start"):
        make_supervisor().on_tick(1.0)


def test_figures_are_needed_for_every_slot():
    sup = make_supervisor()
    with pytest.raises(ValueError, match="slots \\[5\\]"):
        Supervisor(sup.board, sup.arm, CONFIG, {s: FIGURES for s in range(5)})


def test_a_supervisor_for_the_board_takes_each_slots_figures_from_its_cfg():
    sup = make_supervisor()
    real = Supervisor.for_board(sup.board, sup.arm)
    assert set(real.radars) == set(range(6))
    assert 0.02 < real.frame_period_s <= 0.1


def test_held_until_every_radar_and_the_robot_report_then_normal_after_the_clear_hold():
    driver = RingDriver(make_supervisor())
    decisions = driver.run(M.clear_hold_s + 0.5)
    assert modes(decisions) == ["STOP", "NORMAL"]
    first_full = next(d for d in decisions if not d.inputs.get("lost", [0]))
    released = next(d for d in decisions if d.mode is Mode.NORMAL)
    assert released.t - first_full.t == pytest.approx(M.clear_hold_s, abs=0.02)
    assert commanded(decisions, CommandKind.SET_SPEED_FRACTION) == [(released.t, 1.0)]
    assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)
    assert not commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)     # nothing to unlock after a hold
    assert "waiting" in next(d for d in decisions if d.mode is Mode.STOP and d.t > first_full.t).reason


def test_an_approaching_person_slows_then_stops_the_arm_by_the_slider_before_the_separation_falls_below_s_p():
    driver = running_driver()
    driver.person = walking(-6.5, 1.0, driver.t)
    decisions = driver.run(5.0)
    assert modes(decisions)[:3] == ["NORMAL", "REDUCED", "STOP"]
    speeds = [v for _, v in commanded(decisions, CommandKind.SET_SPEED_FRACTION)]
    assert speeds[:-1] == sorted(speeds[:-1], reverse=True) and len(speeds) > 3 and speeds[-1] == 0.0
    assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)        # the slider's ramp kept S_p
    stop = next(d for d in decisions if d.mode is Mode.STOP)
    assert "speed scaled to 0" in stop.reason and "person at" in stop.reason
    # while the arm was allowed to move, every person was beyond S_p at its speed
    for d in decisions:
        if d.mode is not Mode.STOP and d.event == "frame":
            for p in d.inputs["persons"]:
                assert p["separation_m"] > p["s_p"]["s_p_m"]
    sp = stop.inputs["persons"][0]
    assert sp["separation_m"] > sp["s_p"]["s_p_m"]                   # stopped before it fell below S_p


def test_a_person_walking_faster_than_the_slider_can_follow_gets_a_protective_stop():
    driver = running_driver()
    driver.person = walking(-5.0, 3.5, driver.t)
    decisions = driver.run(1.5)
    stops = [d for d in decisions if d.stops]
    assert len(stops) == 1 and "the slider's ramp cannot keep S_p" in stops[0].reason


def test_reduced_speed_shrinks_s_p():
    driver = running_driver()
    decisions = approach_and_stand(driver)
    reduced = [d for d in decisions if d.mode is Mode.REDUCED and d.inputs.get("persons")]
    assert reduced, modes(decisions)
    last = reduced[-1].inputs["persons"][0]
    assert 0.0 < reduced[-1].speed_fraction < 1.0
    full = driver.supervisor.distance.at_speed(
        approach_mps=0.0, separation_m=last["separation_m"], robot_speed_mps=CONFIG.robot.max_speed_mps,
        t_r_s=reduced[-1].inputs["t_r"]["total_s"], z_d_m=last["s_p"]["z_d_m"])
    assert last["s_p"]["s_p_m"] < full.total_m


def test_a_fast_person_raises_v_h_to_the_measured_speed():
    driver = running_driver()
    driver.person = walking(-7.0, 2.6, driver.t)
    decisions = driver.run(1.0)
    seen = [p for d in decisions for p in d.inputs.get("persons", [])]
    assert seen
    assert max(p["s_p"]["v_h_mps"] for p in seen) >= 2.6 - 0.01          # the track's, with its uncertainty
    assert max(p["approach_mps"] for p in seen) == pytest.approx(2.6, abs=0.01)
    assert max(p["track"]["directed_mps"] for p in seen) == pytest.approx(2.6, abs=0.3)


def test_a_person_appearing_inside_s_p_at_full_speed_stops_the_arm_at_once():
    driver = running_driver()
    driver.person = standing(REDUCED_X)
    decisions = driver.run(0.3)
    seen = next(d for d in decisions if d.inputs.get("persons"))
    assert seen.stops


#: The hold the two tests below measure against: long beside a person walking off, whatever the default.
HOLD_S = 0.5
HELD = safety_config_from_text(f"[modes]\nraise_hold_s = {HOLD_S}\n", "<hold>")


def test_speed_drops_at_once_and_rises_only_after_the_raise_hold():
    driver = running_driver(config=HELD)
    decisions = approach_and_stand(driver)
    assert decisions[-1].mode is Mode.REDUCED
    for d in decisions:                   # every frame that allows less speed lowers the slider at once
        if d.event == "frame" and d.mode is Mode.REDUCED and d.inputs["allowed"] >= M.min_speed_fraction:
            assert d.speed_fraction <= d.inputs["allowed"]
    gone_at = driver.t
    driver.person = walking(REDUCED_X, -3.0, driver.t)         # walks off, seen going, out of range in 0.5 s
    decisions = driver.run(HOLD_S + 1.0)
    rise = commanded(decisions, CommandKind.SET_SPEED_FRACTION)
    assert rise and rise[0][1] == 1.0
    assert rise[0][0] - gone_at >= HOLD_S
    assert any("holding" in d.reason for d in decisions)


def test_after_the_first_raise_the_speed_follows_a_person_walking_away():
    driver = running_driver(config=HELD)
    approach_and_stand(driver)
    start, fraction = driver.t, driver.supervisor.speed_fraction
    driver.person = walking(REDUCED_X, -0.3, driver.t)          # backs off slowly: more speed every few frames
    rises = [(t, v) for t, v in commanded(driver.run(2.5), CommandKind.SET_SPEED_FRACTION) if v > fraction]
    assert len(rises) >= 3 and rises[0][0] - start >= HOLD_S
    gaps = np.diff([t for t, _ in rises])
    assert gaps.min() < HOLD_S / 2, f"the rises after the first waited {gaps} s"
    assert all(b > a for (_, a), (_, b) in zip(rises, rises[1:], strict=False))


@pytest.mark.parametrize("hysteresis_m, rises", [(0.3, False), (0.0, True)])
def test_hysteresis_keeps_the_speed_when_the_person_steps_back_a_little(hysteresis_m, rises):
    config = safety_config_from_text(f"[distance]\nhysteresis_m = {hysteresis_m}\n")
    driver = running_driver(config=config)
    approach_and_stand(driver)
    fraction = driver.supervisor.speed_fraction
    assert 0 < fraction < 1
    driver.person = standing(REDUCED_X - 0.1)       # 0.1 m farther: within a 0.3 m hysteresis
    decisions = driver.run(M.raise_hold_s + 0.5)
    assert any(v > fraction for _, v in commanded(decisions, CommandKind.SET_SPEED_FRACTION)) is rises


def stopped_driver(**kw) -> RingDriver:
    driver = running_driver(**kw)
    driver.person = standing(-1.5)
    driver.run(0.3)
    assert driver.supervisor.mode is Mode.STOP and driver.supervisor.protective
    return driver


def test_resume_waits_for_the_clear_hold_and_the_robots_unlock_delay():
    driver = stopped_driver()
    stop_t = next(d.t for d in driver.decisions if d.stops)
    seen = next(d for d in driver.decisions if d.event == "robot")        # the robot reported the stop
    assert seen.inputs["robot"]["safety_mode"] == SafetyMode.PROTECTIVE_STOP
    walks_out(driver)
    decisions = driver.run(7.0)
    unlocks = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert len(unlocks) == 1
    unlock_t = unlocks[0][0]
    assert unlock_t >= driver.supervisor.stop_seen_at + M.unlock_delay_s
    assert unlock_t >= stop_t + M.unlock_delay_s
    assert unlock_t - (driver.supervisor.stop_seen_at + M.unlock_delay_s) < 0.05
    resume = next(d for d in decisions if any(c.kind is CommandKind.UNLOCK_PROTECTIVE_STOP for c in d.commands))
    kinds = [c.kind for c in resume.commands]
    assert kinds.index(CommandKind.SET_SPEED_FRACTION) < kinds.index(CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert resume.mode in (Mode.NORMAL, Mode.REDUCED)
    assert "resume" in resume.reason


def test_a_late_robot_state_joins_the_history_but_does_not_undo_what_the_robot_reported_since():
    driver = running_driver()
    sup, t = driver.supervisor, driver.t
    # a frame's sample state logged from a protective stop the robot has left since (a replay feeds it late)
    assert sup.on_robot_state(robot_state(t + 0.02), t + 0.03) is None
    assert sup.on_robot_state(robot_state(t + 0.01, safety_mode=SafetyMode.PROTECTIVE_STOP), t + 0.03) is None
    assert sup.mode is Mode.NORMAL and not sup.protective and sup.robot.received_at == t + 0.02
    assert [s.received_at for s in sup._history[-2:]] == [t + 0.01, t + 0.02]


def test_no_resume_while_the_person_stays():
    driver = stopped_driver()
    decisions = driver.run(7.0)
    assert modes(decisions) == ["STOP"]
    assert not commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert "zone not clear: person at" in decisions[-1].reason


def test_the_resume_hold_restarts_when_the_person_comes_back():
    # the memory off and the restart interlock off: only the resume hold between a person's frames
    driver = stopped_driver(config=safety_config_from_text("[person]\nvanish_hold_s = 0\n[restart]\ninterlock = false\n"))
    driver.run(M.unlock_delay_s + 0.5)                                     # past the unlock delay, still there
    driver.person = lambda t: None
    driver.run(M.raise_hold_s / 2)
    driver.person = standing(-1.5)                                         # back before the hold ended
    driver.run(0.2)
    back = driver.t
    driver.person = lambda t: None
    decisions = driver.run(M.raise_hold_s + 1.0)
    unlock_t = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)[0][0]
    assert unlock_t - back >= M.raise_hold_s


def test_a_person_who_vanishes_inside_the_zone_holds_the_stop_until_a_reset():
    driver = stopped_driver()
    driver.run(M.unlock_delay_s + 0.5)                                     # past the unlock delay, still there
    driver.person = lambda t: None                                         # stands still: the radars lose them
    gone = driver.t
    decisions = driver.run(P.vanish_hold_s + 10.0)                         # longer than any memory
    assert modes(decisions) == ["STOP"] and not commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    # once every radar's last frame has come without them (a frame period), they are remembered, not seen
    kept = [d for d in decisions if gone + FRAME_PERIOD_S < d.t < gone + P.vanish_hold_s and d.event == "frame"]
    assert kept and all(d.inputs["persons"][0]["unseen_s"] > 0 and "person unseen for" in d.reason for d in kept)
    held = [d for d in decisions if d.t > gone + P.vanish_hold_s + 0.1 and not d.inputs.get("kick_only")]
    assert held and all(d.inputs["persons"][0].get("held") and "restart interlock" in d.reason for d in held)
    assert held[-1].inputs["interlock"]["held"] and held[-1].inputs["persons"][0]["unseen_s"] > 10.0
    reset_t = driver.t
    reset = driver.supervisor.on_reset(reset_t)
    assert reset.inputs["cleared"][0]["evidence"] == "reset"
    decisions = driver.run(M.raise_hold_s + 0.5)
    unlock_t = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)[0][0]
    assert M.raise_hold_s <= unlock_t - reset_t < M.raise_hold_s + 0.1


def test_without_the_interlock_the_memory_alone_lets_the_arm_resume_next_to_a_still_person():
    """`[restart] interlock = false` is the time-based memory: the person standing still unseen is forgotten after
    the vanish hold, and the arm resumes next to them."""
    driver = stopped_driver(config=safety_config_from_text("[restart]\ninterlock = false\n"))
    driver.run(M.unlock_delay_s + 0.5)
    driver.person = lambda t: None
    gone = driver.t
    decisions = driver.run(P.vanish_hold_s + M.raise_hold_s + 0.5)
    unlock_t = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)[0][0]
    assert P.vanish_hold_s + M.raise_hold_s <= unlock_t - gone < P.vanish_hold_s + M.raise_hold_s + 0.1


def test_a_held_person_seen_moving_again_where_they_stood_is_cleared_by_their_track():
    driver = stopped_driver()
    driver.person = lambda t: None
    driver.run(P.vanish_hold_s + 3.0)                                      # held by the interlock
    assert driver.supervisor.assessor.interlock.held
    walks_out(driver, -1.6)                                                # steps off where they stood, seen
    decisions = driver.run(4.0)
    cleared = next(d for d in decisions if d.inputs.get("interlock", {}).get("cleared"))
    assert cleared.inputs["interlock"]["cleared"][-1]["evidence"] == "seen again"
    assert not driver.supervisor.assessor.interlock.held
    assert commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP) and decisions[-1].mode is not Mode.STOP


def test_a_walker_seen_all_along_never_clears_a_person_held_elsewhere():
    """Two people: one stands still close by and is lost; the other walks in behind the robot and away again.
    The walker accounts for their own track, not for the still person: the arm stays stopped."""
    driver = stopped_driver()
    driver.person = lambda t: None
    driver.run(P.vanish_hold_s + 0.5)
    assert len(driver.supervisor.assessor.interlock.held) == 1
    t0 = driver.t
    driver.person = lambda t: (np.array([1.5 + 1.2 * (t - t0), 1.2, FLANGE_HEIGHT]), np.array([1.2, 0.0, 0.0]))
    decisions = driver.run(4.0)
    assert modes(decisions) == ["STOP"] and len(driver.supervisor.assessor.interlock.held) == 1
    assert max(len(d.inputs.get("persons", [])) for d in decisions) >= 2


def test_the_latch_range_is_never_short_of_the_full_speed_s_p():
    short = make_supervisor(safety_config_from_text("[restart]\nlatch_range_m = 2.0\n"))
    assert 2.8 < short.assessor.interlock.latch_range_m < 3.0        # S_p at full speed for a person standing there
    slow_watchdog = make_supervisor(safety_config_from_text("[robot]\nwatchdog_hz = 1\n"))      # T_r over a second
    assert slow_watchdog.assessor.interlock.latch_range_m > 5.0
    assert make_supervisor().assessor.interlock.latch_range_m == CONFIG.restart.latch_range_m


def test_a_reset_clears_nobody_when_resets_are_not_accepted():
    driver = stopped_driver(config=safety_config_from_text("[restart]\nreset = false\n"))
    driver.person = lambda t: None
    driver.run(P.vanish_hold_s + 0.5)
    d = driver.supervisor.on_reset(driver.t)
    assert d.inputs["cleared"] == [] and driver.supervisor.assessor.interlock.held and d.mode is Mode.STOP


def test_a_person_seen_walking_out_needs_only_the_resume_hold():
    driver = stopped_driver()
    driver.run(M.unlock_delay_s + 0.5)
    driver.person = walking(-1.5, -1.5, driver.t)                          # walks away, seen all the way out
    decisions = driver.run(4.0)
    clear_t = next(d.t for d in decisions if "waiting for the zone to stay clear" in d.reason)
    unlock_t = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)[0][0]
    assert M.raise_hold_s <= unlock_t - clear_t < M.raise_hold_s + 0.1


def test_an_unlock_the_robot_refused_is_sent_again():
    driver = stopped_driver()
    walks_out(driver)
    original_apply = driver._apply
    refused = []

    def refuse_first_unlock(decision):
        if any(c.kind is CommandKind.UNLOCK_PROTECTIVE_STOP for c in decision.commands) and not refused:
            refused.append(decision.t)
            driver.decisions.append(decision)              # the robot stays protective-stopped
            return
        original_apply(decision)

    driver._apply = refuse_first_unlock
    decisions = driver.run(8.0)
    unlocks = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert len(unlocks) == 2
    assert unlocks[1][0] - unlocks[0][0] == pytest.approx(1.0, abs=0.02)


def test_a_lost_radar_covered_by_its_neighbours_caps_the_speed():
    driver = running_driver()
    driver.silent = {2}
    silent_at = driver.t
    decisions = driver.run(1.0)
    reduced = next(d for d in decisions if d.mode is Mode.REDUCED)
    assert reduced.speed_fraction == M.degraded_speed_fraction
    assert "slot 2 lost" in reduced.reason and "neighbours cover" in reduced.reason
    assert reduced.t - silent_at <= CONFIG.radar.lost_after_periods * FRAME_PERIOD_S + 0.02
    assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)
    driver.silent = set()
    decisions = driver.run(M.raise_hold_s + 0.5)
    assert decisions[-1].mode is Mode.NORMAL


def test_two_adjacent_radars_lost_stop_the_arm():
    driver = running_driver()
    driver.silent = {4, 5}
    decisions = driver.run(0.5)
    stop = next(d for d in decisions if d.stops)
    assert "adjacent radars lost" in stop.reason


def test_two_opposite_radars_lost_are_still_covered():
    sup = make_supervisor()
    _, counts = azimuth_coverage(sup.board, CONFIG.radar.coverage_range_m, [1, 2, 4, 5])
    assert counts.min() >= 1
    driver = running_driver()
    driver.silent = {0, 3}
    decisions = driver.run(0.6)
    assert decisions[-1].mode is Mode.REDUCED and not commanded(decisions, CommandKind.PROTECTIVE_STOP)


def test_a_lost_radar_whose_sector_is_not_covered_stops_the_arm():
    config = safety_config_from_text("[radar]\ncoverage_range_m = 0.02\n")   # at 2 cm the neighbours leave a gap
    sup = make_supervisor(config)
    _, counts = azimuth_coverage(sup.board, 0.02, [0, 1, 3, 4, 5])
    assert counts.min() == 0
    driver = running_driver(config=config)
    driver.silent = {2}
    decisions = driver.run(0.5)
    stop = next(d for d in decisions if d.stops)
    assert "not covered" in stop.reason


def test_every_radar_stale_stops_the_arm():
    driver = running_driver()
    driver.silent = set(range(6))
    decisions = driver.run(0.5)
    assert any(d.stops for d in decisions)
    assert decisions[-1].reason == "every radar is stale"


def test_a_stale_robot_state_stops_the_arm_at_its_deadline():
    driver = running_driver()
    driver.robot_alive = False
    last_state = driver.t
    decisions = driver.run(0.5)
    stop = next(d for d in decisions if d.stops)
    assert "robot state stale" in stop.reason
    assert stop.t - last_state == pytest.approx(CONFIG.robot.state_max_age_s, abs=driver.step_s + 1e-6)
    driver.robot_alive = True
    decisions = driver.run(M.unlock_delay_s + M.clear_hold_s)
    assert commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert decisions[-1].mode in (Mode.NORMAL, Mode.REDUCED)


def test_a_burst_of_rejected_frames_stops_the_arm():
    driver = running_driver()
    driver.rejected[3] = CONFIG.radar.reject_burst_count - 1          # the first count only sets the baseline
    driver.run(0.2)
    assert driver.supervisor.mode is Mode.NORMAL
    driver.rejected[3] += CONFIG.radar.reject_burst_count
    decisions = driver.run(0.2)
    stop = next(d for d in decisions if d.stops)
    assert stop.reason.startswith("slot 3:") and "rejected frames" in stop.reason


def test_scattered_rejections_are_not_a_burst():
    driver = running_driver()
    driver.rejected[1] = 0
    for _ in range(4):
        driver.rejected[1] += 1
        decisions = driver.run(CONFIG.radar.reject_burst_window_s * 0.6)
        assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)


def test_rejections_reported_between_frames_also_count():
    sup = make_supervisor()
    sup.start(0.0)
    sup.on_robot_state(robot_state(0.0), 0.0)
    assert sup.on_rejections(2, 10, 0.01).reason != ""
    d = sup.on_rejections(2, 10 + CONFIG.radar.reject_burst_count, 0.02)
    assert "2" in d.inputs["bursts"]


def test_the_watchdog_is_kicked_at_least_every_kick_interval_even_without_frames():
    driver = running_driver()
    driver.silent = set(range(6))
    decisions = driver.run(1.0)
    kicks = [t for t, _ in commanded(driver.decisions, CommandKind.KICK_WATCHDOG)]
    gaps = np.diff(kicks)
    assert gaps.max() <= KICK_S + driver.step_s + 1e-9
    assert len(commanded(decisions, CommandKind.KICK_WATCHDOG)) >= 1.0 / (KICK_S + driver.step_s) - 1


def test_a_tick_due_for_the_kick_alone_kicks_on_the_last_assessment_and_one_past_a_deadline_assesses():
    driver = running_driver()
    approach_and_stand(driver)
    sup, t = driver.supervisor, driver.t
    assert sup.mode is Mode.REDUCED
    sup.timers.last_kick = t - KICK_S - 1e-6              # the kick is due, and nothing else has come due
    d = sup.on_tick(t, due=t)
    assert d.inputs.get("kick_only") and [c.kind for c in d.commands] == [CommandKind.KICK_WATCHDOG]
    assert "persons" not in d.inputs and d.mode is sup.mode and d.speed_fraction == sup.speed_fraction
    lost_s = CONFIG.radar.lost_after_periods * FRAME_PERIOD_S
    assert d.commands[0].value <= min(r.arrival for r in sup.radars.values()) + lost_s + 1e-12
    # a radar's lost deadline passed since the last assessment: the tick assesses (and finds it lost)
    stale = min(r.arrival for r in sup.radars.values()) + lost_s + 0.001
    sup.timers.last_kick = stale - KICK_S - 1e-6
    d = sup.on_tick(stale, due=stale)
    assert not d.inputs.get("kick_only") and d.inputs["lost"] and d.inputs["persons"]
    # a stop called for (an overrun not yet acted on) is never left to a kick-only tick
    driver = running_driver()
    sup, t = driver.supervisor, driver.t
    sup.timers.last_kick = t - KICK_S - 1e-6
    sup._note_overrun("a decision handed over late")
    d = sup.on_tick(t, due=t)
    assert not d.inputs.get("kick_only") and d.mode is Mode.STOP and "handed over late" in d.reason


def test_a_running_ring_assesses_at_its_frames_and_its_kicks_cost_no_assessment():
    driver = running_driver()
    approach_and_stand(driver)
    decisions = driver.run(1.0)
    ticks = [d for d in decisions if d.event == "tick"]
    assert ticks and all(d.inputs.get("kick_only") for d in ticks if not d.inputs.get("lost"))
    kicks = [t for t, _ in commanded(driver.decisions, CommandKind.KICK_WATCHDOG)]
    assert np.diff(kicks).max() <= KICK_S + driver.step_s + 1e-9


def test_next_deadline_names_the_first_rule_that_can_change_something():
    sup = make_supervisor(safety_config_from_text("[robot]\nwatchdog_hz = 1\n"))   # kicks every 1/3 s
    sup.start(0.0)
    sup.on_robot_state(robot_state(0.0), 0.0)
    sup.on_frame(0, frame(1, 0.01), 0.01)
    sup.on_frame(1, frame(1, 0.02), 0.02)
    assert sup.next_deadline(0.02) == pytest.approx(CONFIG.robot.state_max_age_s)      # the robot goes stale
    sup.on_robot_state(robot_state(0.1), 0.1)
    lost_s = CONFIG.radar.lost_after_periods * FRAME_PERIOD_S
    assert sup.next_deadline(0.1) == pytest.approx(0.01 + lost_s)                      # slot 0 goes stale
    assert sup.next_deadline(0.011 + lost_s) == pytest.approx(0.02 + lost_s)          # then slot 1
    assert sup.next_deadline(0.03 + lost_s) == pytest.approx(0.1 + CONFIG.robot.state_max_age_s)
    assert sup.next_deadline(0.31) == pytest.approx(1 / 3)                             # the kick, even if late
    assert sup.next_deadline(0.5) == pytest.approx(0.5)


def test_decisions_record_their_inputs():
    driver = running_driver()
    driver.person = standing(-3.0)
    d = next(d for d in driver.run(0.3) if d.event == "frame" and d.inputs["persons"])
    for key in ("slot", "frame_number", "arrival_time", "points", "side_info", "wire_s", "robot", "t_r",
                "v_r_mps", "detection", "lost", "allowed"):
        assert key in d.inputs
    p = d.inputs["persons"][0]
    assert set(p["s_p"]) >= {"v_h_mps", "t_r_s", "t_s_s", "b_m", "c_m", "z_d_m", "z_r_m", "s_p_m"}
    assert d.inputs["t_r"]["sampling_s"] == pytest.approx(CONFIG.radar.lost_after_periods * FRAME_PERIOD_S)
    assert d.inputs["t_r"]["wire_s"] > 0


def test_t_r_is_the_configured_bound_however_late_the_path_is():
    driver = running_driver()
    stated = [d.inputs["t_r"]["total_s"] - d.inputs["t_r"]["wire_s"] for d in driver.decisions if "t_r" in d.inputs]
    bound = (CONFIG.radar.lost_after_periods * FRAME_PERIOD_S + CONFIG.reaction.command_ms / 1000
             + max(CONFIG.reaction.deadline_ms / 1000, 1 / CONFIG.robot.watchdog_hz))
    assert stated and stated == pytest.approx([bound] * len(stated))


def test_a_frame_taken_up_after_the_deadline_is_an_overrun_that_stops_the_arm():
    driver = running_driver()
    sup, t = driver.supervisor, driver.t
    late = t + CONFIG.reaction.deadline_ms / 1000 + 0.005
    d = sup.on_frame(0, frame(999, t), late)
    assert d.mode is Mode.STOP and d.stops and f"overran its {CONFIG.reaction.deadline_ms:.0f} ms deadline" in d.reason
    assert f"slot 0's frame 999 taken up {CONFIG.reaction.deadline_ms + 5:.0f} ms after its last byte" in d.reason
    assert sup.overruns == 1


def test_a_late_tick_and_a_late_hand_over_are_overruns():
    driver = running_driver()
    sup, t = driver.supervisor, driver.t
    d = sup.on_tick(t, due=t - 0.001)
    assert d.mode is Mode.NORMAL
    late_ms = CONFIG.reaction.deadline_ms + 1
    d = sup.on_tick(t + 0.001, due=t + 0.001 - late_ms / 1000)
    assert d.mode is Mode.STOP and f"a tick taken up {late_ms:.0f} ms after it was due" in d.reason
    driver = running_driver()
    d = driver.supervisor.on_overrun("slot 3's frame 7", 0.031, driver.t)
    assert d.event == "overrun" and d.stops and "slot 3's frame 7 handed over 31 ms after its last byte" in d.reason


def test_a_kick_is_valid_only_while_every_live_radar_and_the_robot_state_are_fresh():
    driver = running_driver()
    sup = driver.supervisor
    kicks = [(d, c) for d in driver.decisions for c in d.commands if c.kind is CommandKind.KICK_WATCHDOG
             and d.mode is not Mode.STOP]
    assert kicks
    lost_s = CONFIG.radar.lost_after_periods * FRAME_PERIOD_S
    for d, c in kicks:
        assert d.t < c.value <= d.t + lost_s
        assert c.value <= d.inputs["robot"]["received_at"] + CONFIG.robot.state_max_age_s + 1e-12
    oldest = min(r.arrival for r in sup.radars.values())
    d = sup.on_tick(driver.t)
    kick = [c for c in d.commands if c.kind is CommandKind.KICK_WATCHDOG]
    assert not kick or kick[0].value <= oldest + lost_s + 1e-12


def test_the_commanded_slider_counts_toward_the_arm_speed():
    """A still arm at slider 1.0 may start moving at full speed: S_p uses the commanded speed."""
    driver = running_driver()
    driver.person = standing(-3.0)
    d = next(d for d in driver.run(0.2) if d.event == "frame" and d.inputs["persons"])
    assert d.inputs["arm_speed_mps"] == 0.0
    assert d.inputs["v_r_mps"] == pytest.approx(CONFIG.robot.max_speed_mps * d.inputs["robot"]["speed_fraction"])


def test_a_frame_is_stitched_with_the_arm_as_it_was_when_its_chirps_ran():
    sup = make_supervisor()
    sup.start(0.0)
    q_then = HOME_Q
    q_now = (0.5,) + HOME_Q[1:]
    sup.on_robot_state(robot_state(0.00, q_then), 0.00)
    sup.on_robot_state(robot_state(0.05, q_now), 0.05)
    points = np.array([[0.2, 2.0, 0.1, -0.5], [0.0, 2.2, 0.0, -0.5]], np.float32)
    d = sup.on_frame(0, frame(1, 0.06, points), 0.061, wire_s=0.03)          # its first byte left at 0.03
    expected = sup.stitcher.place(0, frame(1, 0.06, points), sup.capsules.pose(q_then))
    np.testing.assert_allclose(sup.radars[0].cloud.xyz, expected.xyz)
    assert d.inputs["robot_at_sample"]["q"] == list(q_then)
    d = sup.on_frame(1, frame(1, 0.07, points), 0.071, wire_s=0.005)         # sampled after the newest state
    expected = sup.stitcher.place(1, frame(1, 0.07, points), sup.capsules.pose(q_now))
    np.testing.assert_allclose(sup.radars[1].cloud.xyz, expected.xyz)
    assert d.inputs["robot_at_sample"] is None


def test_a_protective_stop_the_supervisor_did_not_make_is_held_and_unlocked_by_its_rules():
    """A fresh path (a restart) finds the robot in a previous path's protective stop: it must unlock it itself."""
    driver = running_driver()
    sup = driver.supervisor
    d = sup.on_robot_state(robot_state(driver.t, safety_mode=SafetyMode.PROTECTIVE_STOP), driver.t)
    assert d is not None and d.mode is Mode.STOP and sup.protective and sup.stop_seen_at == driver.t
    unlock_due = driver.t + M.unlock_delay_s
    driver.protective_since = driver.t - driver.robot_stop_delay_s        # the driver's robot is in that stop
    decisions = driver.run(M.unlock_delay_s + M.clear_hold_s + 0.5)
    unlocks = commanded(decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert unlocks and unlocks[0][0] >= unlock_due


def channel_config(channel: str):
    return safety_config_from_text(f'[stop]\nchannel = "{channel}"\n', f"<{channel}>")


def demands(decisions: list) -> list[str]:
    return [str(v) for _, v in commanded(decisions, CommandKind.SAFETY_DEMAND)]


def test_on_both_channels_a_stop_is_a_protective_stop_and_stop_demanded_on_can():
    driver = running_driver(config=channel_config("both"))
    assert demands(driver.decisions) == ["STOP", "RUN"]            # held from the start, RUN at the release
    driver.person = walking(-5.0, 3.5, driver.t)
    decisions = driver.run(1.5)
    stop = next(d for d in decisions if d.stops)
    kinds = [c.kind for c in stop.commands]
    assert CommandKind.PROTECTIVE_STOP in kinds and (CommandKind.SAFETY_DEMAND, "STOP") in [
        (c.kind, c.value) for c in stop.commands]


def test_on_can_alone_a_stop_needs_no_unlock_and_every_resume_asks_for_the_module_s_reset():
    driver = running_driver(config=channel_config("can"))
    driver.person = walking(-5.0, 3.5, driver.t, stop_x=-3.0)
    stopped = driver.run(1.5)
    assert not commanded(stopped, CommandKind.PROTECTIVE_STOP)
    assert "STOP" in demands(stopped)
    walks_out(driver, -3.0)
    decisions = driver.run(M.clear_hold_s + P.vanish_hold_s + 1.0)
    resumed = next(d for d in decisions if d.mode is not Mode.STOP)
    kinds = [c.kind for c in resumed.commands]
    assert kinds.index(CommandKind.SAFETY_RESET) < kinds.index(CommandKind.SAFETY_DEMAND)   # the reset rides with it
    assert not commanded(stopped + decisions, CommandKind.UNLOCK_PROTECTIVE_STOP)
    assert resumed.t - stopped[-1].t < M.unlock_delay_s                   # no 5 s unlock delay on CAN


def test_on_can_a_stop_for_a_person_resumes_after_the_raise_hold_and_one_for_a_fault_after_the_clear_hold():
    driver = running_driver(config=channel_config("can"))
    driver.person = standing(-1.5)                      # appears close: the ramp cannot keep S_p
    driver.run(0.3)
    assert driver.supervisor.mode is Mode.STOP and not driver.supervisor.slider_stopped
    driver.person = walking(-1.5, -1.5, driver.t)       # walks away, seen all the way out
    decisions = driver.run(4.0)
    clear_t = next(d.t for d in decisions if "waiting for the zone to stay clear" in d.reason)
    resumed_t = next(d.t for d in decisions if d.mode is not Mode.STOP)
    assert M.raise_hold_s <= resumed_t - clear_t < M.raise_hold_s + 0.1
    driver.robot_alive = False                          # a fault: the robot state goes stale
    driver.run(0.5)
    assert driver.supervisor.mode is Mode.STOP and "robot state stale" in driver.supervisor.reason
    driver.robot_alive = True
    decisions = driver.run(M.clear_hold_s + 0.5)
    clear_t = next(d.t for d in decisions if "waiting for the zone to stay clear" in d.reason)
    resumed_t = next(d.t for d in decisions if d.mode is not Mode.STOP)
    assert M.clear_hold_s <= resumed_t - clear_t < M.clear_hold_s + 0.1


def test_the_slider_stop_is_kept_in_reach_only_while_a_stop_costs_an_unlock():
    """Over RTDE a person walking in meets a slider stop, chosen early enough that its ramp keeps S_p; on the CAN
    channel alone, whose Safeguard Stop resets itself, the path runs on at the fastest speed S_p allows."""
    slowed = {}
    for channel in ("both", "can"):
        driver = running_driver(config=channel_config(channel))
        decisions = approach_and_stand(driver, x=-2.0)
        first = next(d for d in decisions if d.speed_fraction < 1.0)
        slowed[channel] = first.inputs["persons"][0]["separation_m"]
        assert any(d.mode is Mode.STOP for d in decisions)
        if channel == "both":
            assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)
    assert slowed["can"] < slowed["both"] - 0.3, slowed


def test_reduced_mode_is_demanded_while_the_slider_is_within_the_robot_s_reduced_limit():
    driver = running_driver(config=channel_config("can"))
    decisions = approach_and_stand(driver)
    limit = CONFIG.stop.reduced_mode_tcp_mps / CONFIG.robot.max_speed_mps
    for d in decisions:
        for c in d.commands:
            if c.kind is CommandKind.SAFETY_DEMAND and d.mode is not Mode.STOP:
                assert (c.value == "REDUCED") == (d.speed_fraction <= limit), (d.speed_fraction, c.value)
    assert "REDUCED" in demands(decisions)


def test_a_module_that_trips_on_its_own_is_a_stop_resumed_with_a_reset():
    driver = running_driver(config=channel_config("both"))
    driver.module_latched = True                          # e.g. the SRDO stream lost for one SCT
    decisions = driver.run(M.clear_hold_s + M.unlock_delay_s + 1.0)
    stop = next(d for d in decisions if d.mode is Mode.STOP)
    assert "safeguard stop at the robot" in stop.reason and stop.stops
    assert commanded(decisions, CommandKind.SAFETY_RESET)
    assert not driver.module_latched and driver.supervisor.mode is Mode.NORMAL
    assert modes(decisions) == ["STOP", "NORMAL"]         # adopted once, not again while the reset takes


def resumed_on_both_channels() -> tuple[RingDriver, Decision]:
    """A protective stop on both channels (a person appearing close), the person gone, run up to the resume: the
    driver, stopped at the decision that resumes (its reset, slider and unlock handed over, RUN demanded), and that
    decision. The robot has not reported since."""
    driver = stopped_driver(config=channel_config("both"))
    sup = driver.supervisor
    walks_out(driver)
    end = driver.t + M.unlock_delay_s + M.clear_hold_s + 1.0
    step: list[Decision] = []
    while sup.mode is Mode.STOP and driver.t < end:
        step = driver.run(driver.step_s)
    resume = next(d for d in step if d.mode is not Mode.STOP)
    kinds = [c.kind for c in resume.commands]
    assert CommandKind.SAFETY_RESET in kinds and CommandKind.UNLOCK_PROTECTIVE_STOP in kinds, kinds
    assert driver.supervisor.demanded == "RUN"
    return driver, resume


def test_on_both_channels_the_unlock_landing_before_the_run_demand_is_no_new_stop():
    """The resume hands the module's reset and RUN to the CAN channel and the unlock to RTDE at once. The
    robot reports the protective stop once more (the unlock not taken yet), then takes the unlock while the RUN
    pair and the module's output response still hold its Safeguard Stop input low: a few ms of SAFEGUARD_STOP that
    the reset's grace covers. That protective stop hid the input: it is no sign the reset took."""
    driver, resume = resumed_on_both_channels()
    sup, t0 = driver.supervisor, resume.t
    for dt, mode in ((0.004, SafetyMode.PROTECTIVE_STOP), (0.008, SafetyMode.SAFEGUARD_STOP),
                     (0.014, SafetyMode.NORMAL)):
        d = sup.on_robot_state(robot_state(t0 + dt, safety_mode=mode), t0 + dt)
        assert d is None or not d.stops, (SafetyMode(mode).name, d.reason)
        assert sup.mode is not Mode.STOP, (SafetyMode(mode).name, sup.reason)
    driver.t = t0 + 0.014
    decisions = driver.run(1.0)
    assert Mode.STOP.value not in modes(decisions)
    assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)


def test_on_both_channels_a_stop_is_resumed_once_when_the_unlock_outruns_the_run_demand():
    """The same race through the driver's robot: the unlock taken 6 ms after it was sent, the module's outputs
    following a demand 12 ms after (the SRDO pair and the output response), a robot state every 4 ms."""
    driver = stopped_driver(config=channel_config("both"), unlock_lag_s=0.006, outputs_lag_s=0.012)
    walks_out(driver)
    decisions = driver.run(M.unlock_delay_s + M.clear_hold_s + 2.0)
    assert modes(decisions) == ["STOP", "NORMAL"]
    assert not commanded(decisions, CommandKind.PROTECTIVE_STOP)
    robot_modes = [d.inputs["robot"]["safety_mode"] for d in driver.decisions if d.inputs.get("robot")]
    assert SafetyMode.SAFEGUARD_STOP in robot_modes                  # the robot did show the low input


def test_a_safeguard_stop_that_outlasts_the_reset_s_grace_after_the_unlock_is_a_stop():
    """The module latched a fault during the stop and does not take the reset: the Safeguard Stop the unlock
    exposes stays, and once the grace is over it is a stop."""
    driver, resume = resumed_on_both_channels()
    sup, t0 = driver.supervisor, resume.t
    assert sup.on_robot_state(robot_state(t0 + 0.004, safety_mode=SafetyMode.PROTECTIVE_STOP), t0 + 0.004) is None
    stops = []
    for k in range(2, int(RESET_GRACE_S / 0.004) + 5):
        t = t0 + 0.004 * k
        d = sup.on_robot_state(robot_state(t, safety_mode=SafetyMode.SAFEGUARD_STOP), t)
        if d is not None and d.stops:
            stops.append(d)
    assert len(stops) == 1 and "safeguard stop at the robot" in stops[0].reason
    assert RESET_GRACE_S < stops[0].t - t0 < RESET_GRACE_S + 0.008          # the first state past the grace
    assert sup.mode is Mode.STOP and sup.protective


def test_a_safeguard_stop_after_the_robot_has_left_it_is_a_stop_at_once():
    """Once the robot has reported NORMAL after the reset, the reset has taken: a Safeguard Stop after that is the
    module's own (it tripped again), within the grace or not."""
    driver, resume = resumed_on_both_channels()
    sup, t0 = driver.supervisor, resume.t
    for dt, mode in ((0.004, SafetyMode.PROTECTIVE_STOP), (0.008, SafetyMode.SAFEGUARD_STOP),
                     (0.014, SafetyMode.NORMAL)):
        sup.on_robot_state(robot_state(t0 + dt, safety_mode=mode), t0 + dt)
    d = sup.on_robot_state(robot_state(t0 + 0.020, safety_mode=SafetyMode.SAFEGUARD_STOP), t0 + 0.020)
    assert d is not None and d.stops and "safeguard stop at the robot" in d.reason


def test_the_can_channel_is_not_used_on_rtde_alone():
    driver = running_driver()
    driver.person = walking(-5.0, 3.5, driver.t)
    decisions = driver.decisions + driver.run(1.5)
    assert not commanded(decisions, CommandKind.SAFETY_DEMAND) and not commanded(decisions, CommandKind.SAFETY_RESET)


def test_every_mode_has_one_transition():
    sup = make_supervisor()
    assert set(sup._transitions) == set(Mode)


def test_the_unlock_is_allowed_the_delay_after_the_robot_reported_the_stop():
    assert Timers(stopped_at=10.0).unlock_allowed_at(5.0) == 15.0                      # not reported yet
    assert Timers(stopped_at=10.0, stop_seen_at=10.2).unlock_allowed_at(5.0) == 15.2
    assert Timers(stopped_at=10.0, stop_seen_at=9.0).unlock_allowed_at(5.0) == 15.0    # never before the stop began
