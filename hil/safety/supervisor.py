"""The safety supervisor: a pure decision function over events, returning `Decision`s with the commands to send.

Events: `start`, a radar frame arrived (`on_frame`), a robot state arrived (`on_robot_state`), decoder rejections
were counted (`on_rejections`), time passed (`on_tick`, at the deadline `next_deadline()` names), the path missed
its own deadline (`on_overrun`), an operator gave the reset (`on_reset`). The supervisor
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
  5 s); the slider is set before the unlock. An arm at rest (slider 0, ramp run out, under 0.01 m/s) owes nothing
  to a person close by. A person who drops out of every frame still counts where last seen for `vanish_hold_s`
  (`PersonMemory`); one lost within `[restart] latch_range_m` of the arm counts there until evidence clears them:
  seen again, or a reset (`hil.safety.interlock`; never time alone).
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
stream, a corrupted one) is adopted as a stop and resumed from by the same rules; within `RESET_GRACE_S` of a
reset request it is the reset still taking, until the robot reports NORMAL or REDUCED (a protective stop not yet
unlocked hides the input: on both channels the unlock may land before the RUN that raises it).
"""

from __future__ import annotations

import bisect
from typing import Any

from hil.board import Board
from hil.radar.frames import Frame
from hil.robot.kinematics import ArmModel
from hil.robot.modes import SafetyMode
from hil.safety.assessment import Assessor, RadarReport, RobotStateLike
from hil.safety.commands import Command, CommandKind, Decision, Mode
from hil.safety.config import SafetyConfig, load_safety_config
from hil.safety.distance import DistanceModel, RadarFigures, frame_wire_time_s, radar_figures
from hil.safety.person import PersonDetector
from hil.safety.separation import ArmCapsules, ArmPose
from hil.safety.stitch import PointCloud, Stitcher
from hil.safety.transitions import TRANSITIONS, Timers

#: After an unlock, a robot still reporting a protective stop this long later gets the unlock again.
UNLOCK_RETRY_S = 1.0
#: Robot states kept to stitch a frame with the arm as it was when the frame's chirps ran (a frame spends up to a
#: frame period on the wire; states come at the controller rate or at least every watchdog kick).
STATE_HISTORY = 64
#: After a reset request, how long the robot may still report a Safeguard Stop before it counts as the module's own
#: (one SCT of valid stream before the module takes the reset, its output response, the robot's next state); over
#: as soon as the robot reports a mode that shows its Safeguard Stop input high (`SHOWS_SAFEGUARD_HIGH`).
RESET_GRACE_S = 0.5
#: The safety modes in which a low Safeguard Stop input would show as SAFEGUARD_STOP: any other stop (a protective
#: stop not yet unlocked, a fault, an emergency stop) hides the input, so it says nothing of whether the reset took.
SHOWS_SAFEGUARD_HIGH = (SafetyMode.NORMAL, SafetyMode.REDUCED)


