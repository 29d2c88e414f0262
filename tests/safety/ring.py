"""A synthetic ring for supervisor tests: six staggered radars, a robot state stream and a person, all plain data.

`RingDriver` advances time in small steps and feeds the supervisor what a running path would: a robot state every
step, each slot's frame at its own phase of the frame period (points where the slot sees the person), ticks at the
supervisor's deadlines. Its robot honours the protective stop and the 5 s unlock rule, and its Safeguard Stop input
follows the CAN demand; an unlock and a demand may reach the robot some time after they are sent (`unlock_lag_s`,
`outputs_lag_s`: the RTDE round trip, the SRDO pair and the module's output response). Frames are `Frame` values and
robot states `RobotState` values: data, not mocks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.board import Board, load_board
from hil.coverage import seen_by
from hil.radar.frames import Frame
from hil.robot.kinematics import UR10E
from hil.robot.modes import SafetyMode
from hil.safety.commands import CommandKind, Decision
from hil.safety.config import SafetyConfig, load_safety_config
from hil.safety.decisions import RecordedRobotState
from hil.safety.distance import RadarFigures
from hil.safety.separation import ArmPose
from hil.safety.supervisor import Supervisor

FRAME_PERIOD_S = 0.1
FIGURES = RadarFigures(FRAME_PERIOD_S, 0.0375, math.radians(28.6), math.radians(28.6))
HOME_Q = (0.0, -1.57, 1.57, -1.57, -1.57, 0.0)


def make_supervisor(config: SafetyConfig | None = None, board: Board | None = None) -> Supervisor:
    board = board or load_board()
    return Supervisor(board, UR10E, config or load_safety_config(), {s.index: FIGURES for s in board.slots})


def robot_state(t: float, q=HOME_Q, qd=(0.0,) * 6, *, safety_mode: int = SafetyMode.NORMAL,
                speed_fraction: float = 1.0, speed_scaling: float = 1.0) -> RecordedRobotState:
    return RecordedRobotState(received_at=t, q=tuple(q), qd=tuple(qd), safety_mode=int(safety_mode),
                              speed_fraction=speed_fraction, speed_scaling=speed_scaling, timestamp=t)


def frame(number: int, t: float, points_module: np.ndarray | None = None, snr_db: float = 20.0) -> Frame:
    pts = np.zeros((0, 4), np.float32) if points_module is None else np.asarray(points_module, np.float32)
    side = np.column_stack([np.full(len(pts), int(snr_db * 10)), np.full(len(pts), 100)]).astype(np.int16)
    return Frame(number, points=pts, side_info=side, arrival_time=t)


def body_points(center: np.ndarray, velocity: np.ndarray, spread_m: float = 0.15) -> np.ndarray:
    """Base-frame points of a person's front: a small grid around `center`, all moving with `velocity`."""
    offsets = np.array([[dx, dy, dz] for dx in (-spread_m, 0, spread_m) for dy in (-spread_m, spread_m)
                        for dz in (-0.3, 0.0, 0.3)])
    return center + offsets, np.tile(velocity, (len(offsets), 1))


