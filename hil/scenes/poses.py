"""Where the tool flange is at a given time: a still flange, or one following a moving arm's joint state."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from hil.errors import InputError
from hil.robot.kinematics import ArmModel, forward

if TYPE_CHECKING:
    pass


class PoseSource(Protocol):
    """Where the robot's tool flange is: a 4x4 flange -> world transform at monotonic time t.

    The emulator asks for the instant a frame's chirps begin, a few milliseconds before it comes (it computes the
    frame ahead), and 2.5 ms either side of it for the module's own velocity: a live source (the UR emulator's
    state) answers with its latest pose, or extrapolates."""

    def flange_pose(self, t: float) -> np.ndarray: ...


#: The default flange pose: 1.0 m up at x = 0.5 m, tool pointing down; slot 0 of the ring then looks along +x.
DEFAULT_FLANGE_POSE = np.array([
    [0.0, -1.0, 0.0, 0.5],
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 1.0],
    [0.0, 0.0, 0.0, 1.0],
])


@dataclass(frozen=True)
class StaticPose:
    """A flange that does not move (default: `DEFAULT_FLANGE_POSE`)."""

    matrix: np.ndarray = field(default_factory=lambda: DEFAULT_FLANGE_POSE.copy())

    def flange_pose(self, t: float) -> np.ndarray:
        return self.matrix


JointState = tuple[Sequence[float], Sequence[float], float]     # q [rad], qd [rad/s], when it held (monotonic s)


class JointStatePose:
    """The flange of an arm that moves: forward kinematics of a live joint state (`state()` gives the newest q, qd
    and the monotonic time it held, e.g. from the robot's RTDE stream), extrapolated with qd to the instant asked,
    at most `horizon_s` either way (beyond that the state is too old to extrapolate from). So a frame's chirps see
    the arm where it is then, and the module's finite-difference velocity is the arm's own. `joints(t)` gives q and
    qd at t for whatever else follows the arm (`ArmReflector`)."""

    def __init__(self, arm: ArmModel, state: Callable[[], JointState | None], *, horizon_s: float = 0.05) -> None:
        self.arm = arm
        self.state = state
        self.horizon_s = horizon_s

    def joints(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        held = self.state()
        if held is None:
            raise InputError("no joint state yet: the arm's pose is unknown")
        q, qd, at = held
        speeds = np.asarray(qd, float)
        dt = min(max(t - at, -self.horizon_s), self.horizon_s)
        return np.asarray(q, float) + speeds * dt, speeds

    def flange_pose(self, t: float) -> np.ndarray:
        return forward(self.arm, self.joints(t)[0])


