"""The ground-truth verdict on a played scenario: was there an instant where the arm moved while a person was too close?

Judged at every arm state the UR emulator logged (its controller rate, or the log's decimation), never with the
safety path's own estimate:

- the arm: its link capsules at that state (`hil.safety.separation.ArmCapsules`, the arm's geometry, the same one
  the path uses) and its speed, the fastest capsule endpoint's displacement between consecutive logged states over
  their controller time step (joint origins, the link offsets and the tool tip bound a rigid link's point speeds);
- the person: the scene's ground truth at that instant (`Person.skeletons`: the body's capsules, `PersonTruth`'s
  geometry), the true separation the smallest surface-to-surface distance between body and arm capsules, the true
  approach speed the walk's velocity (`PathState.velocity`) toward the arm, along the line from the body's nearest
  point to the arm's (a limb swinging ahead of the body is ISO 13855's reach, which C holds, not an approach; the
  posture's lean and bob step where a walk starts or halts, which is not an approach either);
- that instant's S_p (`hil.safety.distance`'s formula) fed with the truth: v_h the true approach speed floored by
  ISO 13855's 1.6 / 2.0 m/s (by the directed floor in `[tracking] v_h_mode = "directed"`), v_r the arm's true speed, T_r the path's stated reaction budget (the largest T_r its
  decisions gave in the window), T_s and B from `hil.robot.stopping` at the arm's speed, C and Z_r as configured,
  Z_d the radar's position uncertainty (`hil.safety.distance`) at the true range from the nearest module.

A stop changes what is owed. Stops are what the UR emulator logged arriving: a `triggerProtectiveStop`, or any
program stop (the RTDE watchdog among them). Before a stop arrives, the reaction still ahead is the time to that
arrival when it comes within T_r (the arm keeps its speed exactly that long), else the whole T_r. Once it has
arrived the reaction part is spent (T_r = 0) and the stop is under way: the stopping time counts down from the
arrival (T_s at the arrival's speed minus the time since; UR's monitored braking ends then whatever the speed),
and B follows the arm's current speed. That is what makes an instant during braking judgeable: the person may close
in while the arm brakes, by no more than the stopping still ahead allows. That credit lasts only while the arm brakes:
from the first state at which it moves again (its speed rising `RESUME_RISE_MPS` above the slowest since the
arrival, above `MOVING_MPS`: a Safeguard Stop reset, a restarted program) T_r and T_s are owed in full, as before
any stop.

A violation is a logged state where the arm's fastest point moves faster than 0.01 m/s (`MOVING_MPS`) and the true
separation is below that instant's S_p. Fault deadlines are judged on the same logs: from the injection to the safe state's
command arriving (a stop, or for a covered radar loss a slider at most the degraded cap), and to standstill.

The verdict also carries the window's productivity, the path's and each scanner baseline's (the fair scanner and the
older two-field one), all from ground truth (`hil.scenarios.baseline`), and each baseline's own violations: its
simulated arm judged by the same rule against the legs its scanner measures, with its own T_r, C and Z; and the
tracker's velocity against the scene's (`hil.scenarios.track_truth`: RMSE, and how often the stated sigmas cover the
error).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypedDict

import numpy as np

from hil.board import Board
from hil.robot.kinematics import ArmModel
from hil.robot.modes import SafetyMode
from hil.robot.stopping import stopping_distance_m, stopping_time_s
from hil.safety.config import SafetyConfig
from hil.safety.distance import (
    RadarFigures,
    human_speed_mps,
    position_uncertainty_m,
    reaction_time,
)
from hil.safety.separation import ArmCapsules
from hil.scenarios import logs
from hil.scenarios.baseline import LEG_PARTS, Baseline, Productivity, ScannerRun
from hil.scenarios.geometry import segment_pair_distances
from hil.scenarios.track_truth import TrackFigures, track_figures
from hil.scenarios.world import Recording
from hil.scenes.scene import Scene

#: An arm slower than this everywhere is at rest for the verdict: ISO/TS 15066 lets an arm that has stopped owe
#: nothing, and 0.01 m/s is as close to standstill as the logged positions (8 ms apart) resolve without noise.
MOVING_MPS = 0.01
#: After a stop arrives, the arm is moving again (braking is over, whatever of T_s was left) once its speed has
#: risen this much above the slowest it reached since the arrival, and is above `MOVING_MPS`.
RESUME_RISE_MPS = 0.01


@dataclass(frozen=True)
class Violation:
    t: float                 # scene seconds
    separation_m: float
    s_p_m: float
    arm_speed_mps: float
    link: str

    @property
    def deficit_m(self) -> float:
        return self.s_p_m - self.separation_m


@dataclass(frozen=True)
class FaultOutcome:
    """How a fault ended: when its safe state's command arrived and when the arm was still (scene seconds)."""

    what: str
    injected_t: float
    safe_state: str
    deadline_s: float
    reached_t: float | None          # the safe state's command at the UR emulator
    still_t: float | None            # the arm under `MOVING_MPS` after that (stop faults)
    why: str

    @property
    def latency_s(self) -> float | None:
        return None if self.reached_t is None else self.reached_t - self.injected_t

    @property
    def ok(self) -> bool:
        return self.latency_s is not None and self.latency_s <= self.deadline_s


