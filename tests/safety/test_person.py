"""Person detection: gates, the arm's own reflections, clustering, closest point and sign-aware approach speed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.robot.kinematics import UR10E
from hil.safety.config import load_safety_config
from hil.safety.person import PersonDetector, PersonMemory, cluster_labels, doppler_looks
from hil.safety.separation import ArmCapsules
from hil.safety.stitch import PointCloud

CONFIG = load_safety_config()
POSE = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool).pose(np.zeros(6))
DETECTOR = PersonDetector(CONFIG.person, CONFIG.radar)


def cloud(xyz, radial=0.0, snr=20.0, rng=2.0, slot=0):
    xyz = np.atleast_2d(np.asarray(xyz, float))
    n = len(xyz)
    full = lambda v: np.broadcast_to(np.asarray(v, float), (n,)).copy()
    return PointCloud(xyz, full(radial), full(snr), full(rng), np.full(n, slot, dtype=np.int16), line_of_sight(xyz))


def line_of_sight(xyz: np.ndarray, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Unit lines of sight from a module at `origin` to the points."""
    d = np.asarray(xyz, float) - origin
    return d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]


def blob(center, n=9, spread=0.1):
    g = np.linspace(-spread, spread, 3)
    pts = np.array([[x, y, z] for x in g for y in g for z in g])[:n]
    return np.asarray(center, float) + pts


def test_a_cluster_is_a_person_and_an_isolated_point_is_clutter():
    pts = np.vstack([blob((1.0, 1.0, 0.5)), [[-2.0, 2.0, 1.0]]])
    det = DETECTOR.detect(cloud(pts), POSE)
    assert len(det.persons) == 1
    assert det.persons[0].points == 9
    assert det.clutter_points == 1
    np.testing.assert_allclose(det.persons[0].centroid, blob((1.0, 1.0, 0.5)).mean(axis=0))


def test_the_separation_is_the_nearest_point_to_the_nearest_capsule():
    pts = blob((0.5, 1.2, 0.4))
    det = DETECTOR.detect(cloud(pts), POSE)
    dist, nearest = POSE.distances(pts)
    person = det.persons[0]
    assert person.separation_m == pytest.approx(dist.min())
    np.testing.assert_allclose(person.closest_point, pts[dist.argmin()])
    assert person.nearest_link == POSE.names[nearest[dist.argmin()]]


def test_gates_remove_weak_fast_and_far_points():
    pts = blob((1.0, 1.0, 0.5), n=9)
    snr = np.array([20.0] * 6 + [5.0, 5.0, 5.0])
    det = DETECTOR.detect(cloud(pts, snr=snr), POSE)
    assert det.gated_snr == 3 and det.persons[0].points == 6
    radial = np.array([0.5] * 7 + [9.0, -9.0])
    det = DETECTOR.detect(cloud(pts, radial=radial), POSE)
    assert det.gated_speed == 2 and det.persons[0].points == 7
    rng = np.array([2.0] * 8 + [CONFIG.radar.max_range_m + 1])
    det = DETECTOR.detect(cloud(pts, rng=rng), POSE)
    assert det.gated_range == 1 and det.persons[0].points == 8


def test_points_in_a_module_s_near_field_are_its_leakage_not_a_person():
    pts = blob((1.0, 1.0, 0.5), n=9)
    near = CONFIG.radar.near_field_m
    det = DETECTOR.detect(cloud(pts, rng=np.full(9, 0.8 * near)), POSE)
    assert det.persons == () and det.gated_range == 9
    det = DETECTOR.detect(cloud(pts, rng=np.array([0.8 * near] * 3 + [1.2 * near] * 6)), POSE)
    assert det.gated_range == 3 and det.persons[0].points == 6


def test_points_without_side_info_pass_the_snr_gate():
    det = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5)), snr=np.nan), POSE)
    assert det.gated_snr == 0 and len(det.persons) == 1


def test_reflections_from_the_arm_itself_are_not_a_person():
    on_forearm = (POSE.start[4] + POSE.end[4]) / 2 + [0, 0, CONFIG.arm.forearm_radius_m + 0.02]
    pts = blob(on_forearm, spread=0.01)
    det = DETECTOR.detect(cloud(pts), POSE)
    assert det.arm_points == len(pts) and not det.persons


