"""Capsules around the arm: hand-computed poses, distances against brute force, velocities against the Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.robot.kinematics import UR10, UR10E, jacobian
from hil.safety.config import load_safety_config
from hil.safety.separation import LINK_OFFSETS_M, ArmCapsules, segment_distances

CONFIG = load_safety_config()


def capsules(arm=UR10):
    return ArmCapsules(arm, CONFIG.arm, CONFIG.tool)


def test_capsules_at_zero_pose_match_the_hand_computed_chain():
    # UR10 at q = 0 (standard DH): shoulder axis z1 = -y, the arm stretched along -x at the shoulder's height,
    # wrist 1 offset d4 along -y, wrist 2 down by d5, flange out by d6 along -y (flange at (-1.1843, -0.2561, 0.0116)).
    d1, a2, a3, d4, d5, d6 = 0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922
    up, fore = LINK_OFFSETS_M["UR10"]
    tool = CONFIG.tool.length_m
    pose = capsules().pose(np.zeros(6))
    expect = {
        "base": ((0, 0, 0), (0, 0, d1)),
        "shoulder": ((0, 0, d1), (0, -up, d1)),
        "upper_arm": ((0, -up, d1), (a2, -up, d1)),
        "elbow": ((a2, -up, d1), (a2, -fore, d1)),
        "forearm": ((a2, -fore, d1), (a2 + a3, -fore, d1)),
        "wrist_1": ((a2 + a3, -fore, d1), (a2 + a3, -d4, d1)),
        "wrist_2": ((a2 + a3, -d4, d1), (a2 + a3, -d4, d1 - d5)),
        "wrist_3": ((a2 + a3, -d4, d1 - d5), (a2 + a3, -d4 - d6, d1 - d5)),
        "tool": ((a2 + a3, -d4 - d6, d1 - d5), (a2 + a3, -d4 - d6 - tool, d1 - d5)),
    }
    assert pose.names == tuple(expect)
    for name, start, end in zip(pose.names, pose.start, pose.end, strict=True):
        np.testing.assert_allclose(start, expect[name][0], atol=1e-9, err_msg=name)
        np.testing.assert_allclose(end, expect[name][1], atol=1e-9, err_msg=name)
    np.testing.assert_allclose(pose.flange[:3, 3], (-1.1843, -0.256141, 0.0116), atol=1e-6)


def test_capsules_chain_without_gaps_in_any_pose():
    rng = np.random.default_rng(1)
    for arm in (UR10, UR10E):
        for q in rng.uniform(-np.pi, np.pi, (20, 6)):
            pose = capsules(arm).pose(q)
            np.testing.assert_allclose(pose.end[:-1], pose.start[1:], atol=1e-12)


def test_unknown_arm_is_refused():
    from dataclasses import replace
    with pytest.raises(ValueError, match="no link offsets"):
        ArmCapsules(replace(UR10, name="UR5"), CONFIG.arm, CONFIG.tool)


def brute_force(points, start, end, radius, samples=4001):
    t = np.linspace(0.0, 1.0, samples)
    out = np.full(len(points), np.inf)
    for a, b, r in zip(start, end, radius, strict=True):
        line = a + t[:, None] * (b - a)
        d = np.sqrt(((points[:, None, :] - line[None]) ** 2).sum(axis=2)).min(axis=1) - r
        out = np.minimum(out, d)
    return out


def test_distances_match_brute_force_sampling_of_the_capsules():
    rng = np.random.default_rng(7)
    pose = capsules(UR10E).pose(rng.uniform(-2, 2, 6))
    points = rng.uniform(-1.5, 1.5, (300, 3))
    dist, nearest = pose.distances(points)
    expected = brute_force(points, pose.start, pose.end, pose.radius)
    longest = np.linalg.norm(pose.end - pose.start, axis=1).max()
    assert np.all(dist <= expected + 1e-9)
    assert np.all(dist >= expected - longest / 4000)
    # the nearest capsule is one whose surface is that close
    own = segment_distances(points, pose.start, pose.end)[np.arange(len(points)), nearest] - pose.radius[nearest]
    np.testing.assert_allclose(own, dist)


def test_a_point_inside_a_capsule_has_a_negative_distance():
    pose = capsules().pose(np.zeros(6))
    mid = (pose.start[4] + pose.end[4]) / 2        # the forearm's axis
    dist, nearest = pose.distances(mid[None])
    assert dist[0] == pytest.approx(-CONFIG.arm.forearm_radius_m)
    assert pose.names[nearest[0]] == "forearm"


def test_no_points_no_distances():
    dist, nearest = capsules().pose(np.zeros(6)).distances(np.empty((0, 3)))
    assert dist.shape == (0,) and nearest.shape == (0,)


_vec = arrays(np.float64, 3, elements=st.floats(-3, 3))


@settings(max_examples=200)
@given(_vec, _vec, _vec)
def test_segment_distance_is_never_more_than_to_either_end_and_is_attained(p, a, b):
    d = segment_distances(p[None], a[None], b[None])[0, 0]
    assert d <= np.linalg.norm(p - a) + 1e-9 and d <= np.linalg.norm(p - b) + 1e-9
    samples = a + np.linspace(0, 1, 2001)[:, None] * (b - a)
    nearest_sample = np.sqrt(((samples - p) ** 2).sum(axis=1)).min()
    assert nearest_sample - np.linalg.norm(b - a) / 2000 - 1e-9 <= d <= nearest_sample + 1e-9


def test_flange_velocity_matches_the_jacobian():
    rng = np.random.default_rng(3)
    for arm in (UR10, UR10E):
        q, qd = rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)
        pose = capsules(arm).pose(q, qd)
        np.testing.assert_allclose(pose.velocity_of(-1, np.zeros(3))[0], jacobian(arm, q)[:3] @ qd, atol=1e-7)


def test_endpoint_velocities_match_the_motion_of_the_endpoints():
    rng = np.random.default_rng(4)
    q, qd = rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)
    model = capsules(UR10E)
    pose = model.pose(q, qd)
    dt = 1e-6
    later = model.pose(q + qd * dt)
    np.testing.assert_allclose(pose.start_velocity, (later.start - pose.start) / dt, atol=1e-4)
    np.testing.assert_allclose(pose.end_velocity, (later.end - pose.end) / dt, atol=1e-4)
    speeds = np.linalg.norm(np.concatenate((pose.start_velocity, pose.end_velocity)), axis=1)
    assert pose.max_speed_mps == pytest.approx(speeds.max())


def test_surface_points_move_with_their_links_as_rigid_bodies():
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)
    model = capsules(UR10E)
    pose, dt = model.pose(q, qd), 1e-6
    later = model.pose(q + qd * dt)
    capsule = np.arange(len(pose.radius))
    # a point off each capsule's axis, fixed in the capsule's link frame
    points = 0.5 * (pose.start + pose.end) + pose.radius[:, None] * rng.standard_normal((len(capsule), 3))
    f = pose.link_frames
    local = np.einsum("nji,nj->ni", pose.frames[f, :3, :3], points - pose.frames[f, :3, 3])
    moved = np.einsum("nij,nj->ni", later.frames[f, :3, :3], local) + later.frames[f, :3, 3]
    np.testing.assert_allclose(pose.surface_velocities(points, capsule), (moved - points) / dt, atol=1e-4)
    # both ends of every capsule are fixed in its link: their velocities are the endpoint velocities
    np.testing.assert_allclose(pose.surface_velocities(pose.end, capsule), pose.end_velocity, atol=1e-9)
    np.testing.assert_allclose(pose.surface_velocities(pose.start, capsule), pose.start_velocity, atol=1e-9)


def test_an_arm_at_rest_has_no_speed():
    pose = capsules().pose(np.ones(6), np.zeros(6))
    assert pose.max_speed_mps == 0.0
    assert not pose.frame_rates.any()


def test_base_rotation_speed_is_radius_times_rate():
    pose = capsules(UR10).pose(np.zeros(6), (0.5, 0, 0, 0, 0, 0))
    tool_tip = pose.end[-1]
    assert np.linalg.norm(pose.end_velocity[-1]) == pytest.approx(0.5 * np.hypot(tool_tip[0], tool_tip[1]))


def test_frame_rates_match_a_finite_difference_of_the_frames():
    from hil.robot.kinematics import joint_frames
    from hil.safety.separation import frame_rates
    rng = np.random.default_rng(11)
    for arm in (UR10, UR10E):
        q, qd = rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6)
        h = 1e-6
        numeric = (joint_frames(arm, q + qd * h) - joint_frames(arm, q - qd * h)) / (2 * h)
        np.testing.assert_allclose(frame_rates(joint_frames(arm, q), qd), numeric, atol=1e-6)


@pytest.mark.parametrize("arm", [UR10, UR10E], ids=lambda a: a.name)
def test_the_capsules_along_a_trajectory_are_each_states_capsules(arm):
    caps = ArmCapsules(arm, CONFIG.arm, CONFIG.tool)
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (50, 6))
    start, end, frames = caps.along(q)
    for k in (0, 17, 49):
        pose = caps.pose(q[k])
        assert np.allclose(start[k], pose.start) and np.allclose(end[k], pose.end)
        assert np.allclose(frames[k, -1], pose.flange)
    with pytest.raises(ValueError, match="joint values"):
        caps.along(q[:, :5])
