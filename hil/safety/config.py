"""The safety path's configuration: `default.toml` beside this module, overridden by a user's file.

The default file is the one place where every parameter has its value and the source of that value. A user's file
overrides any subset; an unknown key, a value of the wrong type or one outside its rule is an `InputError` naming
the file, the key and the rule (read through `hil.tomlfile`). The schema is the dataclasses below: each field
carries its rule, so the default file, user files and a decision log's recorded configuration are all read by the
same parser and nothing restates the rules.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from hil.realtime import ThreadPolicy
from hil.tomlfile import TomlTable, load_toml, parse_toml

DEFAULT_CONFIG = Path(str(resources.files("hil.safety") / "default.toml"))

Rule = tuple[Callable[[Any], bool], str]


def _rule(check: Callable[[Any], bool], text: str) -> dict[str, Rule]:
    return {"rule": (check, text)}


_POSITIVE = _rule(lambda v: v > 0, "greater than 0")
_NON_NEGATIVE = _rule(lambda v: v >= 0, "0 or more")
_FRACTION = _rule(lambda v: 0 < v <= 1, "in (0, 1]")


def _between(lo: float, hi: float) -> dict[str, Rule]:
    return _rule(lambda v: lo <= v <= hi, f"in {lo:g}..{hi:g}")


@dataclass(frozen=True)
class HumanConfig:
    approach_speed_mps: float = field(metadata=_between(0.1, 10.0))
    near_approach_speed_mps: float = field(metadata=_between(0.1, 10.0))
    near_distance_m: float = field(metadata=_NON_NEGATIVE)


@dataclass(frozen=True)
class DistanceConfig:
    intrusion_m: float = field(metadata=_NON_NEGATIVE)
    robot_uncertainty_m: float = field(metadata=_NON_NEGATIVE)
    sensor_cells: float = field(metadata=_between(0.0, 10.0))
    angle_cells: float = field(metadata=_between(0.0, 10.0))
    stop_category: int = field(metadata=_rule(lambda v: v in (0, 1, 2), "0, 1 or 2"))
    margin_m: float = field(metadata=_NON_NEGATIVE)
    hysteresis_m: float = field(metadata=_NON_NEGATIVE)


@dataclass(frozen=True)
class TrackingConfig:
    v_h_mode: str = field(metadata=_rule(lambda v: v in ("iso13855", "directed"), '"iso13855" or "directed"'))
    directed_floor_mps: float = field(metadata=_between(0.0, 10.0))
    velocity_sigmas: float = field(metadata=_between(0.0, 10.0))
    measurement_noise_m: float = field(metadata=_between(0.001, 5.0))
    acceleration_noise_m2ps3: float = field(metadata=_between(0.001, 100.0))
    gate_m: float = field(metadata=_between(0.01, 10.0))
    min_updates: int = field(metadata=_rule(lambda v: 1 <= v <= 1000, "in 1..1000"))
    forget_s: float = field(metadata=_between(0.0, 60.0))


@dataclass(frozen=True)
class SpeedConfig:
    detection_range_m: float = field(metadata=_POSITIVE)
    keep_slider_stop: bool = field(metadata=_rule(lambda v: isinstance(v, bool), "true or false"))


@dataclass(frozen=True)
class ReactionConfig:
    deadline_ms: float = field(metadata=_between(0.1, 1000.0))
    command_ms: float = field(metadata=_between(0.0, 1000.0))


@dataclass(frozen=True)
class RadarConfig:
    min_snr_db: float = field(metadata=_between(-50.0, 100.0))
    max_point_speed_mps: float = field(metadata=_POSITIVE)
    max_range_m: float = field(metadata=_POSITIVE)
    lost_after_periods: float = field(metadata=_rule(lambda v: 1 < v <= 100, "in (1, 100] frame periods"))
    reject_burst_count: int = field(metadata=_rule(lambda v: v >= 1, "1 or more"))
    reject_burst_window_s: float = field(metadata=_POSITIVE)
    azimuth_resolution_deg: float = field(metadata=_rule(lambda v: 0 < v <= 180, "in (0, 180] degrees"))
    elevation_resolution_deg: float = field(metadata=_rule(lambda v: 0 < v <= 180, "in (0, 180] degrees"))
    coverage_range_m: float = field(metadata=_POSITIVE)
    near_field_m: float = field(metadata=_between(0.0, 0.85))


@dataclass(frozen=True)
class PersonConfig:
    cluster_radius_m: float = field(metadata=_between(0.01, 2.0))
    min_points: int = field(metadata=_rule(lambda v: 1 <= v <= 1000, "in 1..1000"))
    self_margin_m: float = field(metadata=_between(0.0, 0.5))
    vanish_hold_s: float = field(metadata=_between(0.0, 60.0))


@dataclass(frozen=True)
class RobotConfig:
    max_speed_mps: float = field(metadata=_between(0.01, 10.0))
    state_max_age_s: float = field(metadata=_between(0.001, 10.0))
    watchdog_hz: float = field(metadata=_between(1.0, 500.0))


@dataclass(frozen=True)
class ArmConfig:
    base_radius_m: float = field(metadata=_between(0.0, 1.0))
    upper_arm_radius_m: float = field(metadata=_between(0.0, 1.0))
    forearm_radius_m: float = field(metadata=_between(0.0, 1.0))
    wrist_radius_m: float = field(metadata=_between(0.0, 1.0))


@dataclass(frozen=True)
class ToolConfig:
    length_m: float = field(metadata=_between(0.0, 2.0))
    radius_m: float = field(metadata=_between(0.0, 1.0))


@dataclass(frozen=True)
class ModesConfig:
    min_speed_fraction: float = field(metadata=_FRACTION)
    degraded_speed_fraction: float = field(metadata=_FRACTION)
    fraction_step: float = field(metadata=_rule(lambda v: 0.001 <= v <= 0.5, "in 0.001..0.5"))
    raise_hold_s: float = field(metadata=_NON_NEGATIVE)
    clear_hold_s: float = field(metadata=_NON_NEGATIVE)
    unlock_delay_s: float = field(metadata=_NON_NEGATIVE)


STOP_CHANNELS = ("rtde", "can", "both")


@dataclass(frozen=True)
class StopConfig:
    channel: str = field(metadata=_rule(lambda v: v in STOP_CHANNELS, "rtde, can or both"))
    reduced_mode_tcp_mps: float = field(metadata=_between(0.01, 10.0))

    @property
    def rtde(self) -> bool:
        """Stops go out as RTDE's protective stop (unlocked through the Dashboard after UR's delay)."""
        return self.channel in ("rtde", "both")

    @property
    def can(self) -> bool:
        """Stops (and Reduced Mode) go out as the demanded state of the CAN safety channel."""
        return self.channel in ("can", "both")


def _is_policy(text: str) -> bool:
    try:
        ThreadPolicy.parse(text)
    except ValueError:
        return False
    return True


_POLICY = _rule(_is_policy, "normal, fifo:N (1-99) or nice:N (-20..19)")


@dataclass(frozen=True)
class RealtimeConfig:
    path: str = field(metadata=_POLICY)
    path_process: str = field(metadata=_POLICY)
    link: str = field(metadata=_POLICY)
    emulators: str = field(metadata=_POLICY)
    lock_memory: bool = field(metadata=_rule(lambda v: isinstance(v, bool), "true or false"))

    def policy(self, role: str) -> ThreadPolicy:
        """The `hil.realtime.ThreadPolicy` of `role` ("path", "path_process", "link" or "emulators")."""
        return ThreadPolicy.parse(getattr(self, role), self.lock_memory and role == "path")


@dataclass(frozen=True)
class SafetyConfig:
    """Every parameter of the safety path; the sections mirror `default.toml`."""

    human: HumanConfig
    distance: DistanceConfig
    tracking: TrackingConfig
    speed: SpeedConfig
    reaction: ReactionConfig
    radar: RadarConfig
    person: PersonConfig
    robot: RobotConfig
    arm: ArmConfig
    tool: ToolConfig
    modes: ModesConfig
    stop: StopConfig
    realtime: RealtimeConfig
    source: str = field(default="", compare=False)    # the file(s) it was read from, for messages and logs

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The parameters as nested plain data (TOML-shaped), e.g. for a decision log's header."""
        return {f.name: dataclasses.asdict(getattr(self, f.name)) for f in _sections()}