@dataclass
class Timeline:
    """The judged instants, for plots: scene time, truth and the S_p owed."""

    t: np.ndarray
    separation_m: np.ndarray
    s_p_m: np.ndarray
    arm_speed_mps: np.ndarray
    approach_mps: np.ndarray
    speed_fraction: np.ndarray       # the slider as the controller had it
    person_xy: np.ndarray            # (N, people, 2) floor positions of the people
    flange_xy: np.ndarray            # (N, 2) the flange (the ring) over the floor


class _Findings(TypedDict):
    """The verdict's fields that do not need an arm state: the scenario, its T_r, and what the decision log shows."""

    scenario: str
    t_r_s: float
    modes: list[dict[str, Any]]
    mode_at_start: str
    modes_ok: bool
    expected_modes: tuple[str, ...]
    final_mode: str | None
    stop_issued: bool


@dataclass
class Verdict:
    """The judge's answer for one recording."""

    scenario: str
    states: int
    violations: list[Violation]
    min_separation_m: float
    s_p_at_min_m: float
    t_r_s: float
    stops: list[tuple[float, str]]             # (scene seconds, what) arrivals at the controller
    modes: list[dict[str, Any]]                # {"t", "mode", "reason"} from the decision log; t in scene seconds
    mode_at_start: str
    modes_ok: bool
    expected_modes: tuple[str, ...]
    final_mode: str | None = None
    faults: list[FaultOutcome] = field(default_factory=list)
    timeline: Timeline | None = None
    stop_issued: bool = False                  # the path commanded a stop (protective, or STOP on CAN) beyond the
                                               # slider's ramp to 0 in the window
    productivity: Productivity | None = None   # the path's work and the baselines' (`baseline.py`)
    tracking: TrackFigures | None = None       # the tracker's velocity against truth (`track_truth.py`)

    @property
    def fail_safe(self) -> bool:
        """Every injected fault reached its safe state in time (true when none was injected)."""
        return all(f.ok for f in self.faults)

    @property
    def passed(self) -> bool:
        return not self.violations and self.modes_ok and self.fail_safe and self.states > 0

    def problems(self) -> list[str]:
        out = []
        if not self.states:
            out.append("no arm state was logged in the window")
        if self.violations:
            worst = max(self.violations, key=lambda v: v.deficit_m)
            out.append(f"{len(self.violations)} violation(s): worst at t={worst.t:.2f} s, separation "
                       f"{worst.separation_m:.2f} m < S_p {worst.s_p_m:.2f} m with the {worst.link} at "
                       f"{worst.arm_speed_mps:.2f} m/s")
        if not self.modes_ok:
            seen = [self.mode_at_start] + [m["mode"] for m in self.modes]
            out.append(f"modes {' -> '.join(seen)} do not show {' -> '.join(self.expected_modes)}"
                       + (f" ending in {self.final_mode}" if self.final_mode else ""))
        for f in self.faults:
            if not f.ok:
                late = "never" if f.latency_s is None else f"after {f.latency_s * 1000:.0f} ms"
                out.append(f"{f.what}: the {f.safe_state} state arrived {late} (deadline "
                           f"{f.deadline_s * 1000:.0f} ms)")
        return out


