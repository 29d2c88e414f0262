"""The arm's work while a scenario plays: back and forth on a joint-space path, by speedJ through the robot link.

The path's home puts the flange where the radar scenes expect it (`hil.scenes.poses.DEFAULT_FLANGE_POSE`: 1.0 m up at
x = 0.5 m, tool down, slot 0 of the ring looking along +x), so the arm is aligned to the scenes, not the scenes to
the arm. From there the path swings the base ±0.35 rad while the flange rises and falls 5 cm (shoulder, elbow and
wrist 1 move with it, the tool stays vertical): the ring sweeps a 40° arc and the forearm moves relative to the ring,
so the radars see their own arm move. Waypoints come from a small numeric inverse kinematics of the same DH chain.

`ArmMotion` streams speedJ toward the current waypoint from its own thread, at the path's joint speed, slowing near
the waypoint and turning there. It commands only the shape of the motion: the speed the arm really moves at is the
controller's (the slider the safety path sets, the trajectory limiter, stops). It reads where the arm is from
`RobotLink.state()`, so it simply carries on after a protective stop is unlocked (the link uploads the control
script again when the next speedJ needs it).
"""

from __future__ import annotations

import math
import threading

import numpy as np

from hil.robot.kinematics import ArmModel, Vector, forward, jacobian, rotation_vector
from hil.scenes.poses import DEFAULT_FLANGE_POSE

#: Where the solver starts: shoulder up, elbow up, wrist down, facing +x (converges to the same branch on both arms).
IK_SEED = (math.pi, -1.9, 2.0, -1.7, -math.pi / 2, 0.0)
BASE_SWING_RAD = 0.35
LIFT_M = 0.05
JOINT_SPEED_RAD_S = 0.45        # the fastest joint along the path (the base) at slider 1.0
ACCELERATION_RAD_S2 = 1.5
COMMAND_PERIOD_S = 0.02
ARRIVED_RAD = 0.004


def solve_flange(arm: ArmModel, target: np.ndarray, seed: Vector = IK_SEED) -> np.ndarray:
    """Joint angles (wrapped to ±π) that put `arm`'s flange at the 4x4 `target` (damped least squares from `seed`);
    ValueError if they cannot."""
    q = np.array(seed, dtype=float)
    for _ in range(100):
        m = forward(arm, q)
        error = np.concatenate((target[:3, 3] - m[:3, 3], rotation_vector(target[:3, :3] @ m[:3, :3].T)))
        if float(np.abs(error).max()) < 1e-10:
            return (q + math.pi) % (2 * math.pi) - math.pi
        j = jacobian(arm, q)
        q = q + np.linalg.solve(j.T @ j + 1e-8 * np.eye(6), j.T @ error)
    raise ValueError(f"{arm.name}: no joint angles reach the flange pose {target[:3, 3].round(3).tolist()}")


def flange_at(z_m: float) -> np.ndarray:
    """The scenes' flange pose at height `z_m`."""
    pose = DEFAULT_FLANGE_POSE.copy()
    pose[2, 3] = z_m
    return pose


def home(arm: ArmModel) -> np.ndarray:
    """The joint angles of the scenes' flange pose."""
    return solve_flange(arm, DEFAULT_FLANGE_POSE)


def waypoints(arm: ArmModel) -> tuple[np.ndarray, np.ndarray]:
    """The path's two ends: the base turned -/+ `BASE_SWING_RAD` with the flange `LIFT_M` below / above home.
    Turning the base turns the whole arm about the base axis, so only joint 1 changes for it."""
    low = solve_flange(arm, flange_at(DEFAULT_FLANGE_POSE[2, 3] - LIFT_M), home(arm))
    high = solve_flange(arm, flange_at(DEFAULT_FLANGE_POSE[2, 3] + LIFT_M), home(arm))
    low[0] -= BASE_SWING_RAD
    high[0] += BASE_SWING_RAD
    return low, high


class ArmMotion:
    """Drives the arm back and forth between `ends` through `link` (a `RobotLink`): `start()`, then `close()`."""

    def __init__(self, link, ends: tuple[np.ndarray, np.ndarray], *, speed_rad_s: float = JOINT_SPEED_RAD_S,
                 acceleration_rad_s2: float = ACCELERATION_RAD_S2, period_s: float = COMMAND_PERIOD_S) -> None:
        self.link = link
        self.ends = (np.asarray(ends[0], float), np.asarray(ends[1], float))
        self.speed_rad_s = speed_rad_s
        self.acceleration_rad_s2 = acceleration_rad_s2
        self.period_s = period_s
        self.target = 1                     # heading for ends[1]
        self.legs = 0                       # waypoints reached so far
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="arm motion", daemon=True)

    def start(self) -> ArmMotion:
        self._thread.start()
        return self

    def close(self) -> None:
        self._closed.set()
        self._thread.join(timeout=2.0)

    def command(self, q: Vector) -> np.ndarray:
        """The joint speeds to send with the arm at `q`: along the path toward the target, slowing to arrive."""
        goal = self.ends[self.target]
        error = goal - np.asarray(q, float)
        remaining = float(np.abs(error).max())
        if remaining < ARRIVED_RAD:
            self.target = 1 - self.target
            self.legs += 1
            goal = self.ends[self.target]
            error = goal - np.asarray(q, float)
            remaining = float(np.abs(error).max())
        speed = min(self.speed_rad_s, math.sqrt(2.0 * self.acceleration_rad_s2 * remaining))
        return error / max(remaining, 1e-12) * speed

    def _run(self) -> None:
        while not self._closed.is_set():
            state = self.link.state()
            if state is not None:
                try:
                    self.link.speed_j(self.command(state.q).tolist(), self.acceleration_rad_s2)
                except (RuntimeError, ValueError):
                    pass                    # the link is restarting its child: the next period tries again
            self._closed.wait(self.period_s)