def _sections() -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(SafetyConfig) if f.name != "source"]


def load_safety_config(path: str | Path | None = None) -> SafetyConfig:
    """The shipped defaults, overridden by the file at `path` when one is given."""
    defaults = parse_safety_config(load_toml(DEFAULT_CONFIG), None)
    if path is None:
        return defaults
    return parse_safety_config(load_toml(path), defaults)


def safety_config_from_text(text: str, source: str = "<safety config>",
                            defaults: SafetyConfig | None = None) -> SafetyConfig:
    """Parse TOML text over `defaults` (the shipped defaults when None)."""
    base = defaults if defaults is not None else load_safety_config()
    return parse_safety_config(parse_toml(text, source), base)


def safety_config_from_dict(data: dict[str, Any], source: str = "<recorded config>") -> SafetyConfig:
    """Rebuild a configuration from `SafetyConfig.as_dict()` output (a decision log's header), validated."""
    return parse_safety_config(TomlTable(data, source, ""), load_safety_config())


def parse_safety_config(top: TomlTable, defaults: SafetyConfig | None) -> SafetyConfig:
    """Read every section of `top`; with `defaults`, keys (and whole sections) may be left out."""
    sections: dict[str, Any] = {}
    for section in _sections():
        table = top.table(section.name, required=defaults is None)
        base = getattr(defaults, section.name) if defaults is not None else None
        values = {}
        cls = _resolve(section.type)
        for f in dataclasses.fields(cls):
            check, text = f.metadata["rule"]
            kind = _kind(f.type)
            default = getattr(base, f.name) if base is not None else _NO_DEFAULT
            if default is _NO_DEFAULT:
                values[f.name] = table.get(f.name, kind, check=check, rule=text)
            else:
                values[f.name] = table.get(f.name, kind, default, check=check, rule=text)
        table.finish()
        sections[section.name] = cls(**values)
    top.finish()
    source = top.source if defaults is None or not defaults.source else f"{top.source} (over {defaults.source})"
    config = SafetyConfig(**sections, source=source)
    _check_relations(config, top)
    return config