def test_a_person_touching_the_arm_keeps_the_points_outside_its_hull():
    top = (POSE.start[4] + POSE.end[4]) / 2 + [0, 0, CONFIG.arm.forearm_radius_m]
    pts = np.vstack([top + [0, 0, 0.02]] + [top + [0, 0, 0.12 + 0.1 * k] for k in range(CONFIG.person.min_points)])
    det = DETECTOR.detect(cloud(pts), POSE)
    assert det.arm_points == 1
    assert det.persons[0].separation_m == pytest.approx(0.12, abs=1e-9)


@pytest.mark.parametrize("radial, approach", [(-1.2, 1.2), (-0.1, 0.1), (0.8, 0.0), (0.0, 0.0)])
def test_approach_speed_is_sign_aware(radial, approach):
    det = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5)), radial=radial), POSE)
    assert det.persons[0].approach_speed_mps == pytest.approx(approach)


def test_the_fastest_approaching_point_sets_the_approach_speed():
    radial = np.array([0.5, -0.3, -1.7, 0.0, 0.2, -0.9, 0.1, 0.0, 0.0])
    det = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5)), radial=radial), POSE)
    assert det.persons[0].approach_speed_mps == pytest.approx(1.7)


def test_two_people_are_two_persons_nearest_first():
    far, near = blob((2.5, 2.5, 0.5)), blob((1.0, 1.0, 0.5))
    det = DETECTOR.detect(cloud(np.vstack([far, near]), radial=np.r_[np.full(9, -2.5), np.full(9, 0.3)]), POSE)
    assert len(det.persons) == 2
    assert det.persons[0].separation_m < det.persons[1].separation_m
    assert det.persons[0].approach_speed_mps == 0.0
    assert det.persons[1].approach_speed_mps == pytest.approx(2.5)


def test_one_body_seen_as_torso_and_feet_is_one_person():
    torso, feet = blob((2.0, 1.0, 1.0)), blob((2.2, 1.0, 0.1), n=4, spread=0.05)   # 0.7 m apart in height
    assert len(set(cluster_labels(np.vstack([torso, feet]), CONFIG.person.cluster_radius_m))) == 2
    det = DETECTOR.detect(cloud(np.vstack([torso, feet])), POSE)
    assert len(det.persons) == 1 and det.persons[0].points == 13
    np.testing.assert_allclose(det.persons[0].centroid, np.vstack([torso, feet]).mean(axis=0))
    apart = DETECTOR.detect(cloud(np.vstack([torso, feet + [0.0, 0.6, 0.0]])), POSE)   # beside, not below
    assert len(apart.persons) == 2


def memory() -> PersonMemory:
    return PersonMemory(2.0, CONFIG.person.cluster_radius_m, 2.0)


def test_a_vanished_person_is_remembered_where_last_seen_until_the_hold_ends():
    mem = memory()
    seen = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5))), POSE).persons
    assert mem.update(10.0, seen, POSE) == seen and mem.next_expiry() is None
    kept = mem.update(10.5, (), POSE)
    assert len(kept) == 1 and kept[0].unseen_s == pytest.approx(0.5) and kept[0].approach_speed_mps == 0.0
    assert kept[0].separation_m == pytest.approx(seen[0].separation_m)
    assert "unseen_s" in kept[0].summary() and "unseen_s" not in seen[0].summary()
    assert mem.next_expiry() == pytest.approx(12.0)
    assert len(mem.update(11.99, (), POSE)) == 1
    assert mem.update(12.0, (), POSE) == () and mem.next_expiry() is None


def test_an_update_a_little_older_than_the_last_keeps_the_remembered_person():
    mem = memory()
    mem.update(10.0, DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5))), POSE).persons, POSE)
    kept = mem.update(9.9995, (), POSE)            # a tick stamped before the frame just handled
    assert len(kept) == 1 and kept[0].unseen_s > 0
    assert len(mem.update(11.0, (), POSE)) == 1


