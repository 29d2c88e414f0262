"""What the supervisor assesses before each decision: the fail-safe rules over the radars and the robot state, then
every person present judged against the arm (the rules themselves are stated in `hil.safety.supervisor`).

The live radars' fused points are separated into persons (`hil.safety.person`), remembered where last seen, tracked
over frames (`hil.safety.tracking`) and judged at the arm's speed now: S_p (`hil.safety.distance`) and the fastest
fractions the separation allows by the next frame (`hil.safety.speed`). `Assessor` keeps what the judgement carries
between decisions (the people remembered and tracked, the slider's ramp); the radars' reports are the supervisor's,
which fills them as frames come; the robot state, its pose and the slider are passed in. No I/O, no clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hil.board import Board
from hil.coverage import ring_plane_points, seen_by
from hil.safety.config import SafetyConfig
from hil.safety.distance import DistanceModel, RadarFigures, position_uncertainty_m, reaction_time
from hil.safety.interlock import RestartInterlock
from hil.safety.person import Detection, Person, PersonDetector, PersonMemory
from hil.safety.separation import ArmPose
from hil.safety.speed import SliderRamp, SpeedChooser
from hil.safety.stitch import PointCloud
from hil.safety.tracking import Estimate, Tracker

#: An arm whose fastest point moves slower than this, with the slider at 0 and its ramp run out (the arm settling
#: under its speedJ acceleration), is at rest: it owes nothing to a person close by as long as it stays so (the
#: ground-truth judge's threshold of a moving arm).
STILL_MPS = 0.01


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
class RadarReport:
    """What one radar has reported: its last frame, placed in the base frame, and its decoder's rejections."""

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
class Assessment:
    """What a decision is taken from: a reason to stop, the faults' cap and the fractions the separation allows."""

    stop_reason: str | None          # a reason to stop now, or None
    fault: bool                      # that reason is a fault (not a person the ramp cannot keep S_p for)
    cap: float                       # slider ceiling from faults (1.0 without)
    cap_reason: str | None
    allowed: float                   # fastest fraction with margin (1.0 without persons)
    allowed_up: float                # the same with hysteresis on top
    limiting: str | None             # what limits `allowed`
    inputs: dict[str, Any]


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


def first_sighting_delay_s(config: SafetyConfig, frame_period_s: float) -> float:
    """How much later than their first sighting a person first seen counts (`[person] confirm`): the next
    frame, which comes within `[radar] lost_after_periods` frame periods or the radar is lost; 0 with no
    confirmation."""
    return config.radar.lost_after_periods * frame_period_s if config.person.confirm else 0.0


