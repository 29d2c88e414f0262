"""The safety supervisor: a pure decision function over events, returning `Decision`s with the commands to send.

Events: `start`, a radar frame arrived (`on_frame`), a robot state arrived (`on_robot_state`), decoder rejections
were counted (`on_rejections`), time passed (`on_tick`, at the deadline `next_deadline()` names), the path missed
its own deadline (`on_overrun`). The supervisor
never does I/O, never reads a clock and never blocks: the caller passes `now` (monotonic seconds) and hands the
commands on. Each radar's last frame is kept, in the base frame, until it ages out: it is placed with the arm as it
was when its chirps ran (the newest robot state received before the frame's first byte), and every frame re-judges
the fused points against the arm as the latest robot state has it.

Modes:
- NORMAL, slider 1.0.
- REDUCED: the slider is the fastest grid fraction whose S_p, with the slider's ramp from the current speed to it
  (`hil.safety.speed`), the separation still allows at the next frame, with `margin_m` to spare; never above the
  sensing-range ceiling. It drops at once; it rises when a higher fraction is allowed with `hysteresis_m` more
  separation, the first time after a drop (or a stop) only once that has held for `raise_hold_s`, then at every
  frame that allows more (a person walking away is followed up, not in steps of the hold). People are tracked over
  frames (`hil.safety.tracking`): v_h is the tracked speed toward the arm, floored as `[tracking] v_h_mode` says.
- STOP: the slider scaled to 0 when no fraction is left but its ramp to 0 still keeps S_p (no protective stop:
  lifted `raise_hold_s` after the slowest fraction is allowed again); a protective stop when the ramp cannot keep
  S_p, or on a fault below. After a stop the resume needs the zone clear (every fault gone, the minimum speed allowed
  with hysteresis) for `clear_hold_s` if a fault made or held the stop (`raise_hold_s` if only a person did), and
  after a protective stop `unlock_delay_s` after the robot reported it (the UR refuses `unlock protective stop` for
  5 s); the slider is set before the unlock. An arm at rest (slider 0, ramp run out, under 0.05 m/s) owes nothing
  to a person close by. A person who drops out of every frame still counts where last seen for `vanish_hold_s`
  (`PersonMemory`).
  From `start` until every radar and the robot have reported, the arm is held with the slider at 0 (nothing to
  unlock); faults then behave as above.

Fail-safe rules: a radar whose last frame is older than `lost_after_periods` frame periods is lost; if its neighbours
still cover its sector (`hil.coverage`) the slider is capped at `degraded_speed_fraction`, otherwise STOP. Two
adjacent radars lost, every radar stale, a burst of rejected frames on a data port, a stale robot state, or an
overrun (a frame decided more than `deadline_ms` after its last byte, a tick more than that after it was due): STOP.

Safe when slow, by construction: T_r (`hil.safety.distance.reaction_time`) is made of bounds the rules enforce, not
of measured figures. The RTDE watchdog is armed at `start` and kicked with the decisions, each kick carrying the
monotonic time until which it may still be sent (`valid_until`: while the arm may move, the moment the first live
radar would count as lost, or the robot state as stale); the link drops a kick it could only send later. So a
host that stops deciding, or decides on information older than T_r allows, stops the arm within one watchdog
period, whatever delayed it.

Stop channels (`[stop] channel`): on RTDE a stop is a protective stop; on CAN the supervisor demands a safe state
(`SAFETY_DEMAND`: STOP in STOP, REDUCED while the slider's speed is within the robot's reduced-mode limit, RUN
otherwise) for the safety I/O module on the robot's Safeguard Stop and Reduced Mode inputs, and asks the module
for a reset with every resume (`SAFETY_RESET`: a module that latched a fault keeps its outputs low until then). A
Safeguard Stop the robot reports while the supervisor demands RUN (the module tripped on its own: a lost SRDO
stream, a corrupted one) is adopted as a stop and resumed from by the same rules.
"""

from __future__ import annotations

import bisect
import enum
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hil.board import Board
from hil.coverage import ring_plane_points, seen_by
from hil.radar.frames import Frame
from hil.robot.kinematics import ArmModel
from hil.robot.modes import SafetyMode
from hil.safety.config import SafetyConfig, load_safety_config
from hil.safety.distance import (
    DistanceModel,
    RadarFigures,
    frame_wire_time_s,
    position_uncertainty_m,
    radar_figures,
    reaction_time,
)
from hil.safety.person import Detection, Person, PersonDetector, PersonMemory
from hil.safety.separation import ArmCapsules, ArmPose
from hil.safety.speed import SliderRamp, SpeedChooser
from hil.safety.stitch import PointCloud, Stitcher
from hil.safety.tracking import Estimate, Tracker

#: After an unlock, a robot still reporting a protective stop this long later gets the unlock again.
UNLOCK_RETRY_S = 1.0
#: Robot states kept to stitch a frame with the arm as it was when the frame's chirps ran (a frame spends up to a
#: frame period on the wire; states come at the controller rate or at least every watchdog kick).
STATE_HISTORY = 64
#: An arm whose fastest point moves slower than this, with the slider at 0 and its ramp run out (the arm settling
#: under its speedJ acceleration), is at rest: it owes nothing to a person close by as long as it stays so (the
#: ground-truth judge's threshold of a moving arm).
STILL_MPS = 0.05


class Mode(str, enum.Enum):  # noqa: UP042 -- not StrEnum: str() names the member ("Mode.STOP"), `.value` is read
    """The supervisor's state: each has one transition (`Supervisor._transitions`)."""

    NORMAL = "NORMAL"
    REDUCED = "REDUCED"
    STOP = "STOP"