def test_a_remembered_person_is_judged_against_the_arm_as_it_is_now():
    mem = memory()
    mem.update(0.0, DETECTOR.detect(cloud(blob((1.0, 0.0, 0.5))), POSE).persons, POSE)
    turned = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool).pose([np.pi, 0, 0, 0, 0, 0])   # reaching the other way
    before = mem.update(0.1, (), POSE)[0]
    after = mem.update(0.2, (), turned)[0]
    dist, _ = turned.distances(blob((1.0, 0.0, 0.5)))
    assert after.separation_m == pytest.approx(max(dist.min(), 0.0)) and after.separation_m != before.separation_m


def test_a_person_seen_again_nearby_replaces_the_memory_and_another_does_not():
    mem = memory()
    mem.update(0.0, DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5))), POSE).persons, POSE)
    moved = DETECTOR.detect(cloud(blob((1.3, 1.0, 0.5))), POSE).persons       # 0.3 m on, 0.1 s later
    assert mem.update(0.1, moved, POSE) == moved
    other = DETECTOR.detect(cloud(blob((-2.0, -2.0, 0.5))), POSE).persons     # someone else, far from it
    both = mem.update(0.2, other, POSE)
    assert len(both) == 2 and both[0] is other[0] and both[1].unseen_s == pytest.approx(0.1)


def test_a_walker_seen_all_along_accounts_for_their_own_memory_not_for_someone_else_s():
    """One person found accounts for one remembered person, the nearest: a walker 1.3 m from where a still person was
    last seen, within the memory's reach of both, is the walker found again, and the still person stays remembered
    (a person found was once taken for everyone remembered within reach)."""
    mem = memory()
    still = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5))), POSE).persons
    walker = DETECTOR.detect(cloud(blob((1.0, -0.5, 0.5))), POSE).persons
    mem.update(0.0, still + walker, POSE)
    on = DETECTOR.detect(cloud(blob((1.0, -0.3, 0.5))), POSE).persons       # 1.3 m from the still one, reach 2.3 m
    kept = mem.update(1.0, on, POSE)
    assert len(kept) == 2 and kept[0] is on[0] and kept[1].unseen_s == pytest.approx(1.0)
    assert np.allclose(kept[1].centroid, still[0].centroid) and mem.new == ()


def test_the_persons_forgotten_and_the_ones_nobody_remembered_are_reported():
    mem = memory()
    first = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5))), POSE).persons
    mem.update(0.0, first, POSE)
    assert mem.new == first and mem.expired == ()
    mem.update(1.0, (), POSE)
    newcomer = DETECTOR.detect(cloud(blob((-2.0, -2.0, 0.5))), POSE).persons
    assert mem.update(2.0, newcomer, POSE) == newcomer
    assert len(mem.expired) == 1 and mem.expired[0].person is first[0] and mem.expired[0].alone and mem.new == newcomer


def test_a_few_points_split_off_a_body_are_that_body_when_they_drop_out():
    """A frame shows a walker as a body and, 0.4 m off, a few points of their own that pass as a person; the next
    frame shows the body alone. Both remembered clusters are that body found again; the split one was not alone."""
    mem = memory()
    body = DETECTOR.detect(cloud(blob((1.0, 1.0, 0.5))), POSE).persons
    split = DETECTOR.detect(cloud(blob((1.0, 1.4, 0.5))), POSE).persons
    mem.update(0.0, body + split, POSE)
    on = DETECTOR.detect(cloud(blob((1.1, 1.05, 0.5))), POSE).persons
    assert mem.update(0.1, on, POSE) == on
    mem.update(3.0, (), POSE)
    assert [s.alone for s in mem.expired] == [True]       # the body, last seen alone at 0.1 s


def test_min_points_decides_what_is_clutter():
    strict = PersonDetector(replace(CONFIG.person, min_points=10), CONFIG.radar)
    det = strict.detect(cloud(blob((1.0, 1.0, 0.5))), POSE)
    assert not det.persons and det.clutter_points == 9