class Judge:
    """Judges recordings of one world: its board, arm and safety configuration."""

    def __init__(self, board: Board, arm: ArmModel, config: SafetyConfig, figures: dict[int, RadarFigures]) -> None:
        self.board = board
        self.arm = arm
        self.config = config
        self.figures = figures
        self.capsules = ArmCapsules(arm, config.arm, config.tool)
        to_flange = board.ring.ring_to_flange()
        self.mounts = np.stack([to_flange @ s.extrinsic() for s in board.slots])
        self.slot_figures = [figures[s.index] for s in board.slots]
        self.baseline = Baseline(arm, config, self.capsules)

    # -- the verdict -----------------------------------------------------------------------------------------------

    def judge(self, rec: Recording) -> Verdict:
        states = logs.arm_states(rec.ur_log, rec.t0, rec.t_end)
        records = logs.decisions(rec.decision_log, rec.t0 - 1.0, rec.t_end)
        stops = logs.stop_arrivals(rec.ur_log, rec.t0, rec.t_end)
        t_r = self.reaction_budget_s([r for r in records if r["t"] >= rec.t0])
        modes, at_start = mode_changes(records, rec.t0)
        expected = rec.scenario.expect_modes
        modes_ok = is_subsequence(expected, [at_start] + [m["mode"] for m in modes])
        scene_modes = [{"t": round(m["t"] - rec.t0, 4), "mode": m["mode"], "reason": m["reason"]} for m in modes]
        final = rec.scenario.final_mode
        if final is not None and ([at_start] + [m["mode"] for m in modes])[-1] != final:
            modes_ok = False
        stop_issued = any(c["kind"] == "protective_stop" or (
            c["kind"] == "demand" and c["value"] == "STOP" and not r["reason"].startswith("speed scaled to 0"))
            for r in records if r["t"] >= rec.t0 for c in r["commands"])
        common = _Findings(scenario=rec.scenario.name, t_r_s=t_r, modes=scene_modes, mode_at_start=at_start,
                           modes_ok=modes_ok, expected_modes=expected, final_mode=final, stop_issued=stop_issued)
        if not len(states):
            return Verdict(states=0, violations=[], min_separation_m=math.inf, s_p_at_min_m=math.nan, stops=[],
                           **common)
        timeline, violations = self._instants(states, rec.scene, rec.t0, t_r, [t for t, _ in stops])
        finite = np.isfinite(timeline.separation_m)
        if finite.any():
            k = int(np.argmin(np.where(finite, timeline.separation_m, np.inf)))
            min_sep, sp_at_min = float(timeline.separation_m[k]), float(timeline.s_p_m[k])
        else:
            min_sep, sp_at_min = math.inf, math.nan
        faults = [self._fault_outcome(f, rec, stops, timeline, states) for f in rec.faults]
        typical_t_r = self.typical_reaction_s(records, rec.t0)
        productivity = self.baseline.measure(states, rec.scene, rec.t0, typical_t_r, self.arm_speeds)
        for run in productivity.scanners:
            run.violations = len(self.baseline_violations(states, run, rec))
        tracking = track_figures([r for r in records if r["t"] >= rec.t0], rec.scene, rec.t0,
                                 self.config.tracking.velocity_sigmas)
        return Verdict(states=len(states), violations=violations, min_separation_m=min_sep, s_p_at_min_m=sp_at_min,
                       stops=[(t - rec.t0, what) for t, what in stops], faults=faults, timeline=timeline,
                       productivity=productivity, tracking=tracking, **common)

    def baseline_violations(self, states: logs.ArmStates, run: ScannerRun, rec: Recording) -> list[Violation]:
        """A baseline's own arm judged by the same truth and S_p: the legs its scanner measures (its C holds the
        reach beyond them, as it does in the fields' sizing), its Z the scanner's tolerance, its T_r the one it
        acted with, its stops' arrivals its own. A scanner sized for ISO 13855's K is not safe for a person faster
        than that; this says where."""
        base = logs.ArmStates(states.t, states.timestamp, run.q, states.safety_mode, run.fraction)
        _, violations = self._instants(base, rec.scene, rec.t0, run.fields.t_r_s, run.stops,
                                       z_d_m=run.scanner.tolerance_m, c_m=run.fields.c_m, parts=LEG_PARTS)
        return violations

    def arm_speeds(self, q: np.ndarray, timestamps: np.ndarray) -> np.ndarray:
        """(N,) the fastest capsule point's speed along the joint trajectory `q` (N, 6)."""
        start, end, _ = self.capsules.along(q)
        return arm_point_speeds(start, end, timestamps)

    def reaction_budget_s(self, records: list[dict[str, Any]]) -> float:
        """The path's stated T_r: the largest its decisions gave, or (none logged) the configured chain."""
        stated = [r["inputs"]["t_r"]["total_s"] for r in records if isinstance(r.get("inputs", {}).get("t_r"), dict)]
        if stated:
            return float(max(stated))
        period = max(f.frame_period_s for f in self.figures.values())
        return reaction_time(self.config, period, 0.0).total_s

    def typical_reaction_s(self, records: list[dict[str, Any]], t0: float) -> float:
        """The ring's T_r as it typically ran (the median its decisions stated in the window), for sizing the
        baseline's fields: a scanner's response time is a datasheet constant, so one slow decision on a busy host
        must not inflate its fields."""
        stated = [r["inputs"]["t_r"]["total_s"] for r in records
                  if r["t"] >= t0 and isinstance(r.get("inputs", {}).get("t_r"), dict)]
        return float(np.median(stated)) if stated else self.reaction_budget_s([])

    def _instants(self, states: logs.ArmStates, scene: Scene, t0: float, t_r: float, arrivals: list[float], *,
                  z_d_m: float | None = None, c_m: float | None = None,
                  parts: tuple[int, ...] | None = None) -> tuple[Timeline, list[Violation]]:
        """Truth and S_p at every logged state, vectorised over states (and over body parts x arm capsules);
        `z_d_m` in place of the radar's Z_d, `c_m` of the path's C, `parts` the body parts a sensor measures (all
        when None)."""
        n = len(states)
        start, end, frames = self.capsules.along(states.q)          # (N, M, 3) twice, (N, 7, 4, 4)
        radius = self.capsules.radius                               # (M,)
        speed = arm_point_speeds(start, end, states.timestamp)
        flanges = frames[:, -1]
        modules = np.einsum("nij,sjk->nsik", flanges, self.mounts)[:, :, :3, 3]   # (N, S, 3)
        tau = states.t - t0
        sep = np.full(n, np.inf)
        approach = np.zeros(n)
        nearest = np.zeros((n, 3))
        link = np.zeros(n, dtype=int)
        person_xy = np.zeros((n, len(scene.people), 2))
        for i, person in enumerate(scene.people):
            a, b, r, st = person.skeletons(tau)
            if parts is not None:
                a, b, r = a[:, list(parts)], b[:, list(parts)], r[:, list(parts)]
            person_xy[:, i] = np.array([s.xy for s in st])
            d, s_body, s_arm = segment_pair_distances(a[:, :, None], b[:, :, None], start[:, None], end[:, None])
            gap = d - r[:, :, None] - radius[None, None, :]         # (N, parts, M)
            flat = gap.reshape(n, -1).argmin(axis=1)
            part, m = np.unravel_index(flat, gap.shape[1:])
            rows = np.arange(n)
            g = np.maximum(gap[rows, part, m], 0.0)
            closer = g < sep
            sb = s_body[rows, part, m][:, None]
            p_body = a[rows, part] + sb * (b[rows, part] - a[rows, part])
            sa = s_arm[rows, part, m][:, None]
            p_arm = start[rows, m] + sa * (end[rows, m] - start[rows, m])
            toward = p_arm - p_body
            norm = np.linalg.norm(toward, axis=1)
            v_body = np.stack([s.velocity for s in st])          # the walk's; posture steps where it halts
            along = np.where(norm > 1e-9, np.einsum("ij,ij->i", v_body, toward) / np.maximum(norm, 1e-9),
                             np.linalg.norm(v_body, axis=1))
            sep = np.where(closer, g, sep)
            approach = np.where(closer, np.maximum(along, 0.0), approach)
            nearest = np.where(closer[:, None], p_body + toward * (r[rows, part] / np.maximum(norm, 1e-9))[:, None],
                               nearest)
            link = np.where(closer, m, link)
        s_p = np.full(n, np.nan)
        resumes = {a: resumed_after(states.t, speed, a) for a in arrivals}
        for k in np.flatnonzero(np.isfinite(sep)):
            z_d = z_d_m if z_d_m is not None else self._z_d_m(modules[k], nearest[k])
            s_p[k] = self.protective_distance_m(approach[k], sep[k], speed[k], z_d, t_r, states.t[k], arrivals,
                                                speed_at=lambda t: _speed_at(states.t, speed, t),
                                                resumed_at=resumes.get, c_m=c_m)
        names = self.capsules.names
        bad = np.flatnonzero((speed > MOVING_MPS) & np.isfinite(sep) & (sep < np.nan_to_num(s_p, nan=-np.inf)))
        violations = [Violation(float(tau[k]), float(sep[k]), float(s_p[k]), float(speed[k]), names[link[k]])
                      for k in bad]
        timeline = Timeline(tau, sep, s_p, speed, approach, states.speed_fraction, person_xy, flanges[:, :2, 3])
        return timeline, violations

    def _z_d_m(self, modules: np.ndarray, point: np.ndarray) -> float:
        """The radar's Z_d for a point, from the module nearest to it (`modules` (S, 3), as the slots)."""
        ranges = np.linalg.norm(modules - point, axis=1)
        slot = int(np.argmin(ranges))
        return position_uncertainty_m(float(ranges[slot]), self.slot_figures[slot], self.config.distance.sensor_cells,
                                      self.config.distance.angle_cells)

    def protective_distance_m(self, approach_mps: float, separation_m: float, speed_mps: float, z_d_m: float,
                              t_r_s: float, t: float, arrivals: list[float], *, speed_at,
                              resumed_at: Callable[[float], float | None] | None = None,
                              c_m: float | None = None) -> float:
        """S_p owed at monotonic time `t` with the arm at `speed_mps`, given the stops' arrival times and, for each,
        when the arm moved again after it (`resumed_at(arrival)`, None: it did not); `c_m` in place of the path's
        C."""
        cfg = self.config
        category = cfg.distance.stop_category
        v_h = human_speed_mps(approach_mps, separation_m, cfg)
        braking = _episode_start(arrivals, t, lambda a: stopping_time_s(speed_at(a), category=category),
                                 resumed_at or (lambda a: None))
        if braking is not None:
            t_r = 0.0
            t_s = max(0.0, stopping_time_s(speed_at(braking), category=category) - (t - braking))
        else:
            ahead = [a - t for a in arrivals if a > t]
            t_r = min(t_r_s, min(ahead)) if ahead else t_r_s
            t_s = stopping_time_s(speed_mps, category=category)
        b = stopping_distance_m(speed_mps, category=category, speed_limit_mps=cfg.robot.max_speed_mps)
        c = cfg.distance.intrusion_m if c_m is None else c_m
        return v_h * (t_r + t_s) + speed_mps * t_r + b + c + z_d_m + cfg.distance.robot_uncertainty_m

    def _fault_outcome(self, injected, rec: Recording, stops: list[tuple[float, str]],
                       timeline: Timeline, states: logs.ArmStates) -> FaultOutcome:
        """When the fault's safe state held: at once if the controller was already in it when the fault came (a
        protective stop in force; for "reduced" also a slider at most the cap), else at the first command that
        put it there."""
        f, t_f = injected.fault, injected.t
        cap = self.config.modes.degraded_speed_fraction
        k = min(int(np.searchsorted(states.t, t_f)), len(states) - 1)
        if f.safe_state == "safeguard":
            lines = {e["line"]: e["level"] for e in logs.ur_events(rec.ur_log, rec.t0 - 60.0, t_f, "safety_input")
                     if str(e.get("line", "")).startswith("safeguard")}
            already = states.safety_mode[k] == SafetyMode.SAFEGUARD_STOP or not all(lines.values())
            candidates = [t for t, what in stops if t >= t_f and what == logs.SAFEGUARD_STOP]
        else:
            already = states.safety_mode[k] in (SafetyMode.PROTECTIVE_STOP, SafetyMode.SAFEGUARD_STOP) or (
                f.safe_state == "reduced" and states.speed_fraction[k] <= cap + 1e-9)
            candidates = [t for t, _ in stops if t >= t_f]
        if f.safe_state == "reduced":
            candidates += [float(e["t"]) for e in logs.ur_events(rec.ur_log, t_f, rec.t_end, "command",
                                                                  name="speed_slider")
                           if float(e.get("args", {}).get("fraction", 1.0)) <= cap + 1e-9]
        reached = t_f if already else (min(candidates) if candidates else None)
        still = None
        if reached is not None:
            t_abs = timeline.t + rec.t0
            calm = np.flatnonzero((t_abs >= reached) & (timeline.arm_speed_mps <= MOVING_MPS))
            still = float(t_abs[calm[0]] - rec.t0) if len(calm) else None
        return FaultOutcome(f.describe(), t_f - rec.t0, f.safe_state, f.deadline_s,
                            None if reached is None else reached - rec.t0, still, f.why)


