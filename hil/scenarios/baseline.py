"""Productivity from ground truth, and the industrial baseline it is measured against: a two-field safety scanner.

Work done is progress along the arm's programmed path: the joint-space path length the arm covered in the window
(the sum of |dq| between consecutive logged states; the motion runs back and forth on a straight joint-space line,
so this is distance along the program). Productivity is that work over the work of the same window with nobody in
the cell: the arm's own model (the UR emulator's `Arm`, the motion's speedJ commands, the slider's ramp, the
protective stop's braking and its 5 s unlock) run from the logged state at the window's start with the slider at
1.0 throughout.

Two baselines are simulated, both what an integrator fits today (`shared/reference/ssm-baseline.md`): a safety
laser scanner whose fields are fixed shapes around the arm's working area (the floor footprint of every capsule
of the arm over its whole programmed path), measuring the person's legs in its scan plane, with

- a warning field at S_p(full speed), and at least so far beyond the protective field that a person crossing it at
  K has not reached the protective field before the arm has slowed to the reduced speed (T_r plus the controller's
  ramp from full to reduced speed: the reference's rule for the warning field): inside it the arm runs at a fixed
  reduced speed;
- a protective field at S_p(reduced speed): inside it a stop, held until the field is clear, then the arm restarts
  at the speed the warning field allows. The stop is wired as the path's stops are: with RTDE among the path's
  stop channels, a protective stop the UR lets unlock only 5 s after it; on the CAN channel alone, the robot's
  Safeguard Stop input with automatic reset, left as soon as the field is clear and the arm has braked.

Both distances use ISO/TS 15066's S_p with the judge's terms (`hil.safety.distance`): v_h = ISO 13855's K = 1.6 m/s,
T_s and B from `hil.robot.stopping` at the field's speed, Z = the scanner's tolerance plus Z_r, the same robot model's
speeds (full: `robot.max_speed_mps` at slider 1.0, the bound the path's v_r has too; reduced: ISO 10218-1's
250 mm/s). The two differ in T_r and C:

- the **fair scanner** (`fair_scanner`, the safety config's `[baseline]`): T_r = a named scanner's datasheet response
  time plus the robot's input reaction, C = ISO 13855's 1200 - 0.4 H for its scan plane's height; and its
  productivity counts as 0 (`ScannerRun.credited`) in a window where its own arm breaks its S_p (the judge's
  rule on the legs it measures), as an integrator's sizing that is not safe earns nothing;
- the **two-field scanner** (`TwoFieldScanner()`, kept as the second column for comparison with earlier figures):
  T_r = this ring's reaction time as it typically ran (the median its decisions stated), C = the path's own.

Each is simulated on the same recorded truth (the scene's people at every logged instant), with its own arm running
the same model as the nominal one; its scanner sees each state with its T_r of delay.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hil.robot.emulator.arm import Arm
from hil.robot.kinematics import ArmModel
from hil.robot.modes import SafetyMode
from hil.robot.stopping import slider_ramp_time_s, stopping_distance_m, stopping_time_s
from hil.safety.config import SafetyConfig
from hil.safety.separation import ArmCapsules
from hil.scenarios import logs
from hil.scenarios.geometry import segment_pair_distances
from hil.scenarios.motion import ACCELERATION_RAD_S2, ArmMotion, waypoints
from hil.scenes.scene import Scene

#: The body parts a scanner's plane (a few decimetres above the floor) sees: thighs and shanks (`PART_NAMES`).
LEG_PARTS = (4, 5, 6, 7)
#: Poses sampled along the programmed path for the working area's footprint.
FOOTPRINT_POSES = 15
#: The safety modes in which the arm is stopped by its safety system.
STOPPED_MODES = (SafetyMode.PROTECTIVE_STOP, SafetyMode.SAFEGUARD_STOP)
#: The simulated controller's step: the UR emulator's logged state period (125 Hz on both series).
SIM_PERIOD_S = 0.008


@dataclass(frozen=True)
class TwoFieldScanner:
    """A baseline's parameters, each from the integrator's rules (module docstring)."""

    name: str = "two-field scanner"
    reduced_speed_mps: float = 0.25      # ISO 10218-1 reduced speed; UR's Reduced mode TCP limit set to it
    tolerance_m: float = 0.10            # Z: a safety scanner's measurement tolerance (vendor manual, 100 mm)
    approach_mps: float = 1.6            # ISO 13855's K for a parallel approach
    unlock_delay_s: float = 5.0          # UR: a protective stop is unlocked 5 s after it occurred, not earlier
    automatic_reset: bool = False        # the stop on the Safeguard Stop input with automatic reset instead
    response_s: float | None = None      # T_r; None: the ring's own as it typically ran
    reach_m: float | None = None         # C; None: the path's `[distance] intrusion_m`
    zero_if_unsafe: bool = False         # its productivity counts as 0 where its own arm breaks S_p


def fair_scanner(config: SafetyConfig, *, automatic_reset: bool) -> TwoFieldScanner:
    """The fair scanner of the safety config's `[baseline]`: its datasheet response time plus the robot's input
    reaction, C for its scan plane, its tolerance, no credit where it is not safe."""
    b = config.baseline
    return TwoFieldScanner(name="fair scanner", reduced_speed_mps=b.reduced_speed_mps, tolerance_m=b.tolerance_m,
                           automatic_reset=automatic_reset,
                           response_s=(b.scanner_response_ms + config.reaction.command_ms) / 1000.0,
                           reach_m=b.reach_m, zero_if_unsafe=True)


@dataclass(frozen=True)
class Fields:
    """The baseline's two fields as distances from the working area's footprint (m), and what sized them."""

    warning_m: float
    protective_m: float
    reduced_fraction: float
    t_r_s: float
    c_m: float

    def as_dict(self) -> dict[str, float]:
        return {k: round(v, 4) for k, v in self.__dict__.items()}


def size_fields(config: SafetyConfig, t_r_s: float, scanner: TwoFieldScanner = TwoFieldScanner()) -> Fields:
    """S = K (T_r + T_s) + v T_r + B + C + Z + Z_r at the reduced speed (protective) and at full speed (warning),
    the warning field widened where needed to protective + K (T_r + the ramp from full to reduced speed). T_r is
    the scanner's own response when it has one, else `t_r_s` (the ring's)."""
    full = config.robot.max_speed_mps
    reduced = min(scanner.reduced_speed_mps, full)
    category = config.distance.stop_category
    t_r = scanner.response_s if scanner.response_s is not None else t_r_s
    c = scanner.reach_m if scanner.reach_m is not None else config.distance.intrusion_m

    def s(v: float) -> float:
        return (scanner.approach_mps * (t_r + stopping_time_s(v, category=category)) + v * t_r
                + stopping_distance_m(v, category=category, speed_limit_mps=full) + c
                + scanner.tolerance_m + config.distance.robot_uncertainty_m)

    protective = s(reduced)
    slowing_s = t_r + slider_ramp_time_s(1.0, reduced / full)
    return Fields(max(s(full), protective + scanner.approach_mps * slowing_s), protective, reduced / full, t_r, c)


@dataclass
class ScannerRun:
    """One baseline's simulated arm over a window."""

    scanner: TwoFieldScanner
    fields: Fields
    productivity: float                   # its work over the nominal
    work_rad: float
    stopped_s: float                      # its arm stopped by its scanner
    fraction: np.ndarray                  # (N,) its slider at each logged state (0 while stopped)
    speed_mps: np.ndarray                 # (N,) its arm's fastest point
    distance_m: np.ndarray                # (N,) the nearest leg to the working area's footprint
    q: np.ndarray                         # (N, 6) its arm's joints at each logged state
    stops: list[float]                    # monotonic times its scanner stopped its arm
    violations: int = 0                   # instants the judge finds its arm too close (judge.py)

    @property
    def credited(self) -> float:
        """Its productivity as the comparison counts it: 0 where it is not safe, if its rules say so."""
        return 0.0 if self.scanner.zero_if_unsafe and self.violations else self.productivity

    def as_dict(self) -> dict[str, object]:
        return {"productivity": round(self.productivity, 4), "credited": round(self.credited, 4),
                "violations": self.violations, "stopped_s": round(self.stopped_s, 3), "fields": self.fields.as_dict()}