#: After a reset request, how long the robot may still report a Safeguard Stop before it counts as the module's own
#: (one SCT of valid stream before the module takes the reset, its output response, the robot's next state); over
#: as soon as the robot reports it has left the stop.
RESET_GRACE_S = 0.5
#: The states a `SAFETY_DEMAND` names (`hil.can.srdo.State`'s names).
SAFE_STATES = ("RUN", "REDUCED", "STOP")


class CommandKind(str, enum.Enum):  # noqa: UP042 -- not StrEnum, as `Mode`
    """What `SafetyPath` hands on: the value is the method's name, `RobotLink`'s or, for the two `SAFETY_*`
    kinds, the CAN safety channel's."""

    SET_SPEED_FRACTION = "set_speed_fraction"
    PROTECTIVE_STOP = "protective_stop"
    UNLOCK_PROTECTIVE_STOP = "unlock_protective_stop"
    SET_WATCHDOG = "set_watchdog"
    KICK_WATCHDOG = "kick_watchdog"
    SAFETY_DEMAND = "demand"                   # value: "RUN", "REDUCED" or "STOP"
    SAFETY_RESET = "request_reset"

    @property
    def on_can(self) -> bool:
        return self in (CommandKind.SAFETY_DEMAND, CommandKind.SAFETY_RESET)


@dataclass(frozen=True)
class Command:
    kind: CommandKind
    value: float | str | None = None   # the slider, the watchdog's Hz, a kick's valid_until (monotonic s), or the
                                       # demanded safe state's name

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "value": self.value}


@dataclass(frozen=True)
class Decision:
    """One decision: what the supervisor concluded at `t`, the commands it issues, and the inputs it used."""

    t: float
    event: str                         # "start", "frame", "robot", "rejections", "tick", "overrun"
    mode: Mode
    speed_fraction: float              # the slider as last commanded
    commands: tuple[Command, ...]
    reason: str
    inputs: dict[str, Any] = field(default_factory=dict)

    @property
    def stops(self) -> bool:
        """A stop on either channel: a protective stop, or STOP demanded on CAN."""
        return any(c.kind is CommandKind.PROTECTIVE_STOP or (c.kind is CommandKind.SAFETY_DEMAND and c.value == "STOP")
                   for c in self.commands)


class RobotStateLike(Protocol):
    """The fields of `hil.robot.link.RobotState` the supervisor reads (read-only: a replay's are frozen)."""

    @property
    def received_at(self) -> float: ...
    @property
    def q(self) -> tuple[float, ...]: ...
    @property
    def qd(self) -> tuple[float, ...]: ...
    @property
    def safety_mode(self) -> int: ...
    @property
    def speed_fraction(self) -> float: ...
    @property
    def speed_scaling(self) -> float: ...


@dataclass
class _Radar:
    figures: RadarFigures
    arrival: float | None = None
    frame_number: int | None = None
    cloud: PointCloud = field(default_factory=PointCloud.empty)
    wire_s: float = 0.0
    rejected_total: int | None = None
    rejections: deque[tuple[float, int]] = field(default_factory=deque)      # (time, new rejections)

    def lost_at(self, lost_after_periods: float) -> float | None:
        return None if self.arrival is None else self.arrival + lost_after_periods * self.figures.frame_period_s


@dataclass(frozen=True)
class _Assessment:
    stop_reason: str | None          # a reason to stop now, or None
    fault: bool                      # that reason is a fault (not a person the ramp cannot keep S_p for)
    cap: float                       # slider ceiling from faults (1.0 without)
    cap_reason: str | None
    allowed: float                   # fastest fraction with margin (1.0 without persons)
    allowed_up: float                # the same with hysteresis on top
    limiting: str | None             # what limits `allowed`
    inputs: dict[str, Any]


@dataclass
class Timers:
    """What the transitions keep between decisions: when each hold, stop, unlock, reset and kick happened, and which
    stop is in force. Times are monotonic seconds, None while there is nothing to time."""

    stopped_at: float | None = None      # the last stop began (None before the first: in STOP, the start-up hold)
    stop_seen_at: float | None = None    # the robot first reported the protective stop in force
    unlock_sent_at: float | None = None  # the last unlock, until the robot reports it has left the protective stop
    reset_sent_at: float | None = None   # the last SAFETY_RESET, until the robot reports it has left Safeguard Stop
    clear_since: float | None = None     # in STOP: the zone has been clear since (the resume's hold)
    raise_since: float | None = None     # moving: a higher fraction has been allowed since (the raise hold)
    raise_held: bool = False             # the raise hold was served since the last lowering: raises follow at once
    last_kick: float | None = None       # the last watchdog kick (from `start` on)
    protective: bool = False             # a protective stop was commanded or adopted and is not unlocked yet
    slider_stopped: bool = False         # the stop in force is the slider's alone (no protective stop to unlock)
    fault_stopped: bool = True           # the stop in force was made (or held) for a fault, not only for a person

    def unlock_allowed_at(self, unlock_delay_s: float) -> float:
        """When the robot takes an unlock: `unlock_delay_s` after it reported the stop (or after the stop began)."""
        seen = self.stop_seen_at if self.stop_seen_at is not None else self.stopped_at
        return max(seen or 0.0, self.stopped_at or 0.0) + unlock_delay_s


@dataclass(frozen=True)
class Transition:
    """What a mode's transition concludes: the next mode, the slider, why, and the commands that get there."""

    mode: Mode
    speed_fraction: float
    reason: str
    commands: tuple[Command, ...] = ()


