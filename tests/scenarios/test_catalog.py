"""The catalog: every scenario well-formed, fair (the person enters outside S_p) and its fault deadlines derived from
the shipped safety rules, so a change to those rules shows up here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.board import load_board
from hil.can.emulator.faults import FAULTS as CAN_FAULTS
from hil.errors import InputError
from hil.radar.derived import wire_time_ms
from hil.radar.emulator.faults import FAULTS
from hil.rig import load_rig
from hil.robot.emulator.controller import SERIES
from hil.robot.kinematics import UR10E
from hil.safety.config import load_safety_config
from hil.safety.distance import position_uncertainty_m, radar_figures
from hil.scenarios.catalog import DEFAULT_SCENARIO, SCENARIOS, scenario
from hil.scenarios.geometry import segment_pair_distances
from hil.scenarios.judge import Judge
from hil.scenarios.motion import home
from hil.scenes.catalog import SCENES, make_scene

BOARD = load_board()
EMULATED_RIG = load_rig()                             # the CAN channel's timing the world runs with
CONFIG = load_safety_config()
FIGURES = radar_figures(BOARD, CONFIG)
PERIOD_S = max(f.frame_period_s for f in FIGURES.values())
DECIDE_S = (CONFIG.reaction.deadline_ms + CONFIG.reaction.command_ms) / 1000.0
ROBOT_FAULTS = {"stall", "drop", "refuse_script", "accept_script", "protective_stop", "emergency_stop"}
#: A deadline may carry this much slack over its derivation (scheduling on a busy machine), and no more.
SLACK_S = 0.1


def test_the_issue_s_scenarios_are_all_there():
    assert set(SCENARIOS) == {"approach_leave", "pass_by_1m", "figure_eight", "standing", "two_people",
                              "fast_approach", "radar_loss", "data_stall", "garbage_burst", "robot_link_loss",
                              "starved_path", "bench_worker", "pass_by_2m", "door_to_bench", "walk_away",
                              "empty_cell", "reflective_wall", "still_worker",
                              "still_3s", "still_3s_breathing", "still_10s", "still_10s_breathing",
                              "still_slow_step", "still_and_walker", *(f"can_{name}" for name in CAN_FAULTS)}
    assert DEFAULT_SCENARIO in SCENARIOS
    with pytest.raises(InputError, match="unknown scenario 'nope'; known: approach_leave"):
        scenario("nope")


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_a_scenario_is_well_formed(name):
    s = SCENARIOS[name]
    assert s.scene in SCENES and s.title and s.shows and s.duration_s > 0
    assert s.expect_modes[0] == "NORMAL" and set(s.expect_modes) <= {"NORMAL", "REDUCED", "STOP"}
    assert s.final_mode in (None, "NORMAL", "REDUCED", "STOP")
    for f in s.faults:
        assert 0 <= f.at_s < s.duration_s and f.why and f.safe_state in ("stop", "reduced", "safeguard")
        if f.target == "radar":
            assert f.name in FAULTS and f.slots and set(f.slots) <= {slot.index for slot in BOARD.slots}
        elif f.target == "path":
            assert f.name == "stall" and not f.slots
        elif f.target == "can":
            assert f.name in CAN_FAULTS and f.safe_state == "safeguard" and not f.slots
        else:
            assert f.target == "robot" and f.name in ROBOT_FAULTS and not f.slots


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_the_person_enters_outside_s_p_of_the_arm_at_work(name):
    """The judge owes nothing at the first instant: whatever is owed later is the path's doing."""
    judge = Judge(BOARD, UR10E, CONFIG, FIGURES)
    pose = judge.capsules.pose(home(UR10E))
    modules = np.einsum("ij,sjk->sik", pose.flange, judge.mounts)[:, :3, 3]
    for person in make_scene(SCENARIOS[name].scene, t0=0.0).people:
        a, b, r, _ = person.skeleton(0.0)
        d, _, _ = segment_pair_distances(a[:, None], b[:, None], pose.start[None], pose.end[None])
        separation = float((d - r[:, None] - pose.radius[None]).min())
        range_m = float(np.linalg.norm(modules - np.append(person.path.at(0.0).xy, 1.0), axis=1).min())
        z_d = position_uncertainty_m(range_m, FIGURES[0], CONFIG.distance.sensor_cells,
                                     CONFIG.distance.angle_cells)
        owed = judge.protective_distance_m(person.path.at(0.0).speed_mps, separation, 0.5, z_d, 0.15, 0.0, [],
                                           speed_at=lambda t: 0.5)
        assert separation > owed, f"{name}: person {person.id} enters {separation:.2f} m out, S_p {owed:.2f} m"


def _derived_deadline_s(fault) -> float:
    """The bound each fault's safe state must arrive by, from the rules the path runs with."""
    if fault.target == "can":                         # the next pair, or none valid for one SCT; no SCT on a reset
        can = EMULATED_RIG.can.params
        wait_s = 0.0 if fault.name == "module_reset" else can.sct_ms / 1000.0 + can.response_ms / 1000.0
        return wait_s + 1.0 / max(s.frequency_hz for s in SERIES.values())
    if fault.target == "path" or fault.name == "drop":     # the controller's watchdog after the last kick
        kick = 1.0 / (3.0 * CONFIG.robot.watchdog_hz)
        return 1.0 / CONFIG.robot.watchdog_hz + kick + 1.0 / min(s.frequency_hz for s in SERIES.values())
    if fault.target == "robot" and fault.name == "stall":   # the robot state is stale after its limit
        return CONFIG.robot.state_max_age_s + DECIDE_S
    if fault.name == "stall":                         # lost after its periods, plus a frame in flight
        return (CONFIG.radar.lost_after_periods + 1) * PERIOD_S + DECIDE_S
    if fault.name in ("garbage", "truncate"):         # the next frame, then one rejection per frame until a burst
        burst = wire_time_ms(4000, BOARD.radar_usb.data_baud) / 1000.0
        return (CONFIG.radar.reject_burst_count + 1) * PERIOD_S + burst + DECIDE_S
    raise AssertionError(f"no derivation for {fault.name}")


@pytest.mark.parametrize("name, fault", [(s.name, f) for s in SCENARIOS.values() for f in s.faults])
def test_fault_deadlines_follow_from_the_rules(name, fault):
    derived = _derived_deadline_s(fault)
    assert derived <= fault.deadline_s <= derived + SLACK_S, (
        f"{name}: {fault.describe()} deadline {fault.deadline_s * 1000:.0f} ms, derived {derived * 1000:.0f} ms")
    assert math.isfinite(derived)