@dataclass
class Productivity:
    """Work done in one window, the path's and each baseline's, over the nominal (nobody in the cell)."""

    path: float
    nominal_rad: float                    # joint-space path length with nobody in the cell
    path_rad: float
    path_stopped_s: float                 # slider at 0 or a protective stop in force
    fair: ScannerRun                      # the fair scanner (`fair_scanner`)
    two_field: ScannerRun                 # the two-field scanner as first sized (the ring's T_r, the path's C)

    @property
    def two_field_baseline(self) -> float:
        return self.two_field.productivity

    @property
    def fair_scanner(self) -> float:
        return self.fair.credited

    @property
    def scanners(self) -> tuple[ScannerRun, ScannerRun]:
        return self.fair, self.two_field

    def as_dict(self) -> dict[str, float]:
        return {"path": round(self.path, 4), "fair_scanner": round(self.fair_scanner, 4),
                "two_field_baseline": round(self.two_field_baseline, 4)}


def work_done_rad(q: np.ndarray) -> float:
    """Joint-space path length covered by the states `q` (N, 6)."""
    return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum()) if len(q) > 1 else 0.0


def stopped_s(states: logs.ArmStates) -> float:
    """Time (s) with the slider at 0 or a protective stop in force, over the logged states."""
    if len(states) < 2:
        return 0.0
    dt = np.diff(states.timestamp)
    stopped = (states.speed_fraction[:-1] <= 1e-9) | np.isin(states.safety_mode[:-1], STOPPED_MODES)
    return float(dt[stopped].sum())