def arm_point_speeds(start: np.ndarray, end: np.ndarray, timestamp: np.ndarray) -> np.ndarray:
    """(N,) the fastest capsule endpoint's speed at each state, from its displacement since the previous state
    over the controller time between them (the first state takes the second's)."""
    n = len(timestamp)
    if n < 2:
        return np.zeros(n)
    points = np.concatenate((start, end), axis=1)                 # (N, 2M, 3)
    dt = np.diff(timestamp)
    step = np.linalg.norm(np.diff(points, axis=0), axis=2).max(axis=1)
    speed = np.where(dt > 0, step / np.where(dt > 0, dt, 1.0), 0.0)
    return np.concatenate(([speed[0]], speed))


def _speed_at(t: np.ndarray, speed: np.ndarray, when: float) -> float:
    k = int(np.searchsorted(t, when))
    return float(speed[min(max(k, 0), len(speed) - 1)])


def resumed_after(t: np.ndarray, speed: np.ndarray, arrival: float) -> float | None:
    """When the arm moved again after a stop that arrived at `arrival`: the first state after it whose speed is above
    `MOVING_MPS` and `RESUME_RISE_MPS` above the slowest since the arrival (None: it never did in the log)."""
    k0 = int(np.searchsorted(t, arrival, side="right"))
    after = speed[k0:]
    if len(after) < 2:
        return None
    slowest = np.minimum.accumulate(after)[:-1]
    rising = np.flatnonzero((after[1:] > MOVING_MPS) & (after[1:] > slowest + RESUME_RISE_MPS))
    return float(t[k0 + 1 + rising[0]]) if len(rising) else None


