"""The emulated arm: a UR10 or UR10e integrated at the controller rate, with the controller's modes and limits.

What it models: joint positions and speeds stepped every controller period; the motions a program commands
(speedj, speedl, servoj, movej, movel, stopj, stopl) scaled by the speed slider (`target_speed_fraction`) and by the
trajectory limiter (`speed_scaling`, which holds joint speeds, joint ranges and the TCP speed limit); stops that
respect the UR10's stopping data (`hil.robot.stopping`); the robot and safety modes and the status bits that go with
them; a protective stop that holds safety mode 3 until it is unlocked, and never within 5 s of its occurrence.

How it brakes: a protective stop, an emergency stop or a program stop brakes along the path (the joint speeds scale
down together) from the next controller period on, on a ramp whose slope is the monitored one (normal-mode maximum
to 0 in 500 ms), so it is inside the monitored envelope with the whole 24 ms of braking delay to spare. A commanded
stopj/stopl decelerates as commanded, clamped to the same envelope. Changes of the effective speed fraction (slider
times limiter) are slewed at the monitored slope too, so a slider step never asks for an infinite deceleration.

What it does not model: dynamics, payload effects, collisions, self-collision, inverse kinematics (movel and speedl
follow the Cartesian target through the damped pseudo-inverse of the Jacobian), servoj's lookahead and gain.
The class is not thread-safe: the controller calls it under its lock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hil.robot.kinematics import (
    ArmModel,
    jacobian_from_frames,
    joint_frames,
    matrix_to_pose,
    pose_to_matrix,
    rotation_vector,
)
from hil.robot.modes import JointMode, RobotMode, SafetyMode
from hil.robot.stopping import MONITORED_RAMP_S

#: Where the emulated arm starts: shoulder up, elbow bent, wrist down (ur_rtde's usual "home").
HOME_Q = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
UNLOCK_AFTER_S = 5.0            # UR: a protective stop cannot be unlocked within 5 s of its occurrence
_STANDSTILL_RAD_S = 1e-6
_DAMPING = 0.01                 # damped least squares for the Cartesian motions

#: Six joint values or a pose, as programs and tests hold them: a list or tuple, or a float array.
Vector = Sequence[float] | np.ndarray


class MotionError(ValueError):
    """A motion command the controller refuses (non-finite or out-of-range arguments): a runtime error."""


@dataclass
class Motion:
    """What the running program commands; `kind` names the URScript function."""

    kind: str                               # idle, speedj, speedl, servoj, movej, movel, stopj, stopl
    target: np.ndarray = field(default_factory=lambda: np.zeros(6))
    acceleration: float = 0.0
    speed: float = 0.0
    time_s: float = 0.0
    started_at: float = 0.0
    leading_speed: float = 0.0              # movej/movel: speed along the path (rad/s or m/s)
    cartesian: np.ndarray = field(default_factory=lambda: np.zeros(6))   # speedl: the twist it has reached
    done: bool = False


@dataclass
class Braking:
    """A stop the arm performs by itself: the joint speeds scale from `qd0` to 0 over `duration_s`."""

    reason: str                             # "protective_stop", "emergency_stop", "program_stop"
    started_at: float
    qd0: np.ndarray
    duration_s: float


class Arm:
    """The emulated arm of one controller."""

    # what `_update_outputs` derives from q, qd and the TCP offset (the state the controller reports)
    frames: np.ndarray                  # (7, 4, 4): the base, then the frame after each joint
    flange_matrix: np.ndarray
    elbow_position: np.ndarray
    elbow_velocity: np.ndarray
    tcp_matrix: np.ndarray
    tcp_pose: np.ndarray
    tcp_jacobian: np.ndarray
    tcp_speed: np.ndarray

    def __init__(self, model: ArmModel, period_s: float, q: Vector = HOME_Q,
                 unlock_after_s: float = UNLOCK_AFTER_S) -> None:
        self.model = model
        self.period_s = period_s
        self.unlock_after_s = unlock_after_s
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(6)
        self.time_s = 0.0
        self.robot_mode = RobotMode.RUNNING
        self.safety_mode = SafetyMode.NORMAL
        self.speed_fraction = 1.0           # the slider, target_speed_fraction
        self.speed_scaling = 1.0            # the trajectory limiter's scaling, as reported
        self.tcp_offset = np.zeros(6)
        self.payload_kg = 0.0
        self.motion = Motion("idle", done=True)
        self.braking: Braking | None = None
        self.protective_stop_at: float | None = None
        self.reduced_tcp_speed_mps: float | None = None   # Reduced Mode's TCP limit while that input is low
        self._effective_fraction = 1.0
        self._qd_max = np.array(model.joint_max_speed_rad_s)
        self._q_min = np.array(model.joint_min_rad)
        self._q_max = np.array(model.joint_max_rad)
        self._update_outputs()

    # ---- what the controller reports ---------------------------------------------------------------------------

    @property
    def can_move(self) -> bool:
        """A program may command motion: running, normal safety, and not in a stop of the safety system's."""
        return (self.robot_mode == RobotMode.RUNNING and self.safety_mode in (SafetyMode.NORMAL, SafetyMode.REDUCED)
                and (self.braking is None or self.braking.reason in ("program_stop", "pause")))

    @property
    def at_standstill(self) -> bool:
        return float(np.max(np.abs(self.qd))) < _STANDSTILL_RAD_S

    @property
    def joint_mode(self) -> tuple[int, ...]:
        mode = {RobotMode.RUNNING: JointMode.RUNNING, RobotMode.IDLE: JointMode.IDLE,
                RobotMode.POWER_ON: JointMode.IDLE}.get(self.robot_mode, JointMode.POWER_OFF)
        return (int(mode),) * 6

    @property
    def powered(self) -> bool:
        return self.robot_mode in (RobotMode.POWER_ON, RobotMode.IDLE, RobotMode.RUNNING, RobotMode.BACKDRIVE)

    def set_q(self, q: Vector) -> None:
        """Place the arm (tests, a fresh controller); only at standstill."""
        placed = _vector(q, "q")
        if not self.at_standstill:
            raise MotionError("the arm can be placed only at standstill")
        self.q = np.clip(placed, self._q_min, self._q_max)
        self._update_outputs()

    # ---- motion commands (the program's) -----------------------------------------------------------------------

    def speed_j(self, qd: Vector, acceleration: float, time_s: float = 0.0) -> None:
        self._start(Motion("speedj", _vector(qd, "qd"), _positive(acceleration, "acceleration"), time_s=time_s),
                    keep_state=self.motion.kind == "speedj")

    def speed_l(self, xd: Vector, acceleration: float, time_s: float = 0.0) -> None:
        self._start(Motion("speedl", _vector(xd, "xd"), _positive(acceleration, "acceleration"), time_s=time_s),
                    keep_state=self.motion.kind == "speedl")

    def servo_j(self, q: Vector, time_s: float) -> None:
        self._start(Motion("servoj", _vector(q, "q"), time_s=max(_finite(time_s, "t"), self.period_s)))

    def move_j(self, q: Vector, speed: float, acceleration: float) -> None:
        target = np.clip(_vector(q, "q"), self._q_min, self._q_max)
        self._start(Motion("movej", target, _positive(acceleration, "a"), _positive(speed, "v")))

    def move_l(self, pose: Vector, speed: float, acceleration: float) -> None:
        self._start(Motion("movel", _vector(pose, "pose"), _positive(acceleration, "a"), _positive(speed, "v")))

    def stop(self, deceleration: float, linear: bool = False) -> None:
        """stopj (joint deceleration, rad/s²) or stopl (TCP deceleration, m/s²)."""
        kind = "stopl" if linear else "stopj"
        self._start(Motion(kind, acceleration=_positive(deceleration, "deceleration"), done=self.at_standstill))

    def _start(self, motion: Motion, keep_state: bool = False) -> None:
        if not self.can_move:
            raise MotionError(f"{motion.kind} refused: robot mode {self.robot_mode.name}, "
                              f"safety mode {self.safety_mode.name}")
        self.braking = None       # a new program's motion takes over from a program stop's braking
        if keep_state:            # a streamed speedj/speedl keeps the twist it has built up
            motion.cartesian = self.motion.cartesian
        motion.started_at = self.time_s
        if motion.kind in ("movej", "movel"):
            motion.leading_speed = self._current_leading_speed(motion)
        self.motion = motion

    @property
    def motion_done(self) -> bool:
        return self.motion.done

    # ---- stops the arm performs itself ------------------------------------------------------------------------

    def halt(self, reason: str = "program_stop") -> None:
        """The program stopped (stopScript, watchdog, dashboard stop, runtime error): brake to standstill."""
        if self.braking is None:
            self._brake(reason)

    def protective_stop(self) -> None:
        """A category-2 protective stop: brake along the path, then hold safety mode 3 until unlocked."""
        if self.safety_mode in (SafetyMode.SYSTEM_EMERGENCY_STOP, SafetyMode.ROBOT_EMERGENCY_STOP):
            return
        self.safety_mode = SafetyMode.PROTECTIVE_STOP
        self.protective_stop_at = self.time_s
        self._brake("protective_stop")

    def safeguard_stop(self) -> None:
        """A category-2 safeguard stop (the Safeguard Stop input went low): brake along the path, power stays on."""
        if self.safety_mode in (SafetyMode.NORMAL, SafetyMode.REDUCED):
            self.safety_mode = SafetyMode.SAFEGUARD_STOP
            self._brake("safeguard_stop")

    def leave_safeguard_stop(self, reduced: bool = False) -> bool:
        """The Safeguard Stop lifted (its input high again and reset): back to normal (or reduced) mode once the
        arm has braked to standstill; False while it is still braking or not in a Safeguard Stop."""
        if self.safety_mode != SafetyMode.SAFEGUARD_STOP or self.braking is not None:
            return self.safety_mode != SafetyMode.SAFEGUARD_STOP
        self.safety_mode = SafetyMode.REDUCED if reduced else SafetyMode.NORMAL
        return True

    def emergency_stop(self, system: bool = False) -> None:
        """A category-1 emergency stop: brake, then power off at standstill; released only from outside."""
        self.safety_mode = SafetyMode.SYSTEM_EMERGENCY_STOP if system else SafetyMode.ROBOT_EMERGENCY_STOP
        self._brake("emergency_stop")

    def release_emergency_stop(self) -> bool:
        if self.safety_mode not in (SafetyMode.SYSTEM_EMERGENCY_STOP, SafetyMode.ROBOT_EMERGENCY_STOP):
            return False
        self.safety_mode = SafetyMode.NORMAL
        return True

    def seconds_until_unlock(self) -> float:
        """How long a protective stop must still be held (0 if it may be unlocked now or there is none)."""
        if self.safety_mode != SafetyMode.PROTECTIVE_STOP or self.protective_stop_at is None:
            return 0.0
        return max(0.0, self.unlock_after_s - (self.time_s - self.protective_stop_at))

    def unlock_protective_stop(self) -> bool:
        """Back to normal mode if `unlock_after_s` (UR: 5 s) has passed; False (still stopped) otherwise."""
        if self.safety_mode != SafetyMode.PROTECTIVE_STOP:
            return True
        if self.seconds_until_unlock() > 0.0:
            return False
        self.safety_mode = SafetyMode.NORMAL
        self.protective_stop_at = None
        return True

    def power_on(self) -> None:
        if self.robot_mode in (RobotMode.POWER_OFF, RobotMode.BOOTING):
            self.robot_mode = RobotMode.IDLE

    def power_off(self) -> None:
        """Power off: the brakes engage at once (a category-0 stop if it was moving)."""
        self.robot_mode = RobotMode.POWER_OFF
        self.qd = np.zeros(6)
        self.braking = None
        self.motion = Motion("idle", done=True)
        self._update_outputs()

    def brake_release(self) -> None:
        if self.robot_mode in (RobotMode.IDLE, RobotMode.POWER_ON):
            self.robot_mode = RobotMode.RUNNING

    def _brake(self, reason: str) -> None:
        ratio = max(float(np.max(np.abs(self.qd) / self._qd_max)),
                    float(np.linalg.norm(self.tcp_speed[:3])) / self.model.max_tcp_speed_mps)
        self.braking = Braking(reason, self.time_s, self.qd.copy(), MONITORED_RAMP_S * min(ratio, 1.0))
        self.motion = Motion("idle", done=True)

    # ---- the controller period ---------------------------------------------------------------------------------

    def step(self) -> None:
        """Advance one controller period."""
        dt = self.period_s
        self.time_s += dt
        if self.braking is not None:
            self._step_braking()
        elif self.robot_mode != RobotMode.RUNNING or self.motion.kind == "idle":
            self.qd = np.zeros(6)
            self.speed_scaling = 1.0 if self.can_move else 0.0
            self._follow_slider(dt)
        else:
            self._step_motion(dt)
        if not self.qd.any():
            if self.tcp_speed.any():
                self.tcp_speed = np.zeros(6)
                self.elbow_velocity = np.zeros(3)
            return                                      # at standstill nothing else changes
        self.q = self.q + self.qd * dt
        at_limit = (self.q <= self._q_min) | (self.q >= self._q_max)
        if np.any(at_limit):
            self.q = np.clip(self.q, self._q_min, self._q_max)
            self.qd = np.where(at_limit, 0.0, self.qd)
        self._update_outputs()

    def _step_braking(self) -> None:
        b = self.braking
        assert b is not None
        elapsed = self.time_s - b.started_at
        fraction = 0.0 if b.duration_s <= 0.0 else max(0.0, 1.0 - elapsed / b.duration_s)
        self.qd = self._within_envelope(b.qd0 * fraction, elapsed)
        self.speed_scaling = fraction
        if fraction == 0.0:
            self.qd = np.zeros(6)
            self.braking = None
            if b.reason == "emergency_stop":
                self.robot_mode = RobotMode.POWER_OFF

    def _follow_slider(self, dt: float) -> None:
        """The effective fraction follows the slider: at once at standstill, slewed while moving."""
        wanted = self.speed_fraction
        if self.at_standstill:
            self._effective_fraction = wanted
            return
        slew = dt / MONITORED_RAMP_S
        f = self._effective_fraction
        self._effective_fraction = min(wanted, f + slew) if wanted > f else max(wanted, f - slew)

    def _step_motion(self, dt: float) -> None:
        m = self.motion
        self._follow_slider(dt)
        f = self._effective_fraction
        if m.kind in ("stopj", "stopl"):
            self.qd = self._decelerate(m, dt)
            self.speed_scaling = 1.0
            return
        desired = self._desired_velocity(m, f, dt)
        limit = self._limiter(desired)
        self.speed_scaling = limit
        target = desired * limit
        if m.kind == "speedj":
            self.qd = _approach(self.qd, target, m.acceleration * dt)
        else:
            self.qd = target

    def _desired_velocity(self, m: Motion, f: float, dt: float) -> np.ndarray:
        """Joint speeds the program asks for this period, scaled by the effective speed fraction."""
        if m.kind == "speedj":
            return m.target * f
        if m.kind == "speedl":
            step = m.acceleration * dt
            m.cartesian = _approach(m.cartesian, m.target * f, step)
            return self._joint_velocity(m.cartesian)
        if m.kind == "servoj":
            return (m.target - self.q) / m.time_s * f
        if m.kind == "movej":
            error = m.target - self.q
            distance = float(np.max(np.abs(error)))
            speed = self._profile(m, distance, f, dt)
            return np.zeros(6) if distance == 0.0 else error / distance * speed
        # movel: along the straight line to the target pose; orientation follows proportionally
        here = self.tcp_matrix
        there = pose_to_matrix(m.target)
        position_error = there[:3, 3] - here[:3, 3]
        rotation_error = rotation_vector(there[:3, :3] @ here[:3, :3].T)
        distance = float(np.linalg.norm(position_error))
        angle = float(np.linalg.norm(rotation_error))
        leading = distance if distance > 1e-6 else angle
        speed = self._profile(m, leading, f, dt)
        if leading <= 0.0:
            return np.zeros(6)
        return self._joint_velocity(np.concatenate((position_error, rotation_error)) / leading * speed)

    def _profile(self, m: Motion, distance: float, f: float, dt: float) -> float:
        """Trapezoidal speed along a move: accelerate, cruise at v, decelerate to arrive; done on arrival."""
        a, v = m.acceleration * max(f, 1e-9), m.speed * f
        speed = min(m.leading_speed + a * dt, v, math.sqrt(2.0 * a * distance), distance / dt)
        m.leading_speed = speed
        if distance < (1e-7 if m.kind == "movej" else 1e-6):
            m.done = True
            m.leading_speed = 0.0
            return 0.0
        return speed

    def _current_leading_speed(self, m: Motion) -> float:
        if m.kind == "movej":
            return float(np.max(np.abs(self.qd)))
        return float(np.linalg.norm(self.tcp_speed[:3]))

    def _decelerate(self, m: Motion, dt: float) -> np.ndarray:
        """stopj/stopl: slow down as commanded, never slower than the stopping data allow."""
        elapsed = self.time_s - m.started_at
        if m.kind == "stopj":
            qd = _approach(self.qd, np.zeros(6), m.acceleration * dt)
        else:
            speed = float(np.linalg.norm(self.tcp_speed[:3]))
            keep = 0.0 if speed <= m.acceleration * dt else 1.0 - m.acceleration * dt / speed
            qd = self.qd * keep if speed > 1e-9 else _approach(self.qd, np.zeros(6), m.acceleration * dt)
        qd = self._within_envelope(qd, elapsed)
        if float(np.max(np.abs(qd))) < _STANDSTILL_RAD_S:
            qd = np.zeros(6)
            m.done = True
        return qd

    def _within_envelope(self, qd: np.ndarray, elapsed_s: float) -> np.ndarray:
        """Clamp joint and TCP speeds under the monitored braking ramp (started at the stop, no delay credited)."""
        allowed = max(0.0, 1.0 - elapsed_s / MONITORED_RAMP_S)
        scale = 1.0
        for speed, limit in zip(np.abs(qd), self._qd_max, strict=True):
            if speed > allowed * limit:
                scale = min(scale, allowed * limit / speed)
        tcp = float(np.linalg.norm(self._tcp_twist(self.q, qd)[:3]))
        if tcp > allowed * self.model.max_tcp_speed_mps:
            scale = min(scale, allowed * self.model.max_tcp_speed_mps / tcp)
        return qd * scale

    def _limiter(self, qd: np.ndarray) -> float:
        """The trajectory limiter: the largest scale <= 1 that keeps joint speeds and the TCP speed in limits."""
        scale = 1.0
        for speed, limit in zip(np.abs(qd), self._qd_max, strict=True):
            if speed > limit:
                scale = min(scale, limit / speed)
        tcp = float(np.linalg.norm(self._tcp_twist(self.q, qd)[:3]))
        tcp_limit = self.model.max_tcp_speed_mps
        if self.reduced_tcp_speed_mps is not None:
            tcp_limit = min(tcp_limit, self.reduced_tcp_speed_mps)
        if tcp > tcp_limit:
            scale = min(scale, tcp_limit / tcp)
        return scale

    def _joint_velocity(self, twist: np.ndarray) -> np.ndarray:
        """Joint speeds for a TCP twist (base frame), by damped least squares."""
        jac = self._tcp_jacobian(self.q)
        return jac.T @ np.linalg.solve(jac @ jac.T + _DAMPING ** 2 * np.eye(6), twist)

    # ---- kinematics with the TCP offset ------------------------------------------------------------------------

    def _tcp_jacobian(self, q: np.ndarray) -> np.ndarray:
        """The TCP's Jacobian at q (the current pose's, cached, when q is the arm's own)."""
        if q is self.q:
            return self.tcp_jacobian
        frames = joint_frames(self.model, q)
        return jacobian_from_frames(frames, (frames[-1] @ self._tcp_offset_matrix)[:3, 3])

    def _tcp_twist(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._tcp_jacobian(q) @ qd

    @property
    def tcp_offset(self) -> np.ndarray:
        return self._tcp_offset

    @tcp_offset.setter
    def tcp_offset(self, pose: Vector) -> None:
        self._tcp_offset = _vector(pose, "tcp offset")
        self._tcp_offset_matrix = pose_to_matrix(self._tcp_offset)
        if hasattr(self, "frames"):
            self._update_outputs()

    def _update_outputs(self) -> None:
        self.frames = joint_frames(self.model, self.q)
        self.flange_matrix = self.frames[-1]
        # the elbow joint sits at the end of the upper arm (the origin of the frame after joint 2)
        self.elbow_position = self.frames[2][:3, 3]
        self.elbow_velocity = jacobian_from_frames(self.frames[:3], self.elbow_position)[:3, :2] @ self.qd[:2]
        self.tcp_matrix = self.flange_matrix @ self._tcp_offset_matrix
        self.tcp_pose = matrix_to_pose(self.tcp_matrix)
        self.tcp_jacobian = jacobian_from_frames(self.frames, self.tcp_matrix[:3, 3])
        self.tcp_speed = self.tcp_jacobian @ self.qd

    @property
    def flange_pose(self) -> np.ndarray:
        return matrix_to_pose(self.flange_matrix)

    def within_joint_limits(self, q: Vector) -> bool:
        joints = np.asarray(q, dtype=float)
        return bool(np.all(np.isfinite(joints)) and np.all(joints >= self._q_min) and np.all(joints <= self._q_max))


def _approach(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move `current` toward `target` by at most `max_step` on the largest component, all components together."""
    delta = target - current
    largest = float(np.max(np.abs(delta)))
    if largest <= max_step or largest == 0.0:
        return target.copy()
    return current + delta * (max_step / largest)


def _vector(values: Vector, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise MotionError(f"{name} must be 6 finite numbers, got {list(np.ravel(v))}")
    return v


def _finite(value: float, name: str) -> float:
    if not math.isfinite(value):
        raise MotionError(f"{name} must be finite, got {value}")
    return float(value)


def _positive(value: float, name: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise MotionError(f"{name} must be a finite number > 0, got {value}")
    return float(value)
