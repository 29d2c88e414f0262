"""The UR10's stopping data: how long and how far the arm may travel once a stop is requested.

One place for both sides: the safety path takes T_s and the stopping distance B of the ISO/TS 15066 protective
distance from here, and the emulated arm brakes inside the same envelope, so the two never disagree.

Published figures (UR10/CB3 User Manual, §1.6.2 "Stopping times of the Safety System" and §4 "Monitoring of safety
inputs"; 10 kg payload, arm fully extended):

- Stop Category 0 on a limit violation: worst-case stopping time by the TCP speed limit of the safety configuration,
  1.0 / 1.5 / 2.0 / 2.5 / 3.0 m/s -> 450 / 500 / 550 / 600 / 650 ms. (The manual prints the fourth row's limit as
  "1.5 m/s"; 2.5 m/s is read from the sequence.)
- Stop Category 1 and 2: the safety system checks that braking begins within 24 ms, and that every moving joint's
  speed stays under the ramp that decelerates from the joint's normal-mode maximum speed to 0 in 500 ms. Any
  violation escalates to Category 0.

Inferred, not published (marked so the numbers can be replaced when better data exists):

- Category 1/2 in TCP terms: the same ramp applied to the TCP speed, starting from the normal-mode TCP speed limit.
  Under that envelope the arm may hold its speed until the ramp meets it, so the worst-case stopping time is
  24 ms + 500 ms whatever the speed, and the worst-case distance follows from holding then riding the ramp.
- Category 0 by actual speed: the table row for the actual TCP speed (interpolated; below 1.0 m/s the 1.0 m/s row;
  above 3.0 m/s extended linearly), and no deceleration credited over that time (distance = speed x time), an upper
  bound that needs no assumption about the braking profile.
"""

from __future__ import annotations

import math

import numpy as np

from hil.robot.kinematics import UR10

BRAKING_DELAY_S = 0.024          # Cat 1/2: braking must begin within this time of the stop event
MONITORED_RAMP_S = 0.5           # Cat 1/2: the speed bound ramps from the normal-mode maximum to 0 in this time
#: Cat 0: (TCP speed limit m/s, worst-case stopping time s)
CATEGORY0_STOPPING_TIME_S = ((1.0, 0.450), (1.5, 0.500), (2.0, 0.550), (2.5, 0.600), (3.0, 0.650))
DEFAULT_SPEED_LIMIT_MPS = UR10.max_tcp_speed_mps
CATEGORIES = (0, 1, 2)


def monitored_fraction(t_s: float) -> float:
    """Cat 1/2: the fraction of the normal-mode maximum speed a joint (or the TCP) may still have `t_s` after the
    stop event; 1 until braking must have begun, then the 500 ms ramp down to 0."""
    if t_s <= BRAKING_DELAY_S:
        return 1.0
    return max(0.0, 1.0 - (t_s - BRAKING_DELAY_S) / MONITORED_RAMP_S)


def stopping_time_s(tcp_speed_mps: float, *, category: int = 2) -> float:
    """Worst-case time from the stop event to standstill for an arm moving at `tcp_speed_mps`."""
    speed = _check(tcp_speed_mps, category)
    if category == 0:
        return _category0_time_s(speed)
    return BRAKING_DELAY_S + MONITORED_RAMP_S


def stopping_distance_m(tcp_speed_mps: float, *, category: int = 2,
                        speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS) -> float:
    """Worst-case TCP travel from the stop event to standstill for an arm moving at `tcp_speed_mps`.

    Cat 1/2: the speed is held until the monitored ramp (from `speed_limit_mps`, the normal-mode TCP limit) comes
    down to it, then follows the ramp to 0. Cat 0: speed times the Category 0 stopping time.
    """
    speed = _check(tcp_speed_mps, category)
    if category == 0:
        return speed * _category0_time_s(speed)
    limit = max(speed_limit_mps, speed)
    if limit <= 0.0:
        return 0.0
    ramp_s = MONITORED_RAMP_S * speed / limit            # time to ride the ramp from `speed` down to 0
    hold_s = BRAKING_DELAY_S + MONITORED_RAMP_S - ramp_s  # time at full speed before the ramp meets it
    return speed * hold_s + 0.5 * speed * ramp_s


