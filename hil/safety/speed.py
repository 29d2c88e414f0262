"""The speed the separation allows: the largest slider fraction whose S_p, with the braking to it, still fits.

The controller slews the effective speed fraction (`hil.robot.stopping.SLIDER_RAMP_S`), so a lower slider is not
a lower speed at once: until the command acts (`command_s`) the arm keeps its speed, then it ramps down. The path
decides again at the next frame (`lookahead_s`), and a protective stop then must still be in time. So a fraction f'
is allowed when, at the next decision (or at standstill, if the ramp gets there first),

    separation - (v_h + v_now) t  >=  S_p(v(t)) + extra,      v(t) = the ramp from the current fraction toward f'

(raising counts the new speed at once; S_p is ISO/TS 15066's with the protective stop's T_s and B at v(t)), and
S_p(v_now) holds now. S_p(v) is convex in v and the separation falls linearly, so holding at the two ends of the
interval holds in between. With `keep_slider_stop` (`[speed]` of the safety config), a speed is allowed only if,
from the speed reached at the next decision, the slider's own ramp to 0 still ends with S_p(0) kept (the person
closing at v_h and the arm riding the ramp meanwhile): then a person walking in is met by slowing and a slider stop,
not by a protective stop and its 5 s unlock (the supervisor asks for it only while stops go out over RTDE). The
slider stop (f' = 0) is the first test alone; when even that fails, the arm is not still, and only a protective stop
can keep S_p. An arm already at standstill owes nothing for a person close by, as long as it stays still.

`SliderRamp` follows the effective fraction the path has commanded (an upper bound: a ramp down is credited only from
when the path noticed its own command plus the command delay; a raise counts at once). Pure arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.robot.stopping import (
    SLIDER_RAMP_S,
    slider_fraction_after,
    stopping_distances_m,
    stopping_times_s,
)
from hil.safety.distance import DistanceModel, human_speed_mps


@dataclass
class SliderRamp:
    """The effective speed fraction's upper bound after the path's slider commands."""

    command_s: float
    start: float = 0.0            # the effective fraction when the last command was noticed
    target: float = 0.0           # the slider commanded
    since: float = 0.0

    def at(self, t: float) -> float:
        if self.target >= self.start:
            return self.target
        return slider_fraction_after(self.start, self.target, t - self.since, delay_s=self.command_s)

    def follow(self, commanded: float, now: float) -> None:
        """Note the slider the path has commanded (call it every decision)."""
        if commanded != self.target:
            self.start, self.target, self.since = self.at(now), commanded, now


@dataclass(frozen=True)
class SpeedChoice:
    allowed: float                # largest grid fraction (>= the minimum) that keeps S_p, else 0.0
    slider_stop_ok: bool          # the slider's ramp to 0 keeps S_p (or the arm is still)


class SpeedChooser:
    """Evaluates the rule above over the slider grid of a `DistanceModel`."""

    def __init__(self, model: DistanceModel, command_s: float, *, keep_slider_stop: bool = True) -> None:
        self.model = model
        self.command_s = command_s
        self.keep_slider_stop = keep_slider_stop
        self.fractions = model.fractions
        self._grid = np.append(model.fractions, 0.0)      # the slider grid and the slider stop
        self.vmax = model.max_speed_mps

    def _s_p(self, v: np.ndarray, v_h: float, t_r_s: float, z_d_m: float) -> np.ndarray:
        """S_p (m) at the arm speeds `v` (array), the formula of `hil.safety.distance`."""
        c = self.model.config
        category = c.distance.stop_category
        return (v_h * (t_r_s + stopping_times_s(v, category=category)) + v * t_r_s
                + stopping_distances_m(v, category=category, speed_limit_mps=self.vmax)
                + c.distance.intrusion_m + z_d_m + c.distance.robot_uncertainty_m)

    def owed_over(self, f_new: np.ndarray, *, f_now: float, v_now: float, approach_mps: float, separation_m: float,
                  t_r_s: float, z_d_m: float, lookahead_s: float, tracked: bool = True) -> np.ndarray:
        """What the separation must exceed now for each new fraction in `f_new` (the module docstring's rule)."""
        f_new = np.asarray(f_new, float)
        v_h = human_speed_mps(approach_mps, separation_m, self.model.config, tracked=tracked)
        lowering = f_new < f_now
        stops = lowering & (f_new == 0.0)
        still_at = np.where(stops, self.command_s + (f_now - f_new) * SLIDER_RAMP_S, np.inf)
        t = np.where(lowering, np.minimum(lookahead_s, still_at), lookahead_s)
        ramped = np.maximum(f_new, f_now - np.maximum(0.0, t - self.command_s) / SLIDER_RAMP_S)
        f_t = np.where(lowering, ramped, f_new)
        fastest = np.maximum(v_now, f_new * self.vmax)
        closing = (v_h + fastest) * t
        n = len(f_new)
        s_p = self._s_p(np.concatenate((f_t * self.vmax, fastest, [0.0])), v_h, t_r_s, z_d_m)
        owed = s_p[:n] + closing
        if v_now > 0:
            owed = np.maximum(owed, s_p[n:2 * n])
        if self.keep_slider_stop:
            # from the speed reached then, the slider's own stop must still keep S_p when the arm comes to rest
            ramp_s = self.command_s + f_t * SLIDER_RAMP_S
            arm_m = f_t * self.vmax * (self.command_s + f_t * SLIDER_RAMP_S / 2)
            owed = np.where(f_new > 0.0, np.maximum(owed, s_p[-1] + closing + v_h * ramp_s + arm_m), owed)
        return owed

    def owed_m(self, *, f_new: float, **kw) -> float:
        """`owed_over` for one new fraction."""
        return float(self.owed_over(np.array([f_new]), **kw)[0])

    def choose(self, *, f_now: float, v_now: float, approach_mps: float, separation_m: float, t_r_s: float,
               z_d_m: float, lookahead_s: float, extra_m: float, still: bool, tracked: bool = True,
               keep_slowest: bool = False, hysteresis_m: float | None = None) -> tuple[SpeedChoice, float]:
        """The largest fraction with `extra_m` to spare (with `keep_slowest`, the slowest one when it keeps S_p
        without the spare), whether the slider stop keeps S_p, and the largest fraction with `hysteresis_m` more
        to spare (for raising; 0.0 when none)."""
        owed = self.owed_over(self._grid, f_now=f_now, v_now=v_now, approach_mps=approach_mps,
                              separation_m=separation_m, t_r_s=t_r_s, z_d_m=z_d_m, lookahead_s=lookahead_s,
                              tracked=tracked)
        on_grid = owed[:-1]

        def fastest(spare: float) -> float:
            ok = separation_m >= on_grid + spare
            return float(self.fractions[np.flatnonzero(ok)[-1]]) if ok.any() else 0.0

        allowed = fastest(extra_m)
        if allowed == 0.0 and keep_slowest and separation_m >= on_grid[0]:
            allowed = float(self.fractions[0])             # the margin is for slowing early, not for stopping
        up = fastest(extra_m + hysteresis_m) if hysteresis_m is not None else allowed
        return SpeedChoice(allowed, still or separation_m >= owed[-1]), up

    def ceiling(self, *, detection_range_m: float, approach_mps: float, t_r_s: float, z_d_m: float,
                lookahead_s: float, extra_m: float) -> float:
        """The fastest fraction from which a person appearing `detection_range_m` away can be met by slowing to
        the minimum fraction rather than by a stop."""
        slowest = float(self.fractions[0])
        for f in self.fractions[::-1]:
            owed = self.owed_m(f_now=float(f), v_now=float(f) * self.vmax, f_new=slowest, approach_mps=approach_mps,
                               separation_m=detection_range_m, t_r_s=t_r_s, z_d_m=z_d_m, lookahead_s=lookahead_s,
                               tracked=False)
            if detection_range_m >= owed + extra_m:
                return float(f)
        return slowest