def test_cluster_labels_chain_points_within_the_radius():
    pts = np.array([[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0], [1.5, 0, 0], [1.6, 0, 0], [5, 5, 5]], float)
    labels = cluster_labels(pts, 0.25)
    assert labels[0] == labels[1] == labels[2]
    assert labels[3] == labels[4] != labels[0]
    assert len(set(labels.tolist())) == 3
    assert cluster_labels(pts[:1], 0.25).tolist() == [0]


def test_an_empty_cloud_has_no_persons():
    det = DETECTOR.detect(PointCloud.empty(), POSE)
    assert det.persons == () and det.counts()["in"] == 0


_points = st.integers(0, 60).flatmap(lambda n: st.tuples(
    arrays(np.float64, (n, 3), elements=st.floats(-4, 4)),
    arrays(np.float64, n, elements=st.floats(-10, 10)),
    arrays(np.float64, n, elements=st.floats(-10, 60) | st.just(np.nan)),
    arrays(np.float64, n, elements=st.floats(0, 10)),
))


@settings(max_examples=150)
@given(_points)
def test_every_point_is_accounted_for_and_persons_are_outside_the_arm(data):
    xyz, radial, snr, rng = data
    det = DETECTOR.detect(PointCloud(xyz, radial, snr, rng, np.zeros(len(xyz), np.int16), line_of_sight(xyz)), POSE)
    c = det.counts()
    assert c["snr"] + c["speed"] + c["range"] + c["arm"] + c["clutter"] + sum(p.points for p in det.persons) \
        == c["in"] == len(xyz)
    for p in det.persons:
        assert p.separation_m > CONFIG.person.self_margin_m
        assert p.approach_speed_mps >= 0.0
        assert p.points >= CONFIG.person.min_points
    assert [p.separation_m for p in det.persons] == sorted(p.separation_m for p in det.persons)


@settings(max_examples=100)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=st.floats(0, 2)),
       st.floats(0.05, 0.8))
def test_cluster_labels_are_the_connected_components_of_the_radius_graph(xyz, radius):
    labels = cluster_labels(xyz, radius)
    n = len(xyz)
    close = np.sqrt(((xyz[:, None] - xyz[None]) ** 2).sum(axis=2)) <= radius
    # brute force: flood fill over the adjacency matrix
    expected = -np.ones(n, int)
    for seed in range(n):
        if expected[seed] >= 0:
            continue
        expected[seed] = seed
        frontier = [seed]
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(close[i] & (expected < 0)):
                expected[j] = seed
                frontier.append(j)
    assert len(set(zip(labels.tolist(), expected.tolist(), strict=True))) == len(set(labels.tolist())) \
        == len(set(expected.tolist()))
    assert sorted(set(labels.tolist())) == list(range(len(set(labels.tolist()))))


def confirming() -> PersonMemory:
    return PersonMemory(2.0, CONFIG.person.cluster_radius_m, 2.0, confirm_within_s=0.2,
                        confirm_points=CONFIG.person.min_points)


def two_modules(center, arrival_a: float, arrival_b: float, n_a: int = 3, n_b: int = 1):
    """A 4-point cluster: `n_a` points from slot 1's frame (arrived `arrival_a`), `n_b` from slot 2's."""
    pts = blob(center, n=n_a + n_b, spread=0.05)
    c = PointCloud.concat([cloud(pts[:n_a], slot=1), cloud(pts[n_a:], slot=2)])
    return DETECTOR.detect(c, POSE).persons, {1: arrival_a, 2: arrival_b}


def test_a_cluster_one_measurement_shows_is_a_candidate_and_never_present_or_remembered():
    """Three weak detections of one module and one of its neighbour chained into a 4-point 'person' 0.6 m from
    the forearm for one frame of the realistic sensor's empty cell: it must neither stop the arm nor be held."""
    mem = confirming()
    ghost, frames = two_modules((0.8, 0.8, 1.0), 10.0, 9.97)
    assert len(ghost) == 1 and ghost[0].slot_points == ((1, 3), (2, 1))
    assert mem.update(10.0, ghost, POSE, frames) == () and mem.candidates == ghost and mem.new == ()
    # the same fused cloud judged again (a tick, a robot state, another slot's frame): the same measurement
    assert mem.update(10.01, ghost, POSE, {**frames, 3: 10.01}) == ()
    assert mem.update(10.5, (), POSE, {}) == () and mem.candidates == ()
    assert mem.update(13.0, (), POSE, {}) == () and mem.expired == ()        # nothing for the interlock to hold