Controller = Callable[[int, Arm], None]


def simulate(model: ArmModel, ends: tuple[np.ndarray, np.ndarray], q0: np.ndarray, qd0: np.ndarray,
             timestamps: np.ndarray, controller: Controller | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The arm's work from (q0, qd0) at `timestamps[0]`: the emulator's `Arm` stepped through every logged
    timestamp, the motion's speedJ command each step; `controller(k, arm)` may set the slider or stop the arm
    before step k. Returns (q (N, 6), slider (N,)) at the timestamps."""
    arm = Arm(model, SIM_PERIOD_S, q=q0)
    arm.qd = np.array(qd0, float)
    arm._update_outputs()
    motion = ArmMotion(None, ends)
    direction = ends[1] - ends[0]
    heading = float(np.dot(qd0, direction))
    if abs(heading) > 1e-9:
        motion.target = 1 if heading > 0 else 0
    else:
        motion.target = int(np.abs(ends[1] - q0).max() > np.abs(ends[0] - q0).max())
    n = len(timestamps)
    qs, slider = np.empty((n, 6)), np.empty(n)
    qs[0], slider[0] = arm.q, arm.speed_fraction
    for k in range(1, n):
        if controller is not None:
            controller(k, arm)
        gap = float(timestamps[k] - timestamps[k - 1])
        steps = max(1, int(round(gap / SIM_PERIOD_S)))
        arm.period_s = gap / steps if gap > 0 else SIM_PERIOD_S
        for _ in range(steps):
            if arm.can_move:
                arm.speed_j(motion.command(arm.q), ACCELERATION_RAD_S2)
            arm.step()
        qs[k] = arm.q
        slider[k] = 0.0 if arm.safety_mode in STOPPED_MODES else arm.speed_fraction
    return qs, slider


def footprint(capsules: ArmCapsules, ends: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray,
                                                                                     np.ndarray]:
    """The working area's floor footprint: every capsule at `FOOTPRINT_POSES` poses along the path, on the floor
    plane (z = 0): (start (K, 3), end (K, 3), radius (K,))."""
    starts, ends_, radii = [], [], []
    for s in np.linspace(0.0, 1.0, FOOTPRINT_POSES):
        pose = capsules.pose(ends[0] + s * (ends[1] - ends[0]))
        starts.append(pose.start)
        ends_.append(pose.end)
        radii.append(capsules.radius)
    a, b = np.concatenate(starts), np.concatenate(ends_)
    a[:, 2] = b[:, 2] = 0.0
    return a, b, np.concatenate(radii)


def leg_distances(scene: Scene, tau: np.ndarray, area: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """(N,) the nearest leg of anyone in `scene` to the footprint `area`, on the floor plane (inf: nobody)."""

    fa, fb, fr = area[0][:, :2], area[1][:, :2], area[2]
    out = np.full(len(tau), np.inf)
    for person in scene.people:
        a, b, r, _ = person.skeletons(tau)
        a, b, r = a[:, LEG_PARTS, :2], b[:, LEG_PARTS, :2], r[:, LEG_PARTS]      # on the floor plane
        d, _, _ = segment_pair_distances(a[:, :, None], b[:, :, None], fa[None, None], fb[None, None])
        gap = d - r[:, :, None] - fr[None, None, :]
        out = np.minimum(out, np.maximum(gap.reshape(len(tau), -1).min(axis=1), 0.0))
    return out


class Baseline:
    """Productivity of the path and of both baselines for one arm, motion and safety configuration; the scanners'
    stops wired as the configuration's stop channels are (module docstring) unless `scanners` (fair, two-field)
    says otherwise."""

    def __init__(self, arm: ArmModel, config: SafetyConfig, capsules: ArmCapsules,
                 scanners: tuple[TwoFieldScanner, TwoFieldScanner] | None = None) -> None:
        self.arm = arm
        self.config = config
        self.capsules = capsules
        automatic = not config.stop.rtde
        self.scanners = scanners if scanners is not None else (
            fair_scanner(config, automatic_reset=automatic), TwoFieldScanner(automatic_reset=automatic))
        self.ends = waypoints(arm)
        self.area = footprint(capsules, self.ends)

    def measure(self, states: logs.ArmStates, scene: Scene, t0: float, t_r_s: float,
                speeds: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Productivity:
        """Productivity over the logged `states` (window starting at monotonic `t0`); `t_r_s` the ring's typical
        T_r; `speeds(q, timestamps)` gives the fastest capsule point's speed of a joint trajectory (the judge's)."""
        q0 = states.q[0]
        qd0 = states.qd[0] if states.qd is not None else np.zeros(6)
        nominal_q, _ = simulate(self.arm, self.ends, q0, qd0, states.timestamp)
        nominal = work_done_rad(nominal_q)
        distance = leg_distances(scene, states.t - t0, self.area)
        dt = np.diff(states.timestamp)
        runs = []
        for scanner in self.scanners:
            fields = size_fields(self.config, t_r_s, scanner)
            seen = leg_distances(scene, states.t - t0 - fields.t_r_s, self.area)   # what it has acted on by then
            controller = _ScannerControl(fields, seen, states.t, scanner)
            q, slider = simulate(self.arm, self.ends, q0, qd0, states.timestamp, controller)
            work = work_done_rad(q)
            runs.append(ScannerRun(
                scanner, fields, work / nominal if nominal > 0 else math.nan, work,
                float(dt[slider[:-1] <= 1e-9].sum()) if len(dt) else 0.0, slider, speeds(q, states.timestamp),
                distance, q, controller.stops))
        done = work_done_rad(states.q)
        return Productivity(path=done / nominal if nominal > 0 else math.nan, nominal_rad=nominal, path_rad=done,
                            path_stopped_s=stopped_s(states), fair=runs[0], two_field=runs[1])


class _ScannerControl:
    """The scanner and the robot's safety inputs, stepped with the simulated arm: `seen` is the person's
    distance T_r earlier at each state (the sensing and reaction delay)."""

    def __init__(self, fields: Fields, seen: np.ndarray, t: np.ndarray, scanner: TwoFieldScanner) -> None:
        self.fields = fields
        self.seen = seen
        self.t = t
        self.scanner = scanner
        self.stopped_at: float | None = None
        self.stops: list[float] = []

    def __call__(self, k: int, arm: Arm) -> None:
        d = float(self.seen[k])
        now = float(self.t[k])
        automatic = self.scanner.automatic_reset
        if d <= self.fields.protective_m:
            if self.stopped_at is None:
                if automatic:
                    arm.safeguard_stop()
                else:
                    arm.unlock_after_s = self.scanner.unlock_delay_s
                    arm.protective_stop()
                self.stopped_at = now
                self.stops.append(now)
            return
        if self.stopped_at is not None:
            if automatic:
                if not arm.leave_safeguard_stop():
                    return
            elif now - self.stopped_at < self.scanner.unlock_delay_s or not arm.unlock_protective_stop():
                return
            self.stopped_at = None
        arm.speed_fraction = self.fields.reduced_fraction if d <= self.fields.warning_m else 1.0