@dataclass
class RingDriver:
    """Drives `supervisor` through time; `person(t)` gives the person's centre and velocity (or None)."""

    supervisor: Supervisor
    person: Callable[[float], tuple[np.ndarray, np.ndarray] | None] = lambda t: None
    t: float = 1000.0
    step_s: float = 0.004
    silent: set[int] = field(default_factory=set)          # slots that send nothing
    robot_alive: bool = True
    robot_stop_delay_s: float = 0.05                        # the emulated robot reports our stop this much later
    decisions: list[Decision] = field(default_factory=list)
    q: tuple[float, ...] = HOME_Q
    qd: tuple[float, ...] = (0.0,) * 6
    rejected: dict[int, int] = field(default_factory=dict)
    module_latched: bool = False                            # the CAN safety module's outputs low until a reset
    unlock_lag_s: float = 0.0                               # the robot takes an unlock this much after it is sent
    outputs_lag_s: float = 0.0                              # the module's outputs follow a demand this much later

    def __post_init__(self) -> None:
        self.decisions.append(self.supervisor.start(self.t))
        self.numbers = {s: 0 for s in self.supervisor.radars}
        slots = sorted(self.supervisor.radars)
        self.phase = {s: (i + 0.5) * FRAME_PERIOD_S / len(slots) for i, s in enumerate(slots)}
        self.next_frame = {s: self.t + self.phase[s] for s in slots}
        self.protective_since: float | None = None
        self.unlocked = False
        self.unlock_at: float | None = None                 # an unlock the robot takes then (it was sent in time)
        self.demanded: str | None = None                    # the safe state last demanded on CAN
        self.outputs: list[tuple[float, str]] = []          # (from when, the state the module's outputs show)

    # what the emulated robot does with our commands
    def _robot_mode(self) -> int:
        if self.unlock_at is not None and self.t >= self.unlock_at:
            self.protective_since = self.unlock_at = None
        if self.protective_since is not None and self.t >= self.protective_since + self.robot_stop_delay_s:
            return SafetyMode.PROTECTIVE_STOP
        if self.module_latched or self._outputs_show() == "STOP":
            return SafetyMode.SAFEGUARD_STOP
        return SafetyMode.NORMAL

    def _outputs_show(self) -> str | None:
        """The demanded state the module's outputs (the robot's Safeguard Stop input) show now."""
        while len(self.outputs) > 1 and self.outputs[1][0] <= self.t:
            del self.outputs[0]
        return self.outputs[0][1] if self.outputs and self.outputs[0][0] <= self.t else None

    def _apply(self, decision: Decision) -> None:
        self.decisions.append(decision)
        for c in decision.commands:
            if c.kind is CommandKind.PROTECTIVE_STOP:
                self.protective_since, self.unlock_at = self.t, None    # an unlock sent before lands before it
            elif c.kind is CommandKind.SAFETY_DEMAND:
                self.demanded = str(c.value)
                self.outputs.append((self.t + self.outputs_lag_s, self.demanded))
            elif c.kind is CommandKind.SAFETY_RESET:
                self.module_latched = False
            elif c.kind is CommandKind.UNLOCK_PROTECTIVE_STOP and self.protective_since is not None:
                if self.t >= self.protective_since + self.robot_stop_delay_s + 5.0:
                    self.unlock_at = self.t + self.unlock_lag_s

    def run(self, seconds: float) -> list[Decision]:
        start = len(self.decisions)
        end = self.t + seconds
        sup = self.supervisor
        while self.t < end:
            self.t += self.step_s
            if self.robot_alive:
                decision = sup.on_robot_state(robot_state(self.t, self.q, self.qd, safety_mode=self._robot_mode(),
                                                          speed_fraction=sup.speed_fraction), self.t)
                if decision is not None:
                    self._apply(decision)
            for slot, due in self.next_frame.items():
                if self.t >= due:
                    self.next_frame[slot] = due + FRAME_PERIOD_S
                    if slot in self.silent:
                        continue
                    self.numbers[slot] += 1
                    self._apply(sup.on_frame(slot, self._frame(slot), self.t,
                                             rejected_total=self.rejected.get(slot, 0)))
            deadline = sup.next_deadline(self.t)
            if deadline is not None and deadline <= self.t:
                self._apply(sup.on_tick(self.t))
        return self.decisions[start:]

    def _frame(self, slot: int) -> Frame:
        person = self.person(self.t)
        if person is None:
            return frame(self.numbers[slot], self.t)
        sup = self.supervisor
        pose = sup.capsules.pose(self.q, self.qd)
        xyz, vel = body_points(*person)
        return frame(self.numbers[slot], self.t, module_points(sup, slot, pose, xyz, vel))


def module_points(sup: Supervisor, slot: int, pose: ArmPose, xyz: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """What slot `slot` reports for base-frame points moving at `vel`: the points it sees, in its frame, with the
    radial velocity relative to the moving module (the inverse of stitching)."""
    m = pose.flange @ sup.stitcher.module_to_flange[slot]
    inv = np.linalg.inv(m)
    local = xyz @ inv[:3, :3].T + inv[:3, 3]
    ring_from_base = np.linalg.inv(pose.flange @ sup.board.ring.ring_to_flange())
    ring_pts = xyz @ ring_from_base[:3, :3].T + ring_from_base[:3, 3]
    visible = seen_by(sup.board, ring_pts, [slot])[:, 0]
    module_v = pose.velocity_of(-1, sup.stitcher.module_to_flange[slot][:3, 3])[0]
    los = (xyz - m[:3, 3]) / np.linalg.norm(xyz - m[:3, 3], axis=1)[:, None]
    radial = ((vel - module_v) * los).sum(axis=1)
    return np.column_stack([local, radial])[visible]


def modes(decisions: list[Decision]) -> list[str]:
    """The sequence of distinct modes."""
    out: list[str] = []
    for d in decisions:
        if not out or out[-1] != d.mode.value:
            out.append(d.mode.value)
    return out


def commanded(decisions: list[Decision], kind: CommandKind) -> list[tuple[float, float | None]]:
    return [(d.t, c.value) for d in decisions for c in d.commands if c.kind is kind]
