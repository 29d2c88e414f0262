"""The ring riding a moving arm, as the scenarios need the radar emulator to show it: routes that bring people in,
a pose that follows a joint state, the arm's own links as a reflector, and a module child process that follows a UR
emulator's arm over RTDE and switches scenes while it runs."""

from __future__ import annotations

import time

import numpy as np
import pytest

from fixtures.waits import wait_for
from hil.board import PROFILES_DIR, load_board
from hil.errors import InputError
from hil.radar.console import RadarCli
from hil.radar.emulator.host import FollowRobot, ModuleProcess
from hil.radar.firmware import run_lines
from hil.radar.reader import FrameReader
from hil.robot.kinematics import UR10E, forward
from hil.safety.config import load_safety_config
from hil.safety.separation import ArmCapsules
from hil.scenarios.motion import home
from hil.scenes.bodies import ArmReflector
from hil.scenes.catalog import make_scene
from hil.scenes.paths import PathState, Route
from hil.scenes.poses import JointStatePose
from hil.scenes.scene import Scene
from hil.scenes.sensing import Sensing

BOARD = load_board()
CONFIG = load_safety_config()
CAPSULES = ArmCapsules(UR10E, CONFIG.arm, CONFIG.tool)
RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
SENSING = Sensing.of(run_lines(RING_CFG.read_text().splitlines()).running.subframes[0])


def test_a_route_walks_its_legs_waits_and_then_follows_on():
    class Onward:
        def at(self, t):
            return PathState(np.array([9.0, 9.0 + t]), 0.0, 0.0, 1.0)

    route = Route((0.0, 0.0), [((3.0, 0.0), 1.5, 1.0), ((3.0, 4.0), 2.0, 0.0)], then=Onward())
    assert route.duration_s == pytest.approx(2.0 + 1.0 + 2.0)
    assert np.allclose(route.at(-5.0).xy, (0.0, 0.0)) and route.at(-5.0).speed_mps == 0.0
    assert np.allclose(route.at(1.0).xy, (1.5, 0.0)) and route.at(1.0).speed_mps == pytest.approx(1.5)
    assert np.allclose(route.at(2.5).xy, (3.0, 0.0)) and route.at(2.5).speed_mps == 0.0       # waiting
    mid = route.at(4.0)
    assert np.allclose(mid.xy, (3.0, 2.0)) and mid.heading_rad == pytest.approx(np.pi / 2)
    assert mid.walked_m == pytest.approx(3.0 + 2.0)
    assert np.allclose(route.at(6.0).xy, (9.0, 10.0))                  # on the path that follows
    with pytest.raises(ValueError, match="positive speed"):
        Route((0.0, 0.0), [((1.0, 0.0), 0.0, 0.0)])


def test_a_joint_state_pose_extrapolates_within_its_horizon():
    q, qd = np.array(home(UR10E)), np.array([0.5, 0, 0, 0, 0, 0])
    pose = JointStatePose(UR10E, lambda: (q, qd, 10.0), horizon_s=0.05)
    assert np.allclose(pose.joints(10.02)[0], q + qd * 0.02)
    assert np.allclose(pose.joints(11.0)[0], q + qd * 0.05)            # no farther than the horizon
    assert np.allclose(pose.flange_pose(10.0), forward(UR10E, q))
    with pytest.raises(InputError, match="no joint state"):
        JointStatePose(UR10E, lambda: None).flange_pose(0.0)


def _arm_points(qd, frames: int = 30) -> tuple[int, float]:
    """Points every module reports of the arm alone at home moving at `qd`: how many, and the farthest from its
    capsules (m)."""
    q = np.array(home(UR10E))
    pose = CAPSULES.pose(q, qd)
    scene = Scene([], [], t0=0.0, false_alarms_per_frame=0.0, arm=ArmReflector(lambda t: pose), realism="ideal")
    rng = np.random.default_rng(7)
    count, farthest = 0, 0.0
    to_flange = BOARD.ring.ring_to_flange()
    for slot in BOARD.slots:
        mount = to_flange @ slot.extrinsic()
        module = pose.flange @ mount
        velocity = pose.velocity_of(-1, mount[:3, 3])[0]
        for k in range(frames):
            pts, _ = scene.detections(module, SENSING, k / 15, rng, module_velocity=velocity)
            if len(pts):
                world = pts[:, :3].astype(float) @ module[:3, :3].T + module[:3, 3]
                farthest = max(farthest, float(pose.distances(world)[0].max()))
                count += len(pts)
    return count, farthest


def test_the_radars_see_their_own_arm_move_and_not_an_arm_that_moves_with_them():
    lifting, far = _arm_points(np.array([0.0, 0.3, -0.6, 0.3, 0.0, 0.0]))
    turning, _ = _arm_points(np.array([0.45, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert lifting > 50, "joints moving between the ring and a link make that link show"
    assert far < 0.2, "every echo of the arm lies on (or a radar cell from) its capsules"
    assert turning < lifting / 5, "a base turn moves the ring and the whole arm together: zero Doppler, removed"


@pytest.mark.slow
def test_a_module_process_rides_on_the_ur_emulators_arm_and_switches_scenes(ur_emulator):
    q = np.array(home(UR10E))
    ur_emulator.set_q(q.tolist())
    # a walker 2 s into the approach: about 3 m in front of slot 0; the clean sensor, whose room echoes nothing, so
    # the point counts show where slot 0 looks and nothing else
    scene = make_scene("cell_approach_leave", t0=time.monotonic() - 2.0, realism="ideal")
    with ModuleProcess([0], scene=scene, pose=FollowRobot(ur_emulator.host, "e"), boot_delay_s=0.05) as host:
        host.set_power(0, True)
        ports = wait_for(lambda: host.ports(0), 10.0, "slot 0's ports")
        with RadarCli(ports[0], timeout_s=10.0, start_timeout_s=10.0) as cli, FrameReader(ports[1]) as reader:
            cli.configure(RING_CFG)

            def points(n: int = 12) -> float:
                reader.get(5.0)
                return float(np.mean([len(reader.get(5.0).points) for _ in range(n)]))

            facing = points()
            q[0] += np.pi                                   # the arm turns around: slot 0 now looks along -x
            ur_emulator.set_q(q.tolist())
            # the child follows the arm through its own RTDE reader: on a loaded machine some frames still show the
            # old pose, so the turn has until the deadline to show
            deadline = time.monotonic() + 5.0
            while (away := points()) >= facing / 4 and time.monotonic() < deadline:
                pass
            host.set_scene(make_scene("cell_far_walker", realism="ideal"))   # someone 7 m out along -x
            behind = points()
        with pytest.raises(InputError, match="unknown scene 'nowhere'"):
            host.request("scene", name="nowhere", t0=0.0)
    assert facing > 8, f"the walker in front: {facing:.1f} points per frame"
    assert away < facing / 4, f"the arm turned away from the walker: {away:.1f} points per frame"
    assert behind > 2 * max(away, 0.5), f"the new scene's walker is where slot 0 now looks: {behind:.1f}"