def _category0_time_s(speed: float) -> float:
    limits = np.array([row[0] for row in CATEGORY0_STOPPING_TIME_S])
    times = np.array([row[1] for row in CATEGORY0_STOPPING_TIME_S])
    if speed <= limits[-1]:
        return float(np.interp(speed, limits, times))
    slope = (times[-1] - times[-2]) / (limits[-1] - limits[-2])
    return float(times[-1] + slope * (speed - limits[-1]))


def _check(speed: float, category: int) -> float:
    if category not in CATEGORIES:
        raise ValueError(f"stop category must be one of {CATEGORIES}, got {category!r}")
    speed = float(speed)
    if not math.isfinite(speed) or speed < 0.0:
        raise ValueError(f"TCP speed must be a finite speed >= 0 m/s, got {speed!r}")
    return speed


# ---------------------------------------------------------------------------------------------- the slider's ramp
#: The controller does not apply a new speed fraction at once: it slews the effective fraction (slider times the
#: trajectory limiter) by at most a full scale per this time, the monitored braking slope, so a slider step never
#: asks for more deceleration than a stop would (the UR emulator's model, `hil.robot.emulator.arm`). Estimate for a
#: real controller: measure target_speed_fraction against actual_TCP_speed after a slider step.
SLIDER_RAMP_S = MONITORED_RAMP_S


def slider_fraction_after(from_fraction: float, to_fraction: float, elapsed_s: float, *,
                          delay_s: float = 0.0) -> float:
    """The effective speed fraction `elapsed_s` after a slider change from `from_fraction` to `to_fraction` was
    sent, the command taking `delay_s` to act: unchanged until then, then slewed at full scale per
    `SLIDER_RAMP_S`."""
    ramping = max(0.0, elapsed_s - delay_s)
    step = ramping / SLIDER_RAMP_S
    if to_fraction < from_fraction:
        return max(to_fraction, from_fraction - step)
    return min(to_fraction, from_fraction + step)


def slider_ramp_time_s(from_fraction: float, to_fraction: float) -> float:
    """How long the slider's ramp takes from one effective fraction to another."""
    return abs(from_fraction - to_fraction) * SLIDER_RAMP_S


def stopping_times_s(tcp_speeds_mps: np.ndarray, *, category: int = 2) -> np.ndarray:
    """`stopping_time_s` over an array of speeds (>= 0)."""
    v = np.maximum(np.asarray(tcp_speeds_mps, float), 0.0)
    _check(0.0, category)
    if category != 0:
        return np.full(v.shape, BRAKING_DELAY_S + MONITORED_RAMP_S)
    limits = np.array([row[0] for row in CATEGORY0_STOPPING_TIME_S])
    times = np.array([row[1] for row in CATEGORY0_STOPPING_TIME_S])
    slope = (times[-1] - times[-2]) / (limits[-1] - limits[-2])
    return np.where(v <= limits[-1], np.interp(v, limits, times), times[-1] + slope * (v - limits[-1]))


def stopping_distances_m(tcp_speeds_mps: np.ndarray, *, category: int = 2,
                         speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS) -> np.ndarray:
    """`stopping_distance_m` over an array of speeds (>= 0)."""
    v = np.maximum(np.asarray(tcp_speeds_mps, float), 0.0)
    if category == 0:
        return v * stopping_times_s(v, category=0)
    _check(0.0, category)
    limit = np.maximum(speed_limit_mps, v)
    ramp_s = np.where(limit > 0, MONITORED_RAMP_S * v / np.where(limit > 0, limit, 1.0), 0.0)
    hold_s = BRAKING_DELAY_S + MONITORED_RAMP_S - ramp_s
    return v * hold_s + 0.5 * v * ramp_s