@dataclass(frozen=True)
class _Motion:
    """How fast the arm goes now, as a person's S_p must assume."""

    f_now: float                     # the fraction it may be at: the ramp, the robot's own, the arm's speed
    v_now: float                     # m/s at its fastest point
    arm_mps: float                   # m/s its fastest point measures
    still: bool                      # at rest: it owes nothing to a person close by


@dataclass(frozen=True)
class _Judged:
    """One person judged against the arm: the decision input, a stop reason (or None), the fractions allowed."""

    summary: dict[str, Any]
    stop_reason: str | None
    allowed: float
    allowed_up: float
    limiting: str


@dataclass(frozen=True)
class _RingGeometry:
    """The ring's layout, precomputed: a decision must not spend time on geometry."""

    neighbours: list[tuple[int, int]]   # slots next to each other around the ring
    slot_order: list[int]               # the columns of `sees`
    sees: np.ndarray                    # (azimuth, slot): that slot sees that azimuth at the coverage range

    @classmethod
    def of(cls, board: Board, coverage_range_m: float) -> _RingGeometry:
        order = sorted(board.slots, key=lambda s: s.angle_deg % 360)
        neighbours = [(a.index, b.index) for a, b in zip(order, order[1:] + order[:1], strict=True) if a is not b]
        slot_order = [s.index for s in board.slots]
        return cls(neighbours, slot_order, seen_by(board, ring_plane_points(board, coverage_range_m)[1], slot_order))

    def covered(self, alive: Iterable[int]) -> bool:
        """Whether the slots `alive` between them see every azimuth of the ring plane at the coverage range."""
        columns = [self.slot_order.index(s) for s in alive]
        return bool(columns) and bool(self.sees[:, columns].any(axis=1).all())