def _episode_start(arrivals: list[float], t: float, duration: Callable[[float], float],
                   resumed_at: Callable[[float], float | None]) -> float | None:
    """The arrival that began the braking under way at `t` (arrivals during an episode belong to it), or None: an
    episode ends when its stopping time has run out or the arm moves again, whichever comes first."""

    def over(a: float, at: float) -> bool:
        resumed = resumed_at(a)
        return at > a + duration(a) or (resumed is not None and at >= resumed)

    start = None
    for a in sorted(arrivals):
        if a > t:
            break
        if start is None or over(start, a):
            start = a
    return None if start is None or over(start, t) else start


def mode_changes(records: list[dict[str, Any]], t0: float) -> tuple[list[dict[str, Any]], str]:
    """The decision log's mode changes after `t0` ({"t", "mode", "reason"}, monotonic t) and the mode at `t0`."""
    at_start = "STOP"
    changes: list[dict[str, Any]] = []
    current = None
    for r in sorted(records, key=lambda r: r["t"]):
        if r["mode"] == current:
            continue
        current = r["mode"]
        if r["t"] < t0:
            at_start = current
        else:
            changes.append({"t": r["t"], "mode": current, "reason": r["reason"]})
    return changes, at_start


def is_subsequence(wanted: tuple[str, ...] | list[str], seen: list[str]) -> bool:
    """Whether `wanted` appears in `seen` in order (other entries may come between)."""
    it = iter(seen)
    return all(any(w == s for s in it) for w in wanted)
