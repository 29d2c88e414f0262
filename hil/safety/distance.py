"""The ISO/TS 15066 protective separation distance, with every term kept for the decision log.

    S_p = v_h (T_r + T_s) + v_r T_r + B + C + Z_d + Z_r            (constant-speed form, ISO/TS 15066 5.5.4.2.3)

v_h: the person's approach speed, never below ISO 13855's 1.6 m/s, or 2.0 m/s within 0.5 m (safety config
`[human]`). T_r: the path's reaction time, bounded by construction (`reaction_time`): the longest a radar's sector
goes unsampled before the radar counts as lost, the frame's time on the wire, the command, and the longer of the
path's decision deadline and the controller's watchdog period. T_s, B: the arm's stopping time and distance at its
speed v_r, from the UR10 stopping data (`hil.robot.stopping`) for the configured stop category. C, Z_r: from the
safety config. Z_d: half a range cell and `angle_cells` of the angle resolution across, at the point's range
(`position_uncertainty_m`).

`DistanceModel` also answers the supervisor's question "what is the fastest speed fraction this separation allows":
it evaluates S_p on the slider grid at once (stopping data precomputed per grid speed), plus the distance both can
close before the next frame. Pure arithmetic: no state, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hil.radar.derived import wire_time_ms
from hil.radar.frames import HEADER_BYTES, TLV_HEADER_BYTES, Frame, padding_bytes
from hil.robot.stopping import stopping_distance_m, stopping_time_s
from hil.safety.config import SafetyConfig

if TYPE_CHECKING:
    from hil.board import Board


@dataclass(frozen=True)
class RadarFigures:
    """What the safety path needs to know about one slot's radar configuration."""

    frame_period_s: float
    range_resolution_m: float
    azimuth_resolution_rad: float
    elevation_resolution_rad: float

    def as_dict(self) -> dict[str, float]:
        return {"frame_period_s": self.frame_period_s, "range_resolution_m": self.range_resolution_m,
                "azimuth_resolution_rad": self.azimuth_resolution_rad,
                "elevation_resolution_rad": self.elevation_resolution_rad}


def radar_figures_from_derived(derived: Mapping[str, object], config: SafetyConfig) -> RadarFigures:
    """Figures from a cfg's derived parameters (`hil.radar.check`); angle resolutions fall back to the safety
    config's when the derived set has none."""
    def number(*keys: str) -> float | None:
        for key in keys:
            value = derived.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
                return float(value)
        return None

    period_ms = number("frame_period_ms")
    resolution = number("range_resolution_m")
    if period_ms is None or resolution is None:
        raise ValueError("the cfg's derived figures lack frame_period_ms or range_resolution_m")
    az_deg = number("azimuth_resolution_deg") or config.radar.azimuth_resolution_deg
    el_deg = number("elevation_resolution_deg") or config.radar.elevation_resolution_deg
    return RadarFigures(period_ms / 1000.0, resolution, math.radians(az_deg), math.radians(el_deg))


def radar_figures_for_cfg(path: str | Path, config: SafetyConfig) -> RadarFigures:
    """Validate a slot's cfg with the firmware model and take its figures; a refused cfg is an error, not a guess."""
    from hil.errors import ConfigurationError
    from hil.radar.check import check_file

    result = check_file(path)
    if not result.accepted:
        first = result.errors[0].message if result.errors else "refused"
        raise ConfigurationError(f"the firmware refuses this cfg: {first}", where=str(path))
    return radar_figures_from_derived(result.derived, config)


def radar_figures(board: Board, config: SafetyConfig) -> dict[int, RadarFigures]:
    """Every slot's figures from the cfg the board file gives it (each distinct cfg is checked once)."""
    by_cfg: dict[Path, RadarFigures] = {}
    for slot in board.slots:
        if slot.cfg not in by_cfg:
            by_cfg[slot.cfg] = radar_figures_for_cfg(slot.cfg, config)
    return {slot.index: by_cfg[slot.cfg] for slot in board.slots}


