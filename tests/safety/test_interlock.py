"""The restart interlock on its own: who it holds, what clears them, what a reset does."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hil.safety.config import load_safety_config
from hil.safety.interlock import RestartInterlock
from hil.safety.person import Sighting
from tests.safety.test_person import DETECTOR, POSE, blob, cloud

CONFIG = load_safety_config()


def person_at(x: float, y: float):
    return DETECTOR.detect(cloud(blob((x, y, 0.5))), POSE).persons[0]


def test_a_person_lost_near_the_arm_is_held_where_last_seen_without_a_time_limit():
    lock = RestartInterlock(CONFIG.restart)
    near, far = person_at(1.0, 1.0), person_at(5.0, 3.0)
    assert near.separation_m < CONFIG.restart.latch_range_m < far.separation_m
    held = lock.update(12.0, (Sighting(10.0, near, True), Sighting(10.0, far, True)), (), POSE)
    assert len(held) == 1 and held[0].held and held[0].unseen_s == 2.0 and held[0].approach_speed_mps == 0.0
    later = lock.update(1000.0, (), (), POSE)
    assert len(later) == 1 and later[0].unseen_s == 990.0 and "held" in later[0].summary()


def test_a_cluster_split_off_another_body_is_not_held():
    lock = RestartInterlock(CONFIG.restart)
    assert lock.update(12.0, (Sighting(10.0, person_at(1.0, 1.0), False),), (), POSE) == ()


def test_a_newcomer_where_a_held_person_stood_clears_them_and_one_farther_away_does_not():
    lock = RestartInterlock(CONFIG.restart)
    lock.update(12.0, (Sighting(10.0, person_at(1.0, 1.0), True),), (), POSE)
    assert len(lock.update(13.0, (), (person_at(2.5, 1.0),), POSE)) == 1           # 1.5 m off: someone else
    assert lock.update(14.0, (), (person_at(1.4, 1.2),), POSE) == ()            # where they stood: them
    c = lock.cleared[-1]
    assert c.evidence == "seen again" and c.lost_at == 10.0 and c.cleared_at == 14.0 and c.by is not None


def test_one_newcomer_clears_one_held_person_the_nearest():
    lock = RestartInterlock(CONFIG.restart)
    a, b = person_at(1.0, 1.0), person_at(1.0, 1.7)
    lock.update(12.0, (Sighting(10.0, a, True), Sighting(10.0, b, True)), (), POSE)
    left = lock.update(13.0, (), (person_at(1.0, 1.1),), POSE)
    assert len(left) == 1 and np.allclose(left[0].centroid, b.centroid)


def test_a_reset_clears_everyone_held_unless_resets_are_refused():
    lock = RestartInterlock(CONFIG.restart)
    lock.update(12.0, (Sighting(10.0, person_at(1.0, 1.0), True),), (), POSE)
    assert [c.evidence for c in lock.reset(20.0)] == ["reset"] and lock.update(21.0, (), (), POSE) == ()
    refusing = RestartInterlock(replace(CONFIG.restart, reset=False))
    refusing.update(12.0, (Sighting(10.0, person_at(1.0, 1.0), True),), (), POSE)
    assert refusing.reset(20.0) == [] and len(refusing.update(21.0, (), (), POSE)) == 1


def test_without_the_interlock_nobody_is_held():
    lock = RestartInterlock(replace(CONFIG.restart, interlock=False))
    assert lock.update(12.0, (Sighting(10.0, person_at(1.0, 1.0), True),), (), POSE) == ()
