"""The safety path's configuration: `default.toml` beside this module, overridden by a user's file.

The default file is the one place where every parameter has its value and the source of that value. A user's file
overrides any subset; an unknown key, a value of the wrong type or one outside its rule is an `InputError` naming
the file, the key and the rule (read through `hil.tomlfile`). The schema is the dataclasses below: each field
carries its rule, so the default file, user files and a decision log's recorded configuration are all read by the
same parser and nothing restates the rules.

Every value remembers where it came from (`SafetyConfig.sources`, "section.key" -> source). A command resolves its
configuration with `resolve_safety_config`, in this order, each over the one before: the shipped default, the
command's own default (`hil demo` stops on both channels), the user's file (or the one `HIL_SCENARIO_SAFETY`
names), the environment (`HIL_STOP_CHANNEL`), the command's options. So a key a user's file sets is never replaced
by a default, and `hil safety config` can say of each value which of these gave it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from hil.realtime import ThreadPolicy
from hil.tomlfile import TomlTable, load_toml, parse_toml

DEFAULT_CONFIG = Path(str(resources.files("hil.safety") / "default.toml"))
#: The environment: a safety file over the shipped defaults, and the stop channel (`make test-channels` sets it).
SAFETY_FILE_ENV = "HIL_SCENARIO_SAFETY"
STOP_CHANNEL_ENV = "HIL_STOP_CHANNEL"
DEFAULT_SOURCE = "default"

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
    doppler: bool = field(metadata=_rule(lambda v: isinstance(v, bool), "true or false"))
    doppler_noise_mps: float = field(metadata=_between(0.001, 5.0))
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
    confirm: bool = field(metadata=_rule(lambda v: isinstance(v, bool), "true or false"))


@dataclass(frozen=True)
class RestartConfig:
    interlock: bool = field(metadata=_rule(lambda v: isinstance(v, bool), "true or false"))
    latch_range_m: float = field(metadata=_between(0.0, 20.0))
    claim_radius_m: float = field(metadata=_between(0.05, 3.0))
    reset: bool = field(metadata=_rule(lambda v: isinstance(v, bool), "true or false"))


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


@dataclass(frozen=True)
class BaselineConfig:
    scanner_response_ms: float = field(metadata=_between(1.0, 1000.0))
    scan_plane_mm: float = field(metadata=_between(0.0, 1000.0))
    tolerance_m: float = field(metadata=_between(0.0, 1.0))
    reduced_speed_mps: float = field(metadata=_between(0.01, 10.0))

    @property
    def reach_m(self) -> float:
        """ISO 13855's C for a detection zone parallel to the approach: 1200 - 0.4 H mm, at least 850 mm."""
        return max(1.2 - 0.4 * self.scan_plane_mm / 1000.0, 0.85)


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
    restart: RestartConfig
    robot: RobotConfig
    arm: ArmConfig
    tool: ToolConfig
    modes: ModesConfig
    stop: StopConfig
    realtime: RealtimeConfig
    baseline: BaselineConfig
    source: str = field(default="", compare=False)    # the file(s) it was read from, for messages and logs
    # "section.key" -> where its value came from: "default", "default of hil demo", "file cell.toml",
    # "environment HIL_STOP_CHANNEL", "option --stop-channel"
    sources: Mapping[str, str] = field(default_factory=dict, compare=False)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The parameters as nested plain data (TOML-shaped), e.g. for a decision log's header."""
        return {f.name: dataclasses.asdict(getattr(self, f.name)) for f in _sections()}


def _sections() -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(SafetyConfig) if f.name not in ("source", "sources")]


def resolve_safety_config(path: str | Path | None = None, *, command: str = "",
                          command_defaults: Mapping[str, Any] | None = None,
                          options: Mapping[str, tuple[str, Any]] | None = None,
                          environ: Mapping[str, str] | None = None) -> SafetyConfig:
    """A command's configuration, each layer over the one before: the shipped defaults; `command_defaults`
    ("section.key" -> value: the command's own defaults); the file at `path`, else the one `HIL_SCENARIO_SAFETY`
    names; `HIL_STOP_CHANNEL`; `options` ("section.key" -> (option, value); a None value: the option was not
    given). Every value is held to its rule, and a bad one is an `InputError` naming where it came from."""
    env = os.environ if environ is None else environ
    config = load_safety_config()
    if command_defaults:
        config = override(config, command_defaults, f"default of {command}" if command else DEFAULT_SOURCE)
    if path is None and env.get(SAFETY_FILE_ENV):
        config = _over_file(config, env[SAFETY_FILE_ENV], f"environment {SAFETY_FILE_ENV}")
    elif path is not None:
        config = _over_file(config, path, "file")
    if env.get(STOP_CHANNEL_ENV):
        config = override(config, {"stop.channel": env[STOP_CHANNEL_ENV]}, f"environment {STOP_CHANNEL_ENV}")
    for key, (option, value) in (options or {}).items():
        if value is not None:
            config = override(config, {key: value}, f"option {option}")
    return config


def _over_file(config: SafetyConfig, path: str | Path, how: str) -> SafetyConfig:
    parsed = parse_safety_config(load_toml(path), config)
    label = f"{how} {path}" if how == "file" else f"{how} ({path})"
    return dataclasses.replace(parsed, sources={k: label if v == str(path) else v for k, v in parsed.sources.items()})


def override(config: SafetyConfig, values: Mapping[str, Any], source: str) -> SafetyConfig:
    """`config` with `values` ("section.key" -> value) held to their rules and recorded as coming from `source`;
    its `source` (the files read) stays as it was."""
    nested: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        section, _, name = key.partition(".")
        nested.setdefault(section, {})[name] = value
    parsed = parse_safety_config(TomlTable(nested, source, ""), config)
    return dataclasses.replace(parsed, source=config.source)


def load_safety_config(path: str | Path | None = None) -> SafetyConfig:
    """The shipped defaults, overridden by the file at `path` when one is given."""
    defaults = parse_safety_config(load_toml(DEFAULT_CONFIG), None)
    defaults = dataclasses.replace(defaults, sources=dict.fromkeys(defaults.sources, DEFAULT_SOURCE))
    if path is None:
        return defaults
    return _over_file(defaults, path, "file")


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
    sources: dict[str, str] = {}
    for section in _sections():
        table = top.table(section.name, required=defaults is None)
        base = getattr(defaults, section.name) if defaults is not None else None
        values = {}
        cls = _resolve(section.type)
        for f in dataclasses.fields(cls):
            check, text = f.metadata["rule"]
            kind = _kind(f.type)
            default = getattr(base, f.name) if base is not None else _NO_DEFAULT
            key = f"{section.name}.{f.name}"
            sources[key] = (top.source if defaults is None or table.has(f.name)
                            else defaults.sources.get(key, DEFAULT_SOURCE))
            if default is _NO_DEFAULT:
                values[f.name] = table.get(f.name, kind, check=check, rule=text)
            else:
                values[f.name] = table.get(f.name, kind, default, check=check, rule=text)
        table.finish()
        sections[section.name] = cls(**values)
    top.finish()
    source = top.source if defaults is None or not defaults.source else f"{top.source} (over {defaults.source})"
    config = SafetyConfig(**sections, source=source, sources=sources)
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