def frame_wire_bytes(frame: Frame) -> int:
    """Bytes the frame took on the data port: header, TLV headers and payloads of what it carried, padding."""
    arrays = (frame.points, frame.side_info, frame.range_profile, frame.noise_profile, frame.azimuth_heatmap,
              frame.range_doppler_heatmap, frame.stats, frame.temperature)
    present = [a for a in arrays if a is not None]
    used = HEADER_BYTES + sum(TLV_HEADER_BYTES + a.nbytes for a in present)
    return used + padding_bytes(used)


def frame_wire_time_s(frame: Frame, baud: int) -> float:
    """The time the frame took on a data port at `baud` (8N1)."""
    return wire_time_ms(frame_wire_bytes(frame), baud) / 1000.0


@dataclass(frozen=True)
class ReactionTime:
    """T_r, term by term (s). Each term is a bound the path enforces, so T_r holds when the host is slow too:

    - `sampling_s`: a radar's sector goes at most this long without a fresh frame before the radar is lost and the
      lost-radar rules act (`lost_after_periods` x the frame period);
    - `wire_s`: the frame's bytes at the data baud;
    - `deadline_s`: a live path decides within this of a frame's last byte, or the decision is an overrun and stops
      the arm;
    - `watchdog_s`: a path that stops deciding is stopped by the controller's watchdog this long after its last
      kick (kicks are only sent while every live radar is within `sampling_s`);
    - `command_s`: from the link to the controller acting.
    """

    sampling_s: float
    wire_s: float
    deadline_s: float
    watchdog_s: float
    command_s: float

    @property
    def total_s(self) -> float:
        return self.sampling_s + self.wire_s + self.command_s + max(self.deadline_s, self.watchdog_s)

    def as_dict(self) -> dict[str, float]:
        return {"sampling_s": self.sampling_s, "wire_s": self.wire_s, "deadline_s": self.deadline_s,
                "watchdog_s": self.watchdog_s, "command_s": self.command_s, "total_s": self.total_s}


def reaction_time(config: SafetyConfig, frame_period_s: float, wire_s: float) -> ReactionTime:
    """T_r for radars of `frame_period_s` whose frames take `wire_s` on the wire, under `config`'s bounds."""
    return ReactionTime(sampling_s=config.radar.lost_after_periods * frame_period_s, wire_s=wire_s,
                        deadline_s=config.reaction.deadline_ms / 1000.0, watchdog_s=1.0 / config.robot.watchdog_hz,
                        command_s=config.reaction.command_ms / 1000.0)


@dataclass(frozen=True)
class ProtectiveDistance:
    """S_p and its terms."""

    v_h_mps: float
    v_r_mps: float
    t_r_s: float
    t_s_s: float
    b_m: float
    c_m: float
    z_d_m: float
    z_r_m: float

    @property
    def s_h_m(self) -> float:
        return self.v_h_mps * (self.t_r_s + self.t_s_s)

    @property
    def s_r_m(self) -> float:
        return self.v_r_mps * self.t_r_s

    @property
    def total_m(self) -> float:
        return self.s_h_m + self.s_r_m + self.b_m + self.c_m + self.z_d_m + self.z_r_m

    def as_dict(self) -> dict[str, float]:
        out = {k: round(v, 5) for k, v in self.__dict__.items()}
        out.update(s_h_m=round(self.s_h_m, 5), s_r_m=round(self.s_r_m, 5), s_p_m=round(self.total_m, 5))
        return out


def human_speed_mps(measured_mps: float, separation_m: float, config: SafetyConfig, *,
                    tracked: bool = True) -> float:
    """v_h: the measured approach speed, never below ISO 13855's walking (or, near the arm, hand) speed; in the
    directed mode (`[tracking] v_h_mode`) a `tracked` person away from the arm has the directed floor instead."""
    h = config.human
    if separation_m <= h.near_distance_m:
        floor = h.near_approach_speed_mps
    elif config.tracking.v_h_mode == "directed" and tracked:
        floor = config.tracking.directed_floor_mps
    else:
        floor = h.approach_speed_mps
    return max(measured_mps, floor)