def test_a_second_measurement_confirms_a_person_and_a_remembered_one_counts_at_once():
    mem = confirming()
    first, frames = two_modules((2.0, 0.0, 1.0), 10.0, 9.98, n_a=4, n_b=1)
    assert mem.update(10.0, first, POSE, frames) == ()
    # slot 1's next frame shows them 0.1 m on, slot 2's old frame still fused
    on, frames = two_modules((1.9, 0.0, 1.0), 10.067, 9.98, n_a=4, n_b=1)
    assert mem.update(10.067, on, POSE, frames) == on and mem.new == on and mem.candidates == ()
    # they drop out of a frame and come back: the memory knows them, no second wait
    assert len(mem.update(10.13, (), POSE, {1: 10.13, 2: 10.05})) == 1
    back, frames = two_modules((1.8, 0.0, 1.0), 10.2, 10.12, n_a=4, n_b=1)
    assert mem.update(10.2, back, POSE, frames) == back and mem.candidates == ()


def test_old_points_with_a_new_one_beside_them_do_not_confirm():
    """A module's frame stays in the fused cloud until its next: its three ghost points and one fresh detection of
    the neighbour beside them are not a second measurement of four points."""
    mem = confirming()
    ghost, frames = two_modules((0.8, 0.8, 1.0), 10.0, 9.97)
    mem.update(10.0, ghost, POSE, frames)
    again, frames = two_modules((0.8, 0.8, 1.0), 10.0, 10.03)             # slot 2's next frame, slot 1's old one
    assert mem.update(10.03, again, POSE, frames) == () and mem.candidates == again
    far, frames = two_modules((2.5, 0.8, 1.0), 10.07, 10.1, n_a=4)          # new frames, but 1.7 m away
    assert mem.update(10.1, far, POSE, frames) == ()


def test_an_unconfirmed_candidate_is_dropped_after_the_window():
    mem = confirming()
    first, frames = two_modules((2.0, 0.0, 1.0), 10.0, 9.98, n_a=4)
    mem.update(10.0, first, POSE, frames)
    late, frames = two_modules((2.0, 0.0, 1.0), 10.3, 10.28, n_a=4)         # 0.3 s on: a new first sighting
    assert mem.update(10.3, late, POSE, frames) == () and mem.candidates == late
    again, frames = two_modules((2.0, 0.0, 1.0), 10.37, 10.28, n_a=4)
    assert mem.update(10.37, again, POSE, frames) == again


def test_a_bodys_doppler_looks_are_one_per_module_without_the_swinging_limb():
    rng = np.random.default_rng(5)
    torso = rng.normal([3.0, 0.0, 1.2], 0.05, (10, 3))
    radial = np.r_[np.full(8, -1.0), 2.5, 2.6]              # two points of a limb swinging back
    looks = doppler_looks(np.zeros(10, int), line_of_sight(torso), radial)
    assert len(looks) == 1 and looks[0].points == 8 and looks[0].radial_mps == pytest.approx(-1.0)
    assert looks[0].los_xy[0] == pytest.approx(3.0 / np.hypot(3.0, 1.2), abs=0.03)    # the floor part of a unit
    two = doppler_looks(np.r_[np.zeros(5, int), np.ones(5, int)], line_of_sight(torso), np.full(10, -1.0))
    assert [look.slot for look in two] == [0, 1]
    assert doppler_looks(np.r_[np.zeros(8, int), 1, 1], line_of_sight(torso), np.full(10, -1.0))[0].slot == 0


def test_the_detector_gives_each_person_its_looks():
    xyz = np.random.default_rng(6).normal([3.0, 0.0, 1.0], 0.08, (12, 3))
    det = DETECTOR.detect(cloud(xyz, radial=-1.2), POSE)
    (person,) = det.persons
    assert len(person.doppler) == 1 and person.doppler[0].radial_mps == pytest.approx(-1.2)