_NO_DEFAULT: Any = object()


def _resolve(annotation: Any) -> type:
    """Dataclass field types are strings under `from __future__ import annotations`."""
    return annotation if isinstance(annotation, type) else globals()[annotation]


def _kind(annotation: Any) -> type:
    name = annotation if isinstance(annotation, str) else annotation.__name__
    return {"float": float, "int": int, "bool": bool, "str": str}[name]


def _check_relations(config: SafetyConfig, top: TomlTable) -> None:
    """Rules between keys: checked after both are read, reported at the key that breaks them."""
    if config.human.near_approach_speed_mps < config.human.approach_speed_mps:
        raise top.table("human", required=False).error(
            "near_approach_speed_mps",
            f"must be at least human.approach_speed_mps ({config.human.approach_speed_mps:g}): "
            "ISO 13855's hand speed near the hazard is the higher one")
    if config.modes.degraded_speed_fraction < config.modes.min_speed_fraction:
        raise top.table("modes", required=False).error(
            "degraded_speed_fraction",
            f"must be at least modes.min_speed_fraction ({config.modes.min_speed_fraction:g})")
    if config.modes.fraction_step > config.modes.min_speed_fraction:
        raise top.table("modes", required=False).error(
            "fraction_step", f"must be at most modes.min_speed_fraction ({config.modes.min_speed_fraction:g})")