class Assessor:
    """Judges the ring for a decision: the fail-safe rules, then every person present against the arm."""

    def __init__(self, board: Board, config: SafetyConfig, radars: dict[int, RadarReport]) -> None:
        self.config = config
        self.radars = radars            # the supervisor's: it fills them, this drops their expired rejections
        self.detector = PersonDetector(config.person, config.radar)
        self.distance = DistanceModel(config)
        self.speeds = SpeedChooser(self.distance, config.reaction.command_ms / 1000.0,
                                   keep_slider_stop=config.speed.keep_slider_stop and config.stop.rtde)
        self.tracker = Tracker(config.tracking)
        self.ramp = SliderRamp(config.reaction.command_ms / 1000.0)
        self._ring = _RingGeometry.of(board, config.radar.coverage_range_m)
        self.frame_period_s = max(r.figures.frame_period_s for r in radars.values())
        self.confirm_delay_s = first_sighting_delay_s(config, self.frame_period_s)
        self.memory = PersonMemory(config.person.vanish_hold_s, config.person.cluster_radius_m,
                                   max(config.human.approach_speed_mps, config.human.near_approach_speed_mps),
                                   confirm_within_s=2 * self.confirm_delay_s,
                                   confirm_points=config.person.min_points)
        self.ceiling = self._sensing_ceiling()
        self.interlock = RestartInterlock(config.restart, self._latch_range_m())
        self._tracked_key: tuple | None = None          # the frames the tracker last measured (`_cloud_key`)

    def assess(self, now: float, robot: RobotStateLike | None, pose: ArmPose | None, speed_fraction: float,
               called_stop: str | None) -> Assessment:
        """The fail-safe rules and every person judged against the arm: what the transitions decide from. `pose` is
        the arm as `robot` (the latest state, None before the first) has it, `speed_fraction` the slider last
        commanded, `called_stop` a stop an event called for (it comes before every rule)."""
        cfg = self.config
        stop, reduce, lost, bursts = self._faults(now, robot, called_stop)
        fault = stop is not None
        cap = cfg.modes.degraded_speed_fraction if reduce else 1.0
        inputs: dict[str, Any] = {"lost": lost, "bursts": bursts}
        if robot is None or pose is None:
            return Assessment(stop, fault, cap, reduce, 0.0, 0.0, None, inputs)
        live = [s for s in self.radars if s not in lost]
        cloud = PointCloud.concat([self.radars[s].cloud for s in live])
        detection: Detection = self.detector.detect(cloud, pose)
        period_s = max((self.radars[s].figures.frame_period_s for s in live), default=self.frame_period_s)
        reaction = reaction_time(cfg, period_s, max((self.radars[s].wire_s for s in live), default=0.0))
        motion = self._arm_motion(robot, pose, speed_fraction, now)
        allowed = allowed_up = self.ceiling
        limiting = f"the sensing range ceiling ({self.ceiling:g})" if self.ceiling < 1.0 else None
        persons = []
        measurement = {s: self.radars[s].arrival for s in live}
        for judged in self._judge_persons(now, detection, pose, motion, reaction.total_s, period_s, measurement):
            persons.append(judged.summary)
            if stop is None:
                stop = judged.stop_reason
            if judged.allowed < allowed:
                allowed, limiting = judged.allowed, judged.limiting
            allowed_up = min(allowed_up, judged.allowed_up)
        if self.interlock.held or self.interlock.cleared:
            inputs["interlock"] = self.interlock.summary()
        if self.memory.candidates:
            inputs["candidates"] = [p.summary() for p in self.memory.candidates]
        inputs.update(persons=persons, detection=detection.counts(), t_r=reaction.as_dict(),
                      v_r_mps=round(motion.v_now, 5), arm_speed_mps=round(motion.arm_mps, 5),
                      fraction_now=round(motion.f_now, 5), ceiling=self.ceiling)
        return Assessment(stop, fault, cap, reduce, allowed, allowed_up, limiting, inputs)

    def _arm_motion(self, robot: RobotStateLike, pose: ArmPose, speed_fraction: float, now: float) -> _Motion:
        """The arm's speed as S_p must assume it: the fastest of the slider's ramp, the robot's own fraction and
        the speed its pose measures."""
        self.ramp.follow(speed_fraction, now)
        vmax = self.distance.max_speed_mps
        arm_mps = pose.max_speed_mps
        f_now = max(self.ramp.at(now), robot.speed_fraction * robot.speed_scaling, arm_mps / vmax)
        still = f_now <= 0.0 or (speed_fraction == 0.0 and self.ramp.at(now) == 0.0
                                 and robot.speed_fraction == 0.0 and arm_mps < STILL_MPS)
        return _Motion(f_now=f_now, v_now=max(arm_mps, f_now * vmax), arm_mps=arm_mps, still=still)

    def lost(self, now: float) -> list[int]:
        """The slots whose radar has not reported within `lost_after_periods` frame periods (or never)."""
        after = self.config.radar.lost_after_periods
        return [s for s, r in self.radars.items() if (t := r.lost_at(after)) is None or now > t]

    def _burst(self, radar: RadarReport, now: float) -> int | None:
        """Rejections within the window when they make a burst, else None (expired entries are dropped)."""
        window = self.config.radar.reject_burst_window_s
        while radar.rejections and radar.rejections[0][0] + window <= now:
            radar.rejections.popleft()
        count = sum(n for _, n in radar.rejections)
        return count if count >= self.config.radar.reject_burst_count else None

    def _faults(self, now: float, robot: RobotStateLike | None,
                called_stop: str | None) -> tuple[str | None, str | None, list[int], dict[str, Any]]:
        """(stop reason, reduce reason, lost slots, burst counts) from the fail-safe rules."""
        cfg = self.config
        lost = self.lost(now)
        bursts = {str(s): n for s, r in self.radars.items() if (n := self._burst(r, now)) is not None}
        stop: str | None = None
        if called_stop is not None:
            stop = called_stop
        elif robot is None:
            stop = "no robot state yet"
        elif now - robot.received_at > cfg.robot.state_max_age_s:
            stop = (f"robot state stale: {1000 * (now - robot.received_at):.0f} ms old "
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

    def _judge_persons(self, now: float, detection: Detection, pose: ArmPose, motion: _Motion, t_r_s: float,
                       lookahead_s: float, measurement: dict[int, float | None]) -> list[_Judged]:
        """Every person present (seen now and confirmed, or remembered where last seen), tracked over frames,
        judged."""
        measured = self._cloud_key() != self._tracked_key
        self._tracked_key = self._cloud_key()
        present = self.memory.update(now, detection.persons, pose, measurement)
        present += self.interlock.update(now, self.memory.expired, self.memory.new, pose)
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
        who = (f"person held by the restart interlock (unseen for {p.unseen_s:.1f} s), where last seen {where}"
               if p.held else f"person unseen for {p.unseen_s:.1f} s, where last seen {where}" if p.unseen_s
               else f"person at {where}")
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
        t_r = reaction.total_s + self.confirm_delay_s        # a person first seen counts one measurement later
        z_d = max(position_uncertainty_m(r, radar.figures, cfg.distance.sensor_cells, cfg.distance.angle_cells)
                  for radar in self.radars.values())
        return self.speeds.ceiling(detection_range_m=r, approach_mps=cfg.human.approach_speed_mps,
                                   t_r_s=t_r, z_d_m=z_d, lookahead_s=self.frame_period_s,
                                   extra_m=cfg.distance.margin_m)

    def _latch_range_m(self) -> float:
        """How far from the arm the restart interlock holds a lost person: `[restart] latch_range_m`, never less than
        the S_p the arm at full speed owes a person standing there (ISO 13855's walking speed, the slowest slot's
        Z_d at that range, the ring's T_r), so a person it forgets is owed nothing whatever the arm does."""
        cfg = self.config
        r = cfg.restart.latch_range_m
        t_r = reaction_time(cfg, self.frame_period_s, 0.0).total_s
        for _ in range(8):                   # S_p grows slowly with the range (Z_d): a few steps settle it
            z_d = max(position_uncertainty_m(r, radar.figures, cfg.distance.sensor_cells, cfg.distance.angle_cells)
                      for radar in self.radars.values())
            owed = self.distance.at_speed(approach_mps=0.0, separation_m=r, robot_speed_mps=self.distance.max_speed_mps,
                                          t_r_s=t_r, z_d_m=z_d, tracked=False).total_m
            if owed <= r:
                return r
            r = owed + 0.01
        return r

    def _cloud_key(self) -> tuple:
        """Which frames the fused cloud holds: it changes when a frame arrives (the tracker's measurement)."""
        return tuple((s, r.frame_number, r.arrival) for s, r in sorted(self.radars.items()))