def position_uncertainty_m(range_m: float, figures: RadarFigures, cells: float,
                           angle_cells: float | None = None) -> float:
    """Z_d: `cells` range-resolution cells and `angle_cells` (default `cells`) cross-range cells at `range_m`,
    combined."""
    angle = cells if angle_cells is None else angle_cells
    cross_az = angle * range_m * figures.azimuth_resolution_rad
    cross_el = angle * range_m * figures.elevation_resolution_rad
    return math.sqrt((cells * figures.range_resolution_m) ** 2 + cross_az ** 2 + cross_el ** 2)


class DistanceModel:
    """S_p for a configuration and an arm speed limit, at one speed or over the slider grid."""

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.max_speed_mps = config.robot.max_speed_mps
        m = config.modes
        steps = np.arange(m.min_speed_fraction, 1.0 + 1e-9, m.fraction_step)
        self.fractions = np.unique(np.round(np.append(steps, 1.0), 6))
        speeds = self.fractions * self.max_speed_mps
        self._grid_speed = speeds
        self._grid_t_s = np.array([self._t_s(v) for v in speeds])
        self._grid_b = np.array([self._b(v) for v in speeds])

    def _t_s(self, speed: float) -> float:
        return stopping_time_s(speed, category=self.config.distance.stop_category)

    def _b(self, speed: float) -> float:
        return stopping_distance_m(speed, category=self.config.distance.stop_category,
                                   speed_limit_mps=self.max_speed_mps)

    def at_speed(self, *, approach_mps: float, separation_m: float, robot_speed_mps: float, t_r_s: float,
                 z_d_m: float, tracked: bool = True) -> ProtectiveDistance:
        """S_p with the arm at `robot_speed_mps` now (`tracked`: see `human_speed_mps`)."""
        d = self.config.distance
        return ProtectiveDistance(
            v_h_mps=human_speed_mps(approach_mps, separation_m, self.config, tracked=tracked),
            v_r_mps=robot_speed_mps,
            t_r_s=t_r_s, t_s_s=self._t_s(robot_speed_mps), b_m=self._b(robot_speed_mps),
            c_m=d.intrusion_m, z_d_m=z_d_m, z_r_m=d.robot_uncertainty_m)

    def over_grid(self, *, approach_mps: float, separation_m: float, t_r_s: float, z_d_m: float) -> np.ndarray:
        """S_p (m) at each speed of the slider grid (`fractions` x the arm's speed limit)."""
        d = self.config.distance
        v_h = human_speed_mps(approach_mps, separation_m, self.config)
        return (v_h * (t_r_s + self._grid_t_s) + self._grid_speed * t_r_s + self._grid_b
                + d.intrusion_m + z_d_m + d.robot_uncertainty_m)

    def allowed_fraction(self, *, approach_mps: float, separation_m: float, t_r_s: float, z_d_m: float,
                         lookahead_s: float, extra_m: float) -> float:
        """The fastest grid fraction whose S_p, plus what person and arm close within `lookahead_s`, plus
        `extra_m`, the separation still exceeds; 0.0 when not even the slowest one does."""
        s_p = self.over_grid(approach_mps=approach_mps, separation_m=separation_m, t_r_s=t_r_s, z_d_m=z_d_m)
        v_h = human_speed_mps(approach_mps, separation_m, self.config)
        needed = s_p + (v_h + self._grid_speed) * lookahead_s + extra_m
        ok = separation_m >= needed
        allowed = len(ok) if ok.all() else int(np.argmin(ok))     # the slowest speeds that all pass
        return float(self.fractions[allowed - 1]) if allowed else 0.0
