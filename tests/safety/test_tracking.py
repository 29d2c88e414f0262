"""People tracked over frames (`hil.safety.tracking`): velocity and its uncertainty, the directed approach speed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hil.robot.kinematics import UR10E
from hil.safety.config import load_safety_config
from hil.safety.person import DopplerLook, Person
from hil.safety.separation import ArmCapsules
from hil.safety.tracking import Tracker
from hil.scenarios.motion import home

CONFIG = load_safety_config()
POSE = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool).pose(home(UR10E))


def person(x: float, y: float = 0.0, doppler: float = 0.0, points: int = 12) -> Person:
    centre = np.array([x, y, 1.0])
    return Person(separation_m=x - 0.6, closest_point=centre - [0.2, 0, 0], closest_range_m=x - 0.5, closest_slot=0,
                  nearest_link=POSE.names[-1], approach_speed_mps=doppler, points=points, centroid=centre,
                  xyz=np.array([centre]), median_approach_mps=doppler)


def walk(tracker: Tracker, v: float, *, seconds: float = 2.0, rate_hz: float = 90.0, noise_m: float = 0.0,
         start_x: float = 5.0, seed: int = 1):
    rng = np.random.default_rng(seed)
    est = None
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        x = start_x + v * t + rng.normal(0, noise_m)
        est = tracker.update(t, (person(x),), POSE, measured=True)[0]
    return est


def test_a_walk_toward_the_arm_is_tracked_with_its_speed_and_directed_toward_the_robot():
    est = walk(Tracker(CONFIG.tracking), -1.3, noise_m=0.1)
    assert est.velocity[0] == pytest.approx(-1.3, abs=0.15) and abs(est.velocity[1]) < 0.15
    assert est.directed_mps == pytest.approx(1.3, abs=0.15)
    assert est.approach_mps > est.directed_mps and est.velocity_sigma_mps < 0.5
    assert est.updates == 180


def test_a_walk_away_has_no_approach_but_its_uncertainty():
    est = walk(Tracker(CONFIG.tracking), +1.3, noise_m=0.05)
    assert est.directed_mps == pytest.approx(-1.3, abs=0.15)
    assert est.approach_mps == pytest.approx(max(0.0, est.directed_mps + 2 * est.velocity_sigma_mps), abs=0.3)


def test_a_new_track_starts_at_the_walking_speed_and_a_runner_shows_in_the_doppler_at_once():
    tracker = Tracker(CONFIG.tracking)
    first = tracker.update(0.0, (person(4.0),), POSE, measured=True)[0]
    assert first.updates == 1 and first.approach_mps == pytest.approx(1.6, abs=0.05)
    runner = tracker.update(0.011, (person(4.0, doppler=2.7),), POSE, measured=True)[0]
    assert runner.approach_mps >= 2.7
    limb = tracker.update(0.022, (person(4.0, doppler=2.7, points=4),), POSE, measured=True)[0]
    assert limb.approach_mps < 2.0                 # four points at 2.7 m/s: a swinging leg, not the body


def test_a_tick_on_the_same_cloud_is_no_measurement_and_an_old_track_is_forgotten():
    tracker = Tracker(CONFIG.tracking)
    walk(tracker, -1.0, seconds=1.0)
    n = tracker.tracks[0].updates
    tracker.update(1.0, (person(4.0),), POSE, measured=False)
    assert tracker.tracks[0].updates == n
    tracker.update(1.0 + CONFIG.tracking.forget_s + 0.1, (), POSE, measured=True)
    assert tracker.tracks == []


def test_two_people_keep_their_own_tracks():
    tracker = Tracker(CONFIG.tracking)
    for k in range(90):
        t = k / 90
        a, b = tracker.update(t, (person(5.0 - t), person(2.0, y=3.0 + t)), POSE, measured=True)
    assert a.track != b.track and a.velocity[0] == pytest.approx(-1.0, abs=0.1)
    assert b.velocity[1] == pytest.approx(1.0, abs=0.1)


def test_the_velocity_uncertainty_grows_with_time_not_with_the_number_of_updates():
    sigmas = []
    for rate in (90.0, 6.0):                       # the last half second seen at 90 frames/s or at 6
        tracker = Tracker(CONFIG.tracking)
        walk(tracker, -1.3, seconds=1.5)
        for k in range(1, int(0.5 * rate) + 1):
            t = 1.5 + k / rate
            est = tracker.update(t, (person(5.0 - 1.3 * t),), POSE, measured=True)[0]
        sigmas.append(est.velocity_sigma_mps)
    assert sigmas[1] == pytest.approx(sigmas[0], abs=0.1) and sigmas[1] < 0.6


def looking(x: float, y: float, v: np.ndarray, rng, *, module=(0.0, 0.0), noise_mps: float = 0.1,
            points: int = 12) -> Person:
    """A person at (x, y) whose Doppler a module at `module` measures: r = u . v plus noise, u the line of sight."""
    u = np.array([x - module[0], y - module[1]])
    u /= np.linalg.norm(u)
    look = DopplerLook(0, u, float(u @ v + rng.normal(0, noise_mps)), points)
    return replace(person(x, y, points=points), doppler=(look,))


def doppler_walk(config, v, *, seconds: float = 3.0, rate_hz: float = 15.0, start=(5.0, 0.0), seed: int = 2,
                 centroid_noise_m: float = 0.15):
    """A walk at velocity `v` seen at the ring's 15 frames/s, its centroid as noisy as a sparse cluster's."""
    rng = np.random.default_rng(seed)
    tracker, est = Tracker(config), None
    v = np.asarray(v, float)
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        x, y = np.asarray(start) + v * t
        seen = looking(x + rng.normal(0, centroid_noise_m), y + rng.normal(0, centroid_noise_m), v, rng)
        est = tracker.update(t, (seen,), POSE, measured=True)[0]
    return est, tracker


def test_the_doppler_brings_the_approachs_uncertainty_down_toward_what_the_radar_measures():
    without = replace(CONFIG, tracking=replace(CONFIG.tracking, doppler=False)).tracking
    alone, _ = doppler_walk(without, (-1.3, 0.0))
    aided, tracker = doppler_walk(CONFIG.tracking, (-1.3, 0.0))
    assert alone.velocity_sigma_mps > 0.25                  # the centroid alone: the 0.27 m/s
    assert aided.velocity_sigma_mps < 0.65 * alone.velocity_sigma_mps        # 0.32 -> 0.20 m/s
    assert aided.directed_mps == pytest.approx(1.3, abs=0.15)
    assert aided.approach_mps < alone.approach_mps - 0.2                     # 1.93 -> 1.65 m/s
    assert tracker.tracks[0].doppler_looks == 45 - 1 and tracker.tracks[0].doppler_rejected == 0
    assert aided.summary()["doppler"] == [44, 0] and aided.summary()["toward"][0] < -0.9


def test_a_pass_across_the_line_of_sight_keeps_its_speed_from_the_centroid():
    """A module straight behind the arm sees a walker crossing at 3 m with no radial speed: the Doppler pins the
    radial velocity near 0, the crossing speed still comes from the centroid."""
    est, _ = doppler_walk(CONFIG.tracking, (0.0, 1.2), start=(3.0, -1.8))
    assert est.velocity[1] == pytest.approx(1.2, abs=0.3) and abs(est.velocity[0]) < 0.3


def test_a_doppler_look_that_contradicts_the_track_is_left_out_and_counted():
    rng = np.random.default_rng(3)
    tracker = Tracker(CONFIG.tracking)
    doppler_walk(CONFIG.tracking, (-1.0, 0.0))
    _, tracker = doppler_walk(CONFIG.tracking, (-1.0, 0.0))
    t = 3.0
    x = 5.0 - 1.0 * t
    stray = looking(x, 0.0, np.array([4.0, 0.0]), rng, noise_mps=0.0)     # 4 m/s away: someone else's points
    est = tracker.update(t, (stray,), POSE, measured=True)[0]
    assert tracker.tracks[0].doppler_rejected == 1 and est.directed_mps == pytest.approx(1.0, abs=0.2)


def test_the_filter_stays_a_covariance_whatever_it_is_fed():
    rng = np.random.default_rng(4)
    tracker = Tracker(CONFIG.tracking)
    for k in range(200):
        x, y = rng.uniform(1.0, 6.0), rng.uniform(-0.5, 0.5)
        tracker.update(k / 15, (looking(x, y, rng.normal(0, 3, 2), rng, noise_mps=1.0),), POSE, measured=True)
    for track in tracker.tracks:
        cov = np.array(track.cov)
        assert np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() > 0