class Supervisor:
    """Decides modes and commands for one ring on one arm; see the module docstring for the rules.

    Its state is `mode` (with the slider last commanded and the reason) and `timers`; each mode has one transition
    (`_transitions`) from an assessment of the ring to the next mode, the slider, the reason and the commands."""

    def __init__(self, board: Board, arm: ArmModel, config: SafetyConfig, radars: dict[int, RadarFigures], *,
                 data_baud: int | None = None) -> None:
        missing = [s.index for s in board.slots if s.index not in radars]
        if missing:
            raise ValueError(f"radar figures missing for slots {missing}")
        self.board = board
        self.arm = arm
        self.config = config
        self.data_baud = data_baud or board.radar_usb.data_baud
        self.capsules = ArmCapsules(arm, config.arm, config.tool)
        self.stitcher = Stitcher(board)
        self.detector = PersonDetector(config.person, config.radar)
        self.memory = PersonMemory(config.person.vanish_hold_s, config.person.cluster_radius_m,
                                   max(config.human.approach_speed_mps, config.human.near_approach_speed_mps))
        self.distance = DistanceModel(config)
        self.speeds = SpeedChooser(self.distance, config.reaction.command_ms / 1000.0,
                                   keep_slider_stop=config.speed.keep_slider_stop and config.stop.rtde)
        self.tracker = Tracker(config.tracking)
        self.ramp = SliderRamp(config.reaction.command_ms / 1000.0)
        self.radars = {s.index: _Radar(radars[s.index]) for s in board.slots}
        self._ring = _RingGeometry.of(board, config.radar.coverage_range_m)
        self._kick_interval_s = 1.0 / (3.0 * config.robot.watchdog_hz)
        self.frame_period_s = max(r.figures.frame_period_s for r in self.radars.values())
        self.ceiling = self._sensing_ceiling()
        self.deadline_s = config.reaction.deadline_ms / 1000.0
        # state
        self.robot: RobotStateLike | None = None
        self._history: list[RobotStateLike] = []       # recent states, oldest first (at most STATE_HISTORY)
        self._poses: dict[int, tuple[RobotStateLike, ArmPose]] = {}          # id(state) -> its pose
        self._tracked_key: tuple | None = None          # the frames the tracker last measured (`_cloud_key`)
        self.mode = Mode.STOP
        self.speed_fraction = 0.0
        self.reason = "not started"
        self.timers = Timers()
        self._transitions: dict[Mode, Callable[[_Assessment, float], Transition]] = {
            Mode.NORMAL: self._from_moving, Mode.REDUCED: self._from_moving, Mode.STOP: self._from_stop}
        self.overruns = 0
        self._overrun: str | None = None       # an overrun not yet acted on
        self._safeguard: str | None = None     # a Safeguard Stop the robot reported, not yet acted on
        self.demanded: str | None = None       # the safe state last demanded on CAN
        self._started = False

    @classmethod
    def for_board(cls, board: Board, arm: ArmModel, config: SafetyConfig | None = None) -> Supervisor:
        """A supervisor for `board`, each slot's radar figures taken from the cfg the board gives it (validated by
        the firmware model), with `config` or the shipped defaults."""
        config = config if config is not None else load_safety_config()
        return cls(board, arm, config, radar_figures(board, config))

    # what callers read of the timers ------------------------------------------------------------------------------

    @property
    def protective(self) -> bool:
        """A protective stop was commanded or adopted and is not unlocked yet."""
        return self.timers.protective

    @property
    def slider_stopped(self) -> bool:
        """The stop in force is the slider's alone (no protective stop to unlock)."""
        return self.timers.slider_stopped

    @property
    def stop_seen_at(self) -> float | None:
        """When the robot first reported the protective stop in force."""
        return self.timers.stop_seen_at

    # events ----------------------------------------------------------------------------------------------------

    def start(self, now: float) -> Decision:
        """Arm the watchdog and hold the arm (slider 0) until every radar and the robot have reported."""
        self._started = True
        self.timers.last_kick = now
        self.reason = "start: holding the arm until every radar and the robot have reported"
        commands = [Command(CommandKind.SET_WATCHDOG, self.config.robot.watchdog_hz),
                    Command(CommandKind.SET_SPEED_FRACTION, 0.0),
                    Command(CommandKind.KICK_WATCHDOG, now + self.deadline_s)]
        self._demand(commands)
        return Decision(now, "start", self.mode, self.speed_fraction, tuple(commands), self.reason, {})

    def on_robot_state(self, state: RobotStateLike, now: float) -> Decision | None:
        """Take the latest robot state; a decision only when it changes something (the robot reports our stop).
        A state older than one already taken (a replay feeds a frame's sample state late) only joins the history:
        what the robot reported since then stands."""
        self._require_started()
        history = self._history
        late = bool(history) and state.received_at < history[-1].received_at
        bisect.insort(history, state, key=_received_at)          # kept in time order
        if len(history) > STATE_HISTORY:
            del history[0]
        if late:
            return None
        self.robot = state
        t = self.timers
        if state.safety_mode == SafetyMode.PROTECTIVE_STOP and t.protective and t.stop_seen_at is None:
            t.stop_seen_at = state.received_at
            return self._decide(now, "robot", {"robot": _state_inputs(state)})
        if state.safety_mode == SafetyMode.PROTECTIVE_STOP and not t.protective and t.unlock_sent_at is None:
            self._adopt_protective_stop(state.received_at)
            return self._decide(now, "robot", {"robot": _state_inputs(state)})
        if t.unlock_sent_at is not None and state.safety_mode != SafetyMode.PROTECTIVE_STOP:
            t.unlock_sent_at = None
        if (t.reset_sent_at is not None and state.received_at > t.reset_sent_at
                and state.safety_mode != SafetyMode.SAFEGUARD_STOP):
            t.reset_sent_at = None               # the robot has left its Safeguard Stop: the reset took
        if (state.safety_mode == SafetyMode.SAFEGUARD_STOP and self.config.stop.can and self.mode is not Mode.STOP
                and (t.reset_sent_at is None or state.received_at - t.reset_sent_at > RESET_GRACE_S)):
            self._safeguard = (f"safeguard stop at the robot while {self.demanded} was demanded: the safety I/O "
                               "module's outputs are low (it latched a fault on the CAN channel)")
            return self._decide(now, "robot", {"robot": _state_inputs(state)})
        return None

    def on_frame(self, slot: int, frame: Frame, now: float, *, wire_s: float | None = None,
                 rejected_total: int | None = None) -> Decision:
        """Judge the ring again with this frame: always a decision. `wire_s` defaults to the frame's bytes at the
        data baud. A frame taken up more than the deadline after its last byte is an overrun."""
        self._require_started()
        radar = self.radars[slot]
        if wire_s is None:
            wire_s = frame_wire_time_s(frame, self.data_baud)
        radar.arrival = frame.arrival_time if frame.arrival_time is not None else now
        late_s = now - radar.arrival
        if late_s > self.deadline_s:
            self._note_overrun(f"slot {slot}'s frame {frame.frame_number} taken up {1000 * late_s:.0f} ms after "
                               f"its last byte")
        radar.frame_number = frame.frame_number
        radar.wire_s = wire_s
        sampled = self._state_at(radar.arrival - wire_s)
        radar.cloud = (self.stitcher.place(slot, frame, self._pose_of(sampled)) if sampled is not None
                       else PointCloud.empty())
        if rejected_total is not None:
            self._note_rejections(radar, rejected_total, now)
        inputs = {"slot": slot, "frame_number": frame.frame_number, "arrival_time": radar.arrival,
                  "points": frame.points, "side_info": frame.side_info, "wire_s": wire_s,
                  "rejected_total": rejected_total, "robot": _state_inputs(self.robot),
                  "robot_at_sample": None if sampled is self.robot else _state_inputs(sampled)}
        return self._decide(now, "frame", inputs)

    def on_rejections(self, slot: int, rejected_total: int, now: float) -> Decision:
        """The decoder of `slot` has rejected `rejected_total` frames so far (call it when the count changes)."""
        self._require_started()
        self._note_rejections(self.radars[slot], rejected_total, now)
        return self._decide(now, "rejections", {"slot": slot, "rejected_total": rejected_total,
                                                "robot": _state_inputs(self.robot)})

    def on_tick(self, now: float, due: float | None = None) -> Decision:
        """Time has passed (call it at `next_deadline`, and give that as `due`): staleness, holds, the unlock and
        the watchdog kick. A tick taken up more than the deadline after it was due is an overrun."""
        self._require_started()
        if due is not None and now - due > self.deadline_s:
            self._note_overrun(f"a tick taken up {1000 * (now - due):.0f} ms after it was due")
        return self._decide(now, "tick", {"robot": _state_inputs(self.robot), "due": due})

    def on_overrun(self, what: str, latency_s: float, now: float) -> Decision:
        """The path handed a decision's commands `latency_s` after its cause (more than the deadline): STOP."""
        self._require_started()
        self._note_overrun(f"{what} handed over {1000 * latency_s:.0f} ms after its last byte")
        return self._decide(now, "overrun", {"what": what, "latency_s": latency_s,
                                             "robot": _state_inputs(self.robot)})

    def next_deadline(self, now: float) -> float | None:
        """The next time after `now` at which `on_tick` may change something: a radar or the robot going stale, a
        hold ending, the unlock becoming allowed, a rejection burst ending; or the watchdog kick (even if overdue)."""
        times: list[float] = []
        lost_after = self.config.radar.lost_after_periods
        for radar in self.radars.values():
            t = radar.lost_at(lost_after)
            if t is not None:
                times.append(t)
            if radar.rejections:
                times.append(radar.rejections[0][0] + self.config.radar.reject_burst_window_s)
        if self.robot is not None:
            times.append(self.robot.received_at + self.config.robot.state_max_age_s)
        m, timers = self.config.modes, self.timers
        if timers.raise_since is not None:
            times.append(timers.raise_since + m.raise_hold_s)
        if timers.clear_since is not None:
            times.append(timers.clear_since + m.clear_hold_s)
            if timers.protective:
                times.append(timers.unlock_allowed_at(m.unlock_delay_s))
        if timers.unlock_sent_at is not None:
            times.append(timers.unlock_sent_at + UNLOCK_RETRY_S)
        if (forget := self.memory.next_expiry()) is not None:
            times.append(forget)
        if timers.last_kick is not None:
            times.append(max(timers.last_kick + self._kick_interval_s, now))
        future = [t for t in times if t >= now]
        return min(future) if future else None

    # the rules -------------------------------------------------------------------------------------------------

    def _require_started(self) -> None:
        if not self._started:
            raise RuntimeError("Supervisor.start(now) must come first: it arms the watchdog and holds the arm")

    def _arm_pose(self) -> ArmPose | None:
        """The arm as the latest robot state has it."""
        return None if self.robot is None else self._pose_of(self.robot)

    def _state_at(self, t: float) -> RobotStateLike | None:
        """The newest state received by `t` (the arm when the frame's chirps ran), else the oldest kept."""
        for state in reversed(self._history):
            if state.received_at <= t:
                return state
        return self._history[0] if self._history else None

    def _pose_of(self, state: RobotStateLike) -> ArmPose:
        cached = self._poses.get(id(state))
        if cached is None or cached[0] is not state:
            if len(self._poses) >= 4:
                self._poses.pop(next(iter(self._poses)))
            cached = self._poses[id(state)] = (state, self.capsules.pose(state.q, state.qd))
        return cached[1]

    def _note_overrun(self, what: str) -> None:
        self.overruns += 1
        self._overrun = f"the path overran its {1000 * self.deadline_s:.0f} ms deadline: {what}"

    def _note_rejections(self, radar: _Radar, total: int, now: float) -> None:
        if radar.rejected_total is not None and total > radar.rejected_total:
            radar.rejections.append((now, total - radar.rejected_total))
        radar.rejected_total = total if radar.rejected_total is None else max(total, radar.rejected_total)

    def _burst(self, radar: _Radar, now: float) -> int | None:
        """Rejections within the window when they make a burst, else None (expired entries are dropped)."""
        window = self.config.radar.reject_burst_window_s
        while radar.rejections and radar.rejections[0][0] + window <= now:
            radar.rejections.popleft()
        count = sum(n for _, n in radar.rejections)
        return count if count >= self.config.radar.reject_burst_count else None

    def _faults(self, now: float) -> tuple[str | None, str | None, list[int], dict[str, Any]]:
        """(stop reason, reduce reason, lost slots, burst counts) from the fail-safe rules."""
        cfg = self.config
        lost = []
        for slot, radar in self.radars.items():
            t = radar.lost_at(cfg.radar.lost_after_periods)
            if t is None or now > t:
                lost.append(slot)
        bursts = {str(s): n for s, r in self.radars.items() if (n := self._burst(r, now)) is not None}
        stop: str | None = None
        if self._overrun is not None:
            stop, self._overrun = self._overrun, None
        elif self._safeguard is not None:
            stop, self._safeguard = self._safeguard, None
        elif self.robot is None:
            stop = "no robot state yet"
        elif now - self.robot.received_at > cfg.robot.state_max_age_s:
            stop = (f"robot state stale: {1000 * (now - self.robot.received_at):.0f} ms old "
                    f"(limit {1000 * cfg.robot.state_max_age_s:.0f} ms)")
        elif len(lost) == len(self.radars):
            never = all(self.radars[s].arrival is None for s in lost)
            stop = "waiting for every radar's first frame" if never else "every radar is stale"
        elif adjacent := [(a, b) for a, b in self._ring.neighbours if a in lost and b in lost]:
            stop = f"adjacent radars lost: slots {adjacent[0][0]} and {adjacent[0][1]}"
        elif lost and not self._ring.covered(set(self.radars) - set(lost)):
            stop = (f"slot {', '.join(map(str, lost))} lost and its sector is not covered by its neighbours at "
                    f"{cfg.radar.coverage_range_m:g} m")
        elif bursts:
            burst_slot, n = next(iter(bursts.items()))
            stop = f"slot {burst_slot}: {n} rejected frames within {cfg.radar.reject_burst_window_s:g} s"
        reduce = None
        if stop is None and lost:
            reduce = f"slot {', '.join(map(str, lost))} lost; its neighbours cover its sector"
        return stop, reduce, lost, bursts

    def _assess(self, now: float) -> _Assessment:
        """The fail-safe rules and every person judged against the arm: what the transitions decide from."""
        cfg = self.config
        stop, reduce, lost, bursts = self._faults(now)
        fault = stop is not None
        cap = cfg.modes.degraded_speed_fraction if reduce else 1.0
        inputs: dict[str, Any] = {"lost": lost, "bursts": bursts}
        pose = self._arm_pose()
        if pose is None:
            return _Assessment(stop, fault, cap, reduce, 0.0, 0.0, None, inputs)
        live = [s for s in self.radars if s not in lost]
        cloud = PointCloud.concat([self.radars[s].cloud for s in live])
        detection: Detection = self.detector.detect(cloud, pose)
        period_s = max((self.radars[s].figures.frame_period_s for s in live), default=self.frame_period_s)
        reaction = reaction_time(cfg, period_s, max((self.radars[s].wire_s for s in live), default=0.0))
        motion = self._arm_motion(pose, now)
        allowed = allowed_up = self.ceiling
        limiting = f"the sensing range ceiling ({self.ceiling:g})" if self.ceiling < 1.0 else None
        persons = []
        for judged in self._judge_persons(now, detection, pose, motion, reaction.total_s, period_s):
            persons.append(judged.summary)
            if stop is None:
                stop = judged.stop_reason
            if judged.allowed < allowed:
                allowed, limiting = judged.allowed, judged.limiting
            allowed_up = min(allowed_up, judged.allowed_up)
        inputs.update(persons=persons, detection=detection.counts(), t_r=reaction.as_dict(),
                      v_r_mps=round(motion.v_now, 5), arm_speed_mps=round(motion.arm_mps, 5),
                      fraction_now=round(motion.f_now, 5), ceiling=self.ceiling)
        return _Assessment(stop, fault, cap, reduce, allowed, allowed_up, limiting, inputs)

    def _arm_motion(self, pose: ArmPose, now: float) -> _Motion:
        """The arm's speed as S_p must assume it: the fastest of the slider's ramp, the robot's own fraction and
        the speed its pose measures."""
        robot = self.robot
        assert robot is not None
        self.ramp.follow(self.speed_fraction, now)
        vmax = self.distance.max_speed_mps
        arm_mps = pose.max_speed_mps
        f_now = max(self.ramp.at(now), robot.speed_fraction * robot.speed_scaling, arm_mps / vmax)
        still = f_now <= 0.0 or (self.speed_fraction == 0.0 and self.ramp.at(now) == 0.0
                                 and robot.speed_fraction == 0.0 and arm_mps < STILL_MPS)
        return _Motion(f_now=f_now, v_now=max(arm_mps, f_now * vmax), arm_mps=arm_mps, still=still)

    def _judge_persons(self, now: float, detection: Detection, pose: ArmPose, motion: _Motion, t_r_s: float,
                       lookahead_s: float) -> list[_Judged]:
        """Every person present (seen now, or remembered where last seen), tracked over frames, judged."""
        measured = self._cloud_key() != self._tracked_key
        self._tracked_key = self._cloud_key()
        present = self.memory.update(now, detection.persons, pose)
        estimates = self.tracker.update(now, present, pose, measured=measured)
        return [self._judge(p, est, motion, t_r_s, lookahead_s) for p, est in zip(present, estimates, strict=True)]

    def _judge(self, p: Person, est: Estimate | None, motion: _Motion, t_r_s: float, lookahead_s: float) -> _Judged:
        """One person: S_p at the arm's speed now, the fastest fractions the separation allows by the next frame
        (with the margin, and with hysteresis for raising; never above the sensing ceiling), and a reason to stop
        when the slider's ramp cannot keep S_p."""
        cfg = self.config
        z_d = position_uncertainty_m(p.closest_range_m, self.radars[p.closest_slot].figures,
                                     cfg.distance.sensor_cells, cfg.distance.angle_cells)
        tracked = est is not None and est.updates >= cfg.tracking.min_updates
        approach = est.approach_mps if est is not None else p.approach_speed_mps
        v_now = motion.v_now
        sp = self.distance.at_speed(approach_mps=approach, separation_m=p.separation_m, robot_speed_mps=v_now,
                                    t_r_s=t_r_s, z_d_m=z_d, tracked=tracked)
        closing_m = (sp.v_h_mps + v_now) * lookahead_s
        choice, up = self.speeds.choose(f_now=motion.f_now, v_now=v_now, approach_mps=approach,
                                        separation_m=p.separation_m, t_r_s=t_r_s, z_d_m=z_d, lookahead_s=lookahead_s,
                                        still=motion.still, tracked=tracked, extra_m=cfg.distance.margin_m,
                                        keep_slowest=True, hysteresis_m=cfg.distance.hysteresis_m)
        f, f_up = min(choice.allowed, self.ceiling), min(up, self.ceiling)
        summary = {**p.summary(), "s_p": sp.as_dict(), "closing_m": round(closing_m, 5), "allowed": f,
                   "allowed_up": f_up, "slider_stop_ok": choice.slider_stop_ok,
                   "track": None if est is None else est.summary(), "tracked": tracked}
        where = f"{p.separation_m:.2f} m from the {p.nearest_link}"
        who = f"person unseen for {p.unseen_s:.1f} s, where last seen {where}" if p.unseen_s else f"person at {where}"
        stop = None if choice.slider_stop_ok else (
            f"{who}: the slider's ramp cannot keep S_p {sp.total_m:.2f} m + {closing_m:.2f} m before the next frame "
            f"(arm at {v_now:.2f} m/s)")
        limiting = f"{who} (S_p {sp.total_m:.2f} m at {v_now:.2f} m/s, v_h {sp.v_h_mps:.2f} m/s)"
        return _Judged(summary, stop, f, f_up, limiting)

    def _sensing_ceiling(self) -> float:
        """The fastest fraction from which a person appearing at `[speed] detection_range_m` (ISO 13855's walking
        speed, Z_d at that range from the slowest-resolving slot) costs a slowdown, not a stop."""
        cfg = self.config
        r = cfg.speed.detection_range_m
        reaction = reaction_time(cfg, self.frame_period_s, 0.0)
        z_d = max(position_uncertainty_m(r, radar.figures, cfg.distance.sensor_cells, cfg.distance.angle_cells)
                  for radar in self.radars.values())
        return self.speeds.ceiling(detection_range_m=r, approach_mps=cfg.human.approach_speed_mps,
                                   t_r_s=reaction.total_s, z_d_m=z_d, lookahead_s=self.frame_period_s,
                                   extra_m=cfg.distance.margin_m)

    def _cloud_key(self) -> tuple:
        """Which frames the fused cloud holds: it changes when a frame arrives (the tracker's measurement)."""
        return tuple((s, r.frame_number, r.arrival) for s, r in sorted(self.radars.items()))

    # the state machine: one transition per mode, over the assessment and the timers -------------------------------

    def _decide(self, now: float, event: str, inputs: dict[str, Any]) -> Decision:
        """Assess, take the mode's transition, then add what any mode may owe: the unlock again, the CAN demand,
        the watchdog kick."""
        a = self._assess(now)
        step = self._transitions[self.mode](a, now)
        self.mode, self.speed_fraction, self.reason = step.mode, step.speed_fraction, step.reason
        commands = list(step.commands)
        self._unlock_again(now, commands)
        self._demand(commands)
        self._kick(now, a.inputs["lost"], commands)
        inputs.update(a.inputs)
        inputs.update(allowed=a.allowed, allowed_up=a.allowed_up, cap=a.cap)
        return Decision(now, event, self.mode, self.speed_fraction, tuple(commands), self.reason, inputs)

    def _from_moving(self, a: _Assessment, now: float) -> Transition:
        """NORMAL and REDUCED (one rule: they differ only in the slider): STOP for a reason to stop, or by the slider
        when no fraction is left; else the slider follows what the separation allows."""
        if a.stop_reason is not None:
            return self._stop(a, a.stop_reason, now)
        if a.allowed < self.config.modes.min_speed_fraction:
            return self._scale_to_zero(a, now)
        return self._follow(a, now)

    def _from_stop(self, a: _Assessment, now: float) -> Transition:
        """STOP, the start-up hold included: a reason to stop makes a slider stop a protective one and restarts the
        holds; else the resume, once the zone has stayed clear for its hold and the robot takes the unlock."""
        t, m = self.timers, self.config.modes
        if a.stop_reason is not None:
            return self._stop(a, a.stop_reason, now) if t.slider_stopped else self._hold(a, a.stop_reason)
        holding = not t.protective and t.stopped_at is None        # the start-up hold: nothing has stopped the arm
        stopped = "held" if holding else "stopped"
        if a.allowed_up < m.min_speed_fraction:
            t.clear_since = None
            return Transition(Mode.STOP, self.speed_fraction,
                              f"{stopped}; zone not clear: " + (a.limiting or "the minimum speed is not allowed"))
        if t.clear_since is None:
            t.clear_since = now
        hold_s = m.clear_hold_s if t.fault_stopped and not t.slider_stopped else m.raise_hold_s
        if now - t.clear_since < hold_s:
            return Transition(Mode.STOP, self.speed_fraction, f"{stopped}; waiting for the zone to stay clear")
        if t.protective and now < t.unlock_allowed_at(m.unlock_delay_s):
            return Transition(Mode.STOP, self.speed_fraction, f"{stopped}; waiting for the robot's unlock delay")
        why = ("start: every radar and the robot report, zone clear" if holding
               else f"resume: zone clear for {hold_s:g} s")
        return self._resume(a, now, why + _why(a))

    def _stop(self, a: _Assessment, reason: str, now: float) -> Transition:
        """Stop: a protective stop on RTDE and the slider to 0; the stop's timers start afresh."""
        t, rtde = self.timers, self.config.stop.rtde
        t.clear_since = t.raise_since = None
        t.raise_held = False
        t.protective, t.slider_stopped, t.fault_stopped = rtde, False, a.fault
        t.stopped_at, t.stop_seen_at, t.unlock_sent_at = now, None, None
        commands = (Command(CommandKind.PROTECTIVE_STOP),) if rtde else ()
        return Transition(Mode.STOP, 0.0, reason, (*commands, Command(CommandKind.SET_SPEED_FRACTION, 0.0)))

    def _hold(self, a: _Assessment, reason: str) -> Transition:
        """A reason to stop while a stop that needs nothing more is in force: its holds restart, a fault is noted."""
        t = self.timers
        t.clear_since = t.raise_since = None
        t.raise_held = False
        t.fault_stopped = t.fault_stopped or a.fault
        return Transition(Mode.STOP, self.speed_fraction, reason)

    def _scale_to_zero(self, a: _Assessment, now: float) -> Transition:
        """No fraction is left but the slider's ramp to 0 keeps S_p: STOP by the slider, no protective stop."""
        t = self.timers
        t.slider_stopped, t.stopped_at = True, now
        t.clear_since = t.raise_since = None
        t.raise_held = False
        return Transition(Mode.STOP, 0.0, f"speed scaled to 0: {a.limiting}", self._slider(0.0))

    def _follow(self, a: _Assessment, now: float) -> Transition:
        """The slider follows the separation under the faults' cap: down at once, up after the raise hold."""
        t, m = self.timers, self.config.modes
        target = max(min(a.allowed, a.cap), m.min_speed_fraction)
        target_up = min(a.allowed_up, a.cap)
        fraction = self.speed_fraction
        if target < fraction:
            fraction, t.raise_since, t.raise_held = target, None, False
        elif target_up > fraction:
            if self._raise_due(now):
                fraction, t.raise_since, t.raise_held = target_up, None, True
        else:
            t.raise_since = None
        mode = Mode.NORMAL if fraction >= 1.0 else Mode.REDUCED
        if mode is Mode.NORMAL:
            reason = "clear"
        elif a.cap < 1.0 and a.cap <= a.allowed:
            reason = a.cap_reason or "capped"
        elif t.raise_since is not None:
            reason = f"separation allows {target_up:g}; holding {m.raise_hold_s:g} s before raising"
        else:
            reason = a.limiting or "reduced"
        return Transition(mode, fraction, reason, self._slider(fraction))

    def _raise_due(self, now: float) -> bool:
        """Whether a higher fraction may be taken now: at once after a served hold, else once it has been allowed
        for `raise_hold_s` (the hold starts now if it is not running)."""
        t = self.timers
        if t.raise_held:
            return True
        if t.raise_since is None:
            t.raise_since = now
        return now - t.raise_since >= self.config.modes.raise_hold_s

    def _resume(self, a: _Assessment, now: float, reason: str) -> Transition:
        """Leave STOP at the fastest fraction allowed (the minimum at least): the module's reset on CAN, the slider,
        then the unlock; the resume's own hold was the raise hold."""
        t = self.timers
        fraction = max(min(a.allowed, a.cap), self.config.modes.min_speed_fraction)
        commands = []
        if self.config.stop.can:            # before RUN is demanded: the pair that carries RUN has it
            commands.append(Command(CommandKind.SAFETY_RESET))
            t.reset_sent_at = now
        commands.append(Command(CommandKind.SET_SPEED_FRACTION, fraction))
        if t.protective:
            commands.append(Command(CommandKind.UNLOCK_PROTECTIVE_STOP))
            t.unlock_sent_at = now
        t.protective, t.slider_stopped, t.clear_since, t.raise_held = False, False, None, True
        return Transition(Mode.NORMAL if fraction >= 1.0 else Mode.REDUCED, fraction, reason, tuple(commands))

    def _adopt_protective_stop(self, at: float) -> None:
        """A protective stop this supervisor did not make (a previous path's, or the robot's own), reported at `at`:
        STOP, held and unlocked by the rules of one made for a fault. The robot's event, not an assessment: the
        decision that follows takes STOP's transition."""
        t = self.timers
        t.protective, t.slider_stopped, t.raise_held, t.fault_stopped = True, False, False, True
        t.stopped_at = t.stop_seen_at = at
        self.mode, self.speed_fraction = Mode.STOP, 0.0

    def _slider(self, fraction: float) -> tuple[Command, ...]:
        """The slider command to reach `fraction`: none when it is there already."""
        return () if fraction == self.speed_fraction else (Command(CommandKind.SET_SPEED_FRACTION, fraction),)

    def _unlock_again(self, now: float, commands: list[Command]) -> None:
        """The unlock again while the robot still reports the protective stop `UNLOCK_RETRY_S` after the last."""
        t, robot = self.timers, self.robot
        if (t.unlock_sent_at is not None and robot is not None
                and robot.safety_mode == SafetyMode.PROTECTIVE_STOP and now - t.unlock_sent_at >= UNLOCK_RETRY_S):
            commands.append(Command(CommandKind.UNLOCK_PROTECTIVE_STOP))
            t.unlock_sent_at = now

    def _kick(self, now: float, lost: list[int], commands: list[Command]) -> None:
        """A watchdog kick, at most one per kick interval, carrying until when it may still be sent."""
        valid_until = self._kick_valid_until(now, lost)
        last = self.timers.last_kick
        if valid_until > now and (last is None or now - last >= self._kick_interval_s):
            commands.append(Command(CommandKind.KICK_WATCHDOG, valid_until))
            self.timers.last_kick = now

    def _kick_valid_until(self, now: float, lost: list[int]) -> float:
        """Until when a kick made now may be sent: while the arm may move, until the first live radar counts as
        lost or the robot state as stale (the information T_r allows for); held or stopped, the deadline."""
        if self.mode is Mode.STOP or self.robot is None:
            return now + self.deadline_s
        limits = [t for s, r in self.radars.items() if s not in lost
                  and (t := r.lost_at(self.config.radar.lost_after_periods)) is not None]
        limits.append(self.robot.received_at + self.config.robot.state_max_age_s)
        return min(limits)

    def _demand(self, commands: list[Command]) -> None:
        """On CAN, the safe state the mode and the slider call for, when it changed: STOP in STOP, REDUCED while the
        slider's speed is within the robot's reduced-mode limit (which then backs it), RUN otherwise."""
        stop = self.config.stop
        if not stop.can:
            return
        if self.mode is Mode.STOP:
            state = "STOP"
        elif self.speed_fraction * self.config.robot.max_speed_mps <= stop.reduced_mode_tcp_mps:
            state = "REDUCED"
        else:
            state = "RUN"
        if state != self.demanded:
            self.demanded = state
            commands.append(Command(CommandKind.SAFETY_DEMAND, state))


def _received_at(state: RobotStateLike) -> float:
    return state.received_at


def _why(a: _Assessment) -> str:
    if a.cap < 1.0 and a.cap <= a.allowed:
        return f" ({a.cap_reason})"
    return f" ({a.limiting})" if a.limiting else ""


def _state_inputs(state: RobotStateLike | None) -> dict[str, Any] | None:
    """The robot state fields a replay needs."""
    if state is None:
        return None
    return {"received_at": state.received_at, "q": list(state.q), "qd": list(state.qd),
            "safety_mode": int(state.safety_mode), "speed_fraction": state.speed_fraction,
            "speed_scaling": state.speed_scaling, "timestamp": getattr(state, "timestamp", None)}

