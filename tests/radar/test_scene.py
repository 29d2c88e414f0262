"""The scene: paths and bodies, ground truth, and what a module reports of them (FOV, windows, quantisation,
aliasing, SNR against range, front surface, clutter, point counts)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.board import PROFILES_DIR, load_board
from hil.errors import InputError
from hil.radar.derived import MAX_POINTS
from hil.radar.firmware import run_lines
from hil.scenes.bodies import Body, Person, Reflector
from hil.scenes.catalog import SCENES, make_scene
from hil.scenes.paths import BackAndForth, FigureEight, Standing
from hil.scenes.poses import StaticPose
from hil.scenes.scene import Scene
from hil.scenes.sensing import Echoes, Sensing, clutter_removed, detect

BOARD = load_board()
#: SDK 3.5 `profile_3d_aop.cfg`: 256 samples at 12.5 Msps, 156 MHz/us, 3 TX x 32 loops.
AOP = Sensing(range_bin_m=0.0469, range_bins=256, max_range_m=9.6, doppler_bins=32, max_velocity_mps=13.4)
#: The ring's configuration (reference rig): 496 samples at 2.583 Msps, 20 MHz/us, 128 loops: fine Doppler.
RING = Sensing(range_bin_m=0.0378, range_bins=512, max_range_m=15.5, doppler_bins=128, max_velocity_mps=2.0)


def module_pose(slot: int = 0) -> np.ndarray:
    return StaticPose().flange_pose(0.0) @ BOARD.ring.ring_to_flange() @ BOARD.slot(slot).extrinsic()


def to_world(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points[:, :3].astype(float) @ pose[:3, :3].T + pose[:3, 3]


def quiet(*people: Person, reflectors=()) -> Scene:
    """A clean scene without false detections, so every point comes from a body or a reflector."""
    return Scene(people, reflectors, t0=0.0, false_alarms_per_frame=0.0, realism="ideal")


def frames(scene: Scene, sensing: Sensing, times, slot: int = 0, seed: int = 1):
    rng = np.random.default_rng(seed)
    pose = module_pose(slot)
    for t in times:
        yield t, pose, *scene.detections(pose, sensing, t, rng)


def ahead(range_m: float, across_m: float = 0.0) -> tuple[float, float]:
    """Floor point in front of slot 0 of the default pose (slot 0 sits at x = 0.55 and looks along +x)."""
    return (0.55 + range_m, across_m)


# ------------------------------------------------------------------------------------------------ poses and truth
def test_default_pose_puts_slot_0_level_and_looking_along_x():
    pose = module_pose(0)
    assert np.allclose(pose[:3, 1], [1, 0, 0], atol=1e-9)          # boresight
    assert np.allclose(pose[:3, 2], [0, 0, 1], atol=1e-9)          # module up is world up
    assert pose[2, 3] == pytest.approx(1.045)
    assert np.allclose(module_pose(3)[:3, 1], [-1, 0, 0], atol=1e-9)


def test_back_and_forth_walks_there_and_back_at_its_speed():
    path = BackAndForth((0.0, 0.0), (3.0, 0.0), speed_mps=1.5, dwell_s=1.0)
    assert path.period_s == pytest.approx(6.0)
    assert np.allclose(path.at(1.0).xy, [1.5, 0.0])
    assert path.at(2.5).speed_mps == 0.0 and np.allclose(path.at(2.5).xy, [3.0, 0.0])
    back = path.at(4.0)
    assert np.allclose(back.xy, [1.5, 0.0]) and math.cos(back.heading_rad) == pytest.approx(-1.0)
    assert np.allclose(path.at(7.0).xy, path.at(1.0).xy)             # periodic


def test_figure_eight_laps_every_10_s_and_crosses_its_centre():
    path = FigureEight((3.0, 0.0), length_m=2.4, width_m=1.6, lap_s=10.0)
    for t in (0.0, 1.3, 7.7):
        assert np.allclose(path.at(t).xy, path.at(t + 10.0).xy)
        assert path.at(t + 10.0).walked_m == pytest.approx(path.at(t).walked_m + path.lap_length_m)
    assert np.allclose(path.at(0.0).xy, [3.0, 0.0]) and np.allclose(path.at(5.0).xy, [3.0, 0.0], atol=1e-9)
    xs = np.array([path.at(t).xy[0] for t in np.linspace(0, 10, 201)])
    assert xs.min() == pytest.approx(1.8, abs=0.01) and xs.max() == pytest.approx(4.2, abs=0.01)


def test_ground_truth_follows_the_path_and_its_speed():
    scene = quiet(Person(BackAndForth(ahead(1.0), ahead(4.0), speed_mps=1.2)))
    truth = scene.people_at(1.0)[0]
    assert truth.centre[:2] == pytest.approx([0.55 + 2.2, 0.0], abs=0.05)
    assert 0.9 < truth.centre[2] < 1.3
    assert truth.velocity[0] == pytest.approx(1.2, abs=0.15) and abs(truth.velocity[1]) < 0.05
    assert [c.name for c in truth.capsules][:2] == ["torso", "head"]


def test_truth_distance_is_zero_inside_and_measured_from_the_surface():
    truth = quiet(Person(Standing(ahead(2.0)))).people_at(0.0)[0]
    assert truth.distance_to(truth.centre)[0] == 0.0
    front = truth.centre + np.array([-1.0, 0.0, 0.0])          # 1 m before the spine of a person facing -x
    torso = truth.capsules[0]
    chest = 1.0 - Body().torso_forward_m - torso.radius_m
    assert truth.min_distance(front) == pytest.approx(chest, abs=0.02)


def test_walking_limbs_swing_and_standing_limbs_do_not():
    walker = Person(BackAndForth(ahead(1.0), ahead(4.0), speed_mps=1.2))
    stander = Person(Standing(ahead(2.0)))
    swing = [walker.skeleton(t)[1][6][0] - walker.skeleton(t)[0][6][0] for t in np.linspace(0.2, 2.0, 40)]
    assert np.ptp(swing) > 0.2                                            # a shank swings
    still = [stander.skeleton(t)[1][6][0] for t in np.linspace(0, 2.0, 40)]
    assert np.ptp(still) < 1e-3                                           # only the ankle's share of the sway
    head = [stander.skeleton(t)[1][1][0] for t in np.linspace(0, 5.0, 100)]
    assert 0.01 < np.ptp(head) < 0.05                                     # postural sway at the head


def test_unknown_scene_names_the_known_ones():
    with pytest.raises(InputError, match="figure_eight"):
        make_scene("nope")


@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_named_scene_builds_with_its_clock(name):
    scene = make_scene(name, t0=123.0)
    assert scene.name == name and scene.time(124.5) == pytest.approx(1.5)
    assert (len(scene.people) == 0) == (name in ("empty", "cell_empty"))


# ------------------------------------------------------------------------------------------------ what a radar sees
def test_points_lie_on_the_front_surface_of_the_body():
    scene = quiet(Person(Standing(ahead(2.0), facing_rad=math.pi)))
    offsets, near = [], []
    for t, pose, points, _ in frames(scene, AOP, np.linspace(0, 3, 31)):
        truth = scene.people_at(t)[0]
        world = to_world(pose, points)
        near.append(truth.distance_to(world))
        offsets.append(truth.centre[0] - world[:, 0])        # toward the radar (which looks along +x)
    near, offsets = np.concatenate(near), np.concatenate(offsets)
    assert np.median(near) < 0.1                             # on the body (within quantisation), not inside it
    assert np.mean(offsets > 0) > 0.9                        # in front of the skeleton, never its centre
    assert np.percentile(offsets, 90) == pytest.approx(0.20, abs=0.05)   # the chest: about 0.2 m before it


def test_nothing_outside_the_field_of_view_is_seen():
    # Directly behind slot 0 (in front of slot 3) and far to its side: slot 0 sees neither.
    behind = Person(Standing((-2.0, 0.0), facing_rad=0.0))
    side = Person(Standing((0.6, 3.0), facing_rad=-math.pi / 2))      # 89 deg off boresight
    scene = quiet(behind, side)
    assert all(len(p) == 0 for *_, p, _ in frames(scene, AOP, np.linspace(0, 2, 11)))
    assert sum(len(p) for *_, p, _ in frames(scene, AOP, np.linspace(0, 2, 11), slot=3)) > 0


def test_nothing_beyond_max_range_is_seen():
    limited = Sensing(**{**AOP.__dict__, "max_range_m": 3.0})
    scene = quiet(Person(Standing(ahead(2.0))), Person(Standing(ahead(5.0, 0.8)), id=1))
    ranges = np.concatenate([np.linalg.norm(p[:, :3], axis=1) for *_, p, _ in frames(scene, limited, range(10))])
    assert len(ranges) and ranges.max() <= 3.0 + 1e-3
    assert ranges.min() < 2.2


def test_positions_are_quantised_to_the_range_bin_and_angle_grid():
    scene = quiet(Person(BackAndForth(ahead(1.5), ahead(4.0))))
    for *_, points, _ in frames(scene, AOP, np.linspace(0, 4, 9)):
        r = np.linalg.norm(points[:, :3].astype(float), axis=1)
        bins = r / AOP.range_bin_m
        assert np.allclose(bins, np.rint(bins), atol=1e-3)
        step = 2.0 / AOP.angle_bins
        for axis in (0, 2):
            grid = points[:, axis] / r / step
            assert np.allclose(grid, np.rint(grid), atol=1e-3)


def test_velocity_is_radial_negative_when_approaching_and_quantised():
    scene = quiet(Person(BackAndForth(ahead(4.5), ahead(1.0), speed_mps=1.2)))
    v = np.concatenate([p[:, 3] for *_, p, _ in frames(scene, RING, np.linspace(0.3, 2.5, 12))])
    steps = v / RING.velocity_bin_mps
    assert np.allclose(steps, np.rint(steps), atol=1e-3)
    assert np.median(v) == pytest.approx(-1.2, abs=0.3)           # the body comes at the radar


def test_velocity_aliases_beyond_the_max_velocity():
    slow = Sensing(**{**RING.__dict__, "max_velocity_mps": 1.0})
    scene = quiet(Person(BackAndForth(ahead(5.0), ahead(0.8), speed_mps=2.5)))   # 2.5 m/s toward the radar
    v = np.concatenate([p[:, 3] for *_, p, _ in frames(scene, slow, np.linspace(0.2, 1.4, 13))])
    assert v.min() >= -1.0 - 1e-6 and v.max() < 1.0
    # -2.5 m/s wraps to -2.5 + 2 = -0.5 m/s: the torso shows there, not at the true speed.
    assert np.median(v) == pytest.approx(-0.5, abs=0.25)


def test_snr_falls_with_range_as_the_radar_equation_says():
    every_cell = Sensing(**{**AOP.__dict__, "threshold_db": -50.0})   # no CFAR cut to bias the far median

    def median_snr(range_m: float) -> float:
        scene = quiet(Person(Standing(ahead(range_m))))
        return float(np.median(np.concatenate([s[:, 0] for *_, s in frames(scene, every_cell, range(30))]))) / 10

    near, far = median_snr(1.5), median_snr(4.5)
    expected = 40 * math.log10(4.5 / 1.5)                           # 19 dB for 1/R^4
    assert near - far == pytest.approx(expected, abs=6.0)


def test_static_clutter_shows_only_without_clutter_removal():
    wall = [Reflector((4.5, y, 1.0), 3.0) for y in (-0.5, 0.0, 0.5)]
    scene = quiet(reflectors=wall)
    on = Sensing(**{**AOP.__dict__, "clutter_removal": True})
    seen = sum(len(p) for *_, p, _ in frames(scene, AOP, range(10)))
    removed = sum(len(p) for *_, p, _ in frames(scene, on, range(10)))
    assert seen >= 20 and removed == 0


def test_a_moving_module_sees_static_clutter_move():
    scene = quiet(reflectors=[Reflector((4.0, 0.0, 1.045), 3.0)])
    pose = module_pose(0)
    rng = np.random.default_rng(2)
    points, _ = scene.detections(pose, AOP, 0.0, rng, module_velocity=np.array([1.0, 0.0, 0.0]))
    assert len(points) and np.all(np.abs(points[:, 3] + 1.0) <= AOP.velocity_bin_mps)   # closing at 1 m/s


def test_cfar_and_aoa_windows_limit_the_points():
    windowed = Sensing(**{**AOP.__dict__, "range_window_m": (1.0, 2.5), "velocity_window_mps": (-0.5, 0.5),
                          "azimuth_window_deg": (-10.0, 10.0), "elevation_window_deg": (-20.0, 20.0)})
    scene = Scene([Person(BackAndForth(ahead(1.0), ahead(4.0))), Person(Standing(ahead(2.0, 0.3)), id=1)],
                  t0=0.0, false_alarms_per_frame=3.0)
    pts = np.concatenate([p for *_, p, _ in frames(scene, windowed, np.linspace(0, 3, 16))])
    assert len(pts)
    r = np.linalg.norm(pts[:, :3], axis=1)
    az = np.degrees(np.arctan2(pts[:, 0], pts[:, 1]))
    el = np.degrees(np.arcsin(pts[:, 2] / r))
    assert r.min() >= 1.0 and r.max() <= 2.5
    assert np.abs(pts[:, 3]).max() <= 0.5
    assert np.abs(az).max() <= 10.0 + 1e-3 and np.abs(el).max() <= 20.0 + 1e-3


def test_point_counts_are_like_the_reference_rig():
    standing = quiet(Person(Standing(ahead(2.0))))
    walking = quiet(Person(FigureEight(ahead(2.6), lap_s=10.0)))
    n_standing = [len(p) for *_, p, _ in frames(standing, RING, np.linspace(0, 10, 51))]
    n_walking = [len(p) for *_, p, _ in frames(walking, RING, np.linspace(0, 10, 51))]
    assert 8 <= np.mean(n_standing) <= 40 and min(n_standing) >= 8     # "about 20 standing, at least 8"
    assert np.mean(n_walking) > 1.5 * np.mean(n_standing)
    assert 80 <= max(n_walking) <= MAX_POINTS                          # "up to about 140 walking"


def test_standing_still_shows_breathing_velocity_spikes():
    scene = quiet(Person(Standing(ahead(1.5))))
    fine = Sensing(**{**RING.__dict__, "clutter_removal": True})
    v = np.concatenate([p[:, 3] for *_, p, _ in frames(scene, fine, np.arange(0, 9, 0.005))])
    assert len(v) and np.abs(v).max() == pytest.approx(0.15, abs=0.07)


def test_clutter_removal_keeps_what_a_slow_reflector_changes_over_the_frame():
    ring_ssm = Sensing.of(run_lines((PROFILES_DIR / "ring_ssm.cfg").read_text().splitlines()).running.subframes[0])
    vbin = ring_ssm.velocity_bin_mps
    echoes = Echoes(np.full(4, 2.0), np.array([0.0, 0.05, -0.05, 1.0]) * vbin, np.zeros(4), np.zeros(4), np.ones(4))
    power, d_idx = clutter_removed(echoes, ring_ssm, np.array([0, 0, 0, 1]))
    assert power[0] == 0.0                                                # at rest: gone
    assert 10 * np.log10(power[1]) == pytest.approx(-21.0, abs=0.5)       # 1 - sinc^2(0.05)
    assert power[3] == pytest.approx(1.0)                                 # a whole bin off zero: all of it
    assert list(d_idx) == [1, 1, -1, 1]                                   # beside the zero bin, on its side


@pytest.mark.parametrize("range_m", [1.0, 1.5, 2.0])
def test_a_person_standing_still_stays_visible_through_clutter_removal(range_m):
    """The reference rig saw a standing person in every frame; with the ring cfg, sway and breathing give the
    module a few points in most frames up close, and a module never goes a second blind to them."""
    ring_ssm = run_lines((PROFILES_DIR / "ring_ssm.cfg").read_text().splitlines()).running.subframes[0]
    scene = quiet(Person(Standing(ahead(range_m))))
    counts = np.array([len(p) for *_, p, _ in frames(scene, ring_ssm, np.arange(0, 20, 1 / 15))])
    assert np.mean(counts > 0) > 0.6
    blind = np.diff(np.flatnonzero(np.concatenate(([1], counts, [1])))).max() - 1
    assert blind < 15, f"{blind} frames in a row without a point"


def test_the_default_scene_is_seen_by_slot_0_in_every_frame():
    scene = make_scene("default", t0=0.0, realism="ideal")      # a real walker drops out: test_realism.py
    rng = np.random.default_rng(5)
    pose = module_pose(0)
    ring_ssm = run_lines((PROFILES_DIR / "ring_ssm.cfg").read_text().splitlines()).running.subframes[0]
    for sensing in (AOP, RING, Sensing(**{**AOP.__dict__, "clutter_removal": True}), ring_ssm):
        for t in np.arange(0.0, 12.0, 0.1):
            points, _ = scene.detections(pose, sensing, t, rng)
            truth = scene.people_at(t)[0]
            on_body = truth.distance_to(to_world(pose, points)) < 0.15
            assert on_body.sum() >= 3, f"t={t:.1f}: only {on_body.sum()} points on the walker"
            assert 1.4 < np.linalg.norm(truth.centre[:2] - pose[:2, 3]) < 4.1


def test_false_detections_appear_without_any_target():
    scene = Scene([], [], t0=0.0, false_alarms_per_frame=2.0, realism="ideal")
    counts = [len(p) for *_, p, _ in frames(scene, AOP, range(200))]
    assert np.mean(counts) == pytest.approx(2.0, abs=0.5)
    stricter = Sensing(**{**AOP.__dict__, "threshold_db": 25.0})
    assert np.mean([len(p) for *_, p, _ in frames(scene, stricter, range(200))]) < 0.6


def test_same_seed_same_points():
    scene = make_scene("two_people", t0=0.0)
    a = [p for *_, p, _ in frames(scene, AOP, np.linspace(0, 2, 5), seed=9)]
    b = [p for *_, p, _ in frames(scene, AOP, np.linspace(0, 2, 5), seed=9)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@settings(max_examples=60)
@given(
    t=st.floats(-1e3, 1e5, allow_nan=False),
    slot=st.integers(0, 5),
    range_bins=st.sampled_from([16, 64, 256, 1022]),
    doppler_bins=st.sampled_from([8, 16, 128]),
    bin_m=st.floats(0.005, 0.5),
    vmax=st.floats(0.05, 30.0),
    threshold=st.floats(0.0, 100.0),
    clutter=st.booleans(),
    multi=st.one_of(st.none(), st.floats(0.0, 1.0)),
    name=st.sampled_from(sorted(SCENES)),
)
def test_any_configuration_and_time_give_well_formed_points(t, slot, range_bins, doppler_bins, bin_m, vmax,
                                                            threshold, clutter, multi, name):
    s = Sensing(range_bin_m=bin_m, range_bins=range_bins, max_range_m=bin_m * range_bins,
                doppler_bins=doppler_bins, max_velocity_mps=vmax, threshold_db=threshold,
                clutter_removal=clutter, multi_object_threshold=multi)
    points, side = make_scene(name, t0=0.0).detections(module_pose(slot), s, t, np.random.default_rng(0))
    assert points.dtype == np.float32 and points.shape[1:] == (4,) and side.dtype == np.int16
    assert len(points) == len(side) <= MAX_POINTS
    assert np.all(np.isfinite(points))
    assert np.all(np.abs(points[:, 3]) <= vmax + 1e-3)
    assert np.all(np.linalg.norm(points[:, :3], axis=1) <= bin_m * range_bins + 1e-3)


def test_a_running_subframe_gives_what_its_cfg_lets_the_module_see():
    ring_ssm = run_lines((PROFILES_DIR / "ring_ssm.cfg").read_text().splitlines()).running.subframes[0]
    s = Sensing.of(ring_ssm, fov_azimuth_deg=120.0)
    assert s.range_bin_m == pytest.approx(0.09766, abs=1e-5) and (s.range_bins, s.doppler_bins) == (128, 64)
    assert s.max_velocity_mps == pytest.approx(6.57, abs=0.01) and s.clutter_removal
    assert s.range_window_m == (0.2, 8.0) and s.velocity_window_mps == (-6.5, 6.5)
    assert s.azimuth_window_deg == (-65.0, 65.0) and s.multi_object_threshold == 0.5
    assert s.threshold_db == 15.0 and s.fov_azimuth_deg == 120.0
    assert Sensing.of(s) is s
    lines = [line for line in (PROFILES_DIR / "ring_ssm.cfg").read_text().splitlines()
             if not line.startswith("profileCfg")]
    no_profile = run_lines(lines).attempted                    # what sensorStart assembled, and refused
    assert Sensing.of(no_profile.subframes[0]) is None


def test_detect_of_no_echoes_is_empty():
    from hil.scenes.sensing import Echoes

    points, side = detect(Echoes.empty(), AOP, np.random.default_rng(0), false_alarms_per_frame=0.0)
    assert points.shape == (0, 4) and side.shape == (0, 2)


def test_body_parameters_change_the_body():
    tall = Person(Standing(ahead(2.0)), body=Body(height_m=1.95)).truth(0.0)
    short = Person(Standing(ahead(2.0)), body=Body(height_m=1.55)).truth(0.0)
    head = lambda truth: truth.capsules[1].a[2]  # noqa: E731
    assert head(tall) - head(short) > 0.3