class Supervisor:
    """Decides modes and commands for one ring on one arm; see the module docstring for the rules.

    Its state is `mode` (with the slider last commanded and the reason) and `timers`; each mode has one transition
    (`hil.safety.transitions`) from an assessment of the ring (`hil.safety.assessment`) to the next mode, the slider,
    the reason and the commands."""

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
        self.radars = {s.index: RadarReport(radars[s.index]) for s in board.slots}
        self.assessor = Assessor(board, config, self.radars)
        self._kick_interval_s = 1.0 / (3.0 * config.robot.watchdog_hz)
        self.deadline_s = config.reaction.deadline_ms / 1000.0
        # state
        self.robot: RobotStateLike | None = None
        self._history: list[RobotStateLike] = []       # recent states, oldest first (at most STATE_HISTORY)
        self._poses: dict[int, tuple[RobotStateLike, ArmPose]] = {}          # id(state) -> its pose
        self.mode = Mode.STOP
        self.speed_fraction = 0.0
        self.reason = "not started"
        self.timers = Timers()
        self._transitions = TRANSITIONS
        self.overruns = 0
        self._overrun: str | None = None       # an overrun not yet acted on
        self._safeguard: str | None = None     # a Safeguard Stop the robot reported, not yet acted on
        self.demanded: str | None = None       # the safe state last demanded on CAN
        self._started = False
        self._assessed_at: float | None = None      # the last assessment (`_decide`)

    @classmethod
    def for_board(cls, board: Board, arm: ArmModel, config: SafetyConfig | None = None) -> Supervisor:
        """A supervisor for `board`, each slot's radar figures taken from the cfg the board gives it (validated by
        the firmware model), with `config` or the shipped defaults."""
        config = config if config is not None else load_safety_config()
        return cls(board, arm, config, radar_figures(board, config))

    # what callers read of the assessor and the timers ------------------------------------------------------------

    @property
    def distance(self) -> DistanceModel:
        return self.assessor.distance

    @property
    def detector(self) -> PersonDetector:
        return self.assessor.detector

    @property
    def frame_period_s(self) -> float:
        """The slowest radar's frame period."""
        return self.assessor.frame_period_s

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
                and state.safety_mode in SHOWS_SAFEGUARD_HIGH):
            t.reset_sent_at = None               # the robot runs with its Safeguard Stop input high: the reset took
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
        inputs = {"robot": _state_inputs(self.robot), "due": due}
        if self._only_the_kick_is_due(now):
            commands: list[Command] = []
            self._kick(now, self.assessor.lost(now), commands)
            inputs["kick_only"] = True
            return Decision(now, "tick", self.mode, self.speed_fraction, tuple(commands), self.reason, inputs)
        return self._decide(now, "tick", inputs)

    def _only_the_kick_is_due(self, now: float) -> bool:
        """Nothing but the watchdog kick has come due since the last assessment: no deadline of `_event_times`
        passed, no stop called. The last assessment then stands (the next frame's, at most a frame period later,
        is what T_r's sampling allows for), so the kick needs none of its own: a full one at every kick, three a
        watchdog period, cost as much as the frames' and made them wait behind it."""
        last = self._assessed_at
        if last is None or self._overrun is not None or self._safeguard is not None:
            return False
        return not any(last < t <= now for t in self._event_times())

    def on_overrun(self, what: str, latency_s: float, now: float) -> Decision:
        """The path handed a decision's commands `latency_s` after its cause (more than the deadline): STOP."""
        self._require_started()
        self._note_overrun(f"{what} handed over {1000 * latency_s:.0f} ms after its last byte")
        return self._decide(now, "overrun", {"what": what, "latency_s": latency_s,
                                             "robot": _state_inputs(self.robot)})

    def on_reset(self, now: float, source: str = "reset") -> Decision:
        """A reset action (an operator who overlooks the zone confirms it empty; `[restart] reset`): the restart
        interlock clears every person it holds; the resume then follows the usual rules."""
        self._require_started()
        cleared = self.assessor.interlock.reset(now)
        return self._decide(now, "reset", {"source": source, "cleared": [c.summary() for c in cleared],
                                           "robot": _state_inputs(self.robot)})

    def next_deadline(self, now: float) -> float | None:
        """The next time after `now` at which `on_tick` may change something: a radar or the robot going stale, a
        hold ending, the unlock becoming allowed, a rejection burst ending; or the watchdog kick (even if overdue)."""
        times = self._event_times()
        if self.timers.last_kick is not None:
            times.append(max(self.timers.last_kick + self._kick_interval_s, now))
        future = [t for t in times if t >= now]
        return min(future) if future else None

    def _event_times(self) -> list[float]:
        """The times at which an assessment may come out otherwise than the last (all but the kick's)."""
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
        if (forget := self.assessor.memory.next_expiry()) is not None:
            times.append(forget)
        return times

    # what the events keep: the robot states and their poses, the stops they call for ------------------------------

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

    def _called_stop(self) -> str | None:
        """The stop an event called for and no decision has acted on yet: an overrun first, then a Safeguard Stop."""
        if self._overrun is not None:
            stop, self._overrun = self._overrun, None
            return stop
        if self._safeguard is not None:
            stop, self._safeguard = self._safeguard, None
            return stop
        return None

    def _note_overrun(self, what: str) -> None:
        self.overruns += 1
        self._overrun = f"the path overran its {1000 * self.deadline_s:.0f} ms deadline: {what}"

    def _note_rejections(self, radar: RadarReport, total: int, now: float) -> None:
        if radar.rejected_total is not None and total > radar.rejected_total:
            radar.rejections.append((now, total - radar.rejected_total))
        radar.rejected_total = total if radar.rejected_total is None else max(total, radar.rejected_total)

    # the decision: the assessment, the mode's transition, what any mode may owe -----------------------------------

    def _decide(self, now: float, event: str, inputs: dict[str, Any]) -> Decision:
        """Assess, take the mode's transition, then add what any mode may owe: the unlock again, the CAN demand,
        the watchdog kick."""
        a = self.assessor.assess(now, self.robot, self._arm_pose(), self.speed_fraction, self._called_stop())
        self._assessed_at = now
        step = self._transitions[self.mode](a, now, self.timers, self.config, self.speed_fraction)
        self.mode, self.speed_fraction, self.reason = step.mode, step.speed_fraction, step.reason
        commands = list(step.commands)
        self._unlock_again(now, commands)
        self._demand(commands)
        self._kick(now, a.inputs["lost"], commands)
        inputs.update(a.inputs)
        inputs.update(allowed=a.allowed, allowed_up=a.allowed_up, cap=a.cap)
        return Decision(now, event, self.mode, self.speed_fraction, tuple(commands), self.reason, inputs)

    def _adopt_protective_stop(self, at: float) -> None:
        """A protective stop this supervisor did not make (a previous path's, or the robot's own), reported at `at`:
        STOP, held and unlocked by the rules of one made for a fault. The robot's event, not an assessment: the
        decision that follows takes STOP's transition."""
        t = self.timers
        t.protective, t.slider_stopped, t.raise_held, t.fault_stopped = True, False, False, True
        t.stopped_at = t.stop_seen_at = at
        self.mode, self.speed_fraction = Mode.STOP, 0.0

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


def _state_inputs(state: RobotStateLike | None) -> dict[str, Any] | None:
    """The robot state fields a replay needs."""
    if state is None:
        return None
    return {"received_at": state.received_at, "q": list(state.q), "qd": list(state.qd),
            "safety_mode": int(state.safety_mode), "speed_fraction": state.speed_fraction,
            "speed_scaling": state.speed_scaling, "timestamp": getattr(state, "timestamp", None)}
