"""How a person moves over the floor: standing, back and forth, figure-eight, routes with waits, intrusions."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    pass


@dataclass(frozen=True)
class PathState:
    """Where a walker is on its path: floor position, heading (rad, from +x), distance walked so far, speed."""

    xy: np.ndarray
    heading_rad: float
    walked_m: float
    speed_mps: float

    @property
    def velocity(self) -> np.ndarray:
        """(3,) the walker's velocity along the path [m/s]."""
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad), 0.0]) * self.speed_mps


class Path(Protocol):
    def at(self, t: float) -> PathState: ...


@dataclass(frozen=True)
class Standing:
    """Standing still at `xy`, facing `facing_rad` (from +x, counter-clockwise)."""

    xy: tuple[float, float]
    facing_rad: float = math.pi

    def at(self, t: float) -> PathState:
        return PathState(np.asarray(self.xy, float), self.facing_rad, 0.0, 0.0)


@dataclass(frozen=True)
class BackAndForth:
    """From `start` to `end` at `speed_mps`, back at `return_speed_mps` (default the same), pausing `dwell_s` at
    each end; repeats forever. A pass-by runs across the robot's view, an approach runs toward it."""

    start: tuple[float, float]
    end: tuple[float, float]
    speed_mps: float = 1.2
    return_speed_mps: float | None = None
    dwell_s: float = 0.0

    def __post_init__(self) -> None:
        if self.speed_mps <= 0 or (self.return_speed_mps is not None and self.return_speed_mps <= 0):
            raise ValueError("speeds must be positive")
        if self.length_m <= 0:
            raise ValueError("start and end must differ")

    @property
    def length_m(self) -> float:
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    @property
    def period_s(self) -> float:
        back = self.return_speed_mps or self.speed_mps
        return self.length_m / self.speed_mps + self.length_m / back + 2 * self.dwell_s

    def at(self, t: float) -> PathState:
        a, b = np.asarray(self.start, float), np.asarray(self.end, float)
        d = self.length_m
        out_s, back_v = d / self.speed_mps, self.return_speed_mps or self.speed_mps
        back_s = d / back_v
        laps, tau = divmod(t, self.period_s)
        walked = laps * 2 * d
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        if tau < out_s:
            return PathState(a + (b - a) * (tau / out_s), heading, walked + tau * self.speed_mps, self.speed_mps)
        tau -= out_s
        walked += d
        if tau < self.dwell_s:
            return PathState(b.copy(), heading, walked, 0.0)
        tau -= self.dwell_s
        heading += math.pi
        if tau < back_s:
            return PathState(b + (a - b) * (tau / back_s), heading, walked + tau * back_v, back_v)
        return PathState(a.copy(), heading, walked + d, 0.0)


class FigureEight:
    """A figure-eight (lemniscate of Gerono) around `centre`: `length_m` along `axis_rad` (toward and away from the
    robot when the axis points at it), `width_m` across, one lap of both loops every `lap_s` seconds."""

    def __init__(self, centre: tuple[float, float], *, length_m: float = 2.4, width_m: float = 1.6,
                 axis_rad: float = 0.0, lap_s: float = 10.0) -> None:
        self.centre, self.length_m, self.width_m = np.asarray(centre, float), length_m, width_m
        self.axis_rad, self.lap_s = axis_rad, lap_s
        theta = np.linspace(0.0, 2 * math.pi, 2049)
        xy = self._curve(theta)
        steps = np.hypot(*np.diff(xy, axis=0).T)
        self._theta, self._walked = theta, np.concatenate([[0.0], np.cumsum(steps)])
        self.lap_length_m = float(self._walked[-1])

    def _curve(self, theta: np.ndarray) -> np.ndarray:
        u = 0.5 * self.length_m * np.sin(theta)
        v = 0.5 * self.width_m * np.sin(theta) * np.cos(theta) * 2.0
        c, s = math.cos(self.axis_rad), math.sin(self.axis_rad)
        return self.centre + np.stack([u * c - v * s, u * s + v * c], axis=-1)

    def at(self, t: float) -> PathState:
        laps, tau = divmod(t, self.lap_s)
        theta = 2 * math.pi * tau / self.lap_s
        xy = self._curve(np.array([theta, theta + 1e-4]))
        step = xy[1] - xy[0]
        dtheta_dt = 2 * math.pi / self.lap_s
        speed = float(np.hypot(*step)) / 1e-4 * dtheta_dt
        walked = laps * self.lap_length_m + float(np.interp(theta, self._theta, self._walked))
        return PathState(xy[0], math.atan2(step[1], step[0]), walked, speed)


class Route:
    """A walk through waypoints: from `start`, each leg `(to, speed_mps, wait_s)` walks straight to `to` at that
    speed and stands there `wait_s` (a leg to where the walker already is only waits). Before time 0 the walker
    stands at `start`; after the last leg, at its end, or follows `then` from that path's time 0 (which should begin
    where the route ends). Scenarios use it to bring a person in from outside the guarded zone."""

    def __init__(self, start: tuple[float, float], legs: Sequence[tuple[tuple[float, float], float, float]], *,
                 then: Path | None = None) -> None:
        self.start = np.asarray(start, float)
        self.then = then
        self._segments: list[tuple[float, float, np.ndarray, np.ndarray, float, float]] = []
        t, walked, here, heading = 0.0, 0.0, self.start, 0.0
        for target, speed, wait in legs:
            to = np.asarray(target, float)
            length = float(np.hypot(*(to - here)))
            if length > 0:
                if speed <= 0:
                    raise ValueError("a leg that walks needs a positive speed")
                heading = math.atan2(to[1] - here[1], to[0] - here[0])
                self._segments.append((t, t + length / speed, here, to, heading, walked))
                t, walked = t + length / speed, walked + length
            if wait > 0:
                self._segments.append((t, t + wait, to, to, heading, walked))
                t += wait
            here = to
        self.duration_s = t
        self._end = (here, heading, walked)

    def at(self, t: float) -> PathState:
        if t < 0 or not self._segments:
            heading = self._segments[0][4] if self._segments else 0.0
            return PathState(self.start.copy(), heading, 0.0, 0.0)
        for t_a, t_b, a, b, heading, walked in self._segments:
            if t < t_b:
                span = t_b - t_a
                f = (t - t_a) / span if span > 0 else 0.0
                length = float(np.hypot(*(b - a)))
                return PathState(a + (b - a) * f, heading, walked + f * length, length / span if length else 0.0)
        if self.then is not None:
            state = self.then.at(t - self.duration_s)
            return PathState(state.xy, state.heading_rad, self._end[2] + state.walked_m, state.speed_mps)
        here, heading, walked = self._end
        return PathState(here.copy(), heading, walked, 0.0)


@dataclass(frozen=True)
class Intrusions:
    """Into view and out of it again, over and over: walking to and fro between `near` and `nearer` for `in_s`,
    then gone to `away` (out of the radars' reach) for `out_s` - a person stepping out from behind cover and back.
    Each entry is an intrusion whose first frame a stop-latency measurement can start from."""

    away: tuple[float, float]
    near: tuple[float, float]
    nearer: tuple[float, float]
    in_s: float = 0.8
    out_s: float = 1.2
    speed_mps: float = 1.3

    def at(self, t: float) -> PathState:
        tau = t % (self.in_s + self.out_s)
        if tau >= self.in_s:
            return PathState(np.asarray(self.away, float), math.pi, 0.0, 0.0)
        return BackAndForth(self.near, self.nearer, speed_mps=self.speed_mps).at(tau)


