"""`hil cfg check`: the firmware's verdict on a radar `.cfg`, with the causing line of every problem.

The file runs, line by line, through the same `FirmwareModel` the emulator answers with, from a freshly booted
module: so the verdict is the firmware's own (every command and argument count, the state machine, the
`sensorStart` rules), plus the validator's stricter reading of arguments. On top come application checks:
`--require FIELD>=X` / `FIELD<=X` on any derived value, and named profiles such as `ssm`, the ring's needs for
speed-and-separation monitoring. A file is accepted when nothing is an error.

Output is a table per file for people and, with `--json`, exactly
`{"files": [{"path", "firmware", "accepted", "errors", "warnings", "derived"}]}`.
"""

from __future__ import annotations

import copy
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hil.errors import InputError
from hil.radar.config import RadarConfig, Subframe
from hil.radar.derived import Derived, frame_bytes, wire_time_ms
from hil.radar.firmware import FirmwareModel
from hil.radar.grammar import Firmware, tokenize
from hil.radar.records import Record
from hil.radar.rules import Finding
from hil.textfile import read_text

__all__ = ["Finding", "CheckResult", "check_text", "check_file", "Requirement", "parse_requirement", "PROFILES",
           "render_table", "render_json"]

_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_BOM = "\ufeff"


@dataclass
class CheckResult:
    path: str
    firmware: Firmware
    accepted: bool
    errors: list[Finding]
    warnings: list[Finding]
    derived: dict[str, float | int | None]   # every field of `Derived`; the report shows REPORT_FIELDS
    config: RadarConfig | None          # what the sensor would run, when the file gets that far
    profile: str | None = None
    requires: tuple[str, ...] = ()

    def to_json(self) -> dict:
        return {
            "path": self.path,
            "firmware": self.firmware.value,
            "accepted": self.accepted,
            "errors": [_finding_json(f) for f in self.errors],
            "warnings": [_finding_json(f) for f in self.warnings],
            "derived": {name: _json_number(self.derived.get(name)) for name in Derived.REPORT_FIELDS},
        }


def _json_number(value: float | int | None) -> float | int | None:
    """JSON has no NaN or infinity: a value the configuration makes meaningless is reported as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _finding_json(f: Finding) -> dict:
    return {"line": f.line, "command": f.command, "message": f.message}


# --- requirements -------------------------------------------------------------------------------------------------

_REQUIRE = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(>=|<=)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*")
_FRAME_FIELDS = {"frame_period_ms", "active_frame_time_ms", "duty_cycle"}
_NUMERIC_FIELDS = tuple(name for name in Derived.field_names())
# The command whose values decide each derived field: where an unmet requirement points.
_FIELD_SOURCE = {
    "range_resolution_m": "profile", "max_range_m": "profile", "range_bins": "profile", "range_bin_m": "profile",
    "sampled_bandwidth_mhz": "profile", "centre_frequency_ghz": "profile", "wavelength_m": "profile",
    "max_velocity_mps": "profile", "chirp_loop_time_us": "profile", "num_rx": "channel",
    "azimuth_antennas": "channel", "virtual_antennas": "channel", "azimuth_resolution_deg": "channel",
    "elevation_resolution_deg": "channel", "heatmap_bytes": "gui", "max_frame_bytes": "gui",
    "max_wire_time_ms": "gui",
}


@dataclass(frozen=True)
class Requirement:
    """An application requirement on a derived value: `field op bound`."""

    field: str
    op: str
    bound: float

    def holds(self, value: float) -> bool:
        return value >= self.bound if self.op == ">=" else value <= self.bound

    def __str__(self) -> str:
        return f"{self.field}{self.op}{self.bound:g}"


def parse_requirement(text: str) -> Requirement:
    """`"max_velocity_mps>=2.0"` -> Requirement; InputError names the expression and the known fields."""
    m = _REQUIRE.fullmatch(text)
    if not m:
        raise InputError(f"--require {text!r}: expected FIELD>=NUMBER or FIELD<=NUMBER, e.g. max_velocity_mps>=2.0")
    name, op, bound = m.groups()
    if name not in _NUMERIC_FIELDS:
        raise InputError(f"--require {text!r}: no derived field {name!r}; known: {', '.join(_NUMERIC_FIELDS)}")
    return Requirement(name, op, float(bound))


def _source_record(config: RadarConfig, sub: Subframe | None, name: str) -> tuple[Record | None, str]:
    kind = _FIELD_SOURCE.get(name, "frame")
    if kind == "profile" and sub is not None and sub.profile is not None:
        return sub.profile, "profileCfg"
    if kind == "channel" and config.channel is not None:
        return config.channel, "channelCfg"
    if kind == "gui" and sub is not None and sub.gui is not None:
        return sub.gui, "guiMonitor"
    if config.advanced:
        if sub is not None and sub.index < len(config.subframe_cfgs) and config.subframe_cfgs[sub.index]:
            return config.subframe_cfgs[sub.index], "subFrameCfg"
        return config.adv_frame, "advFrameCfg"
    return config.frame, "frameCfg"


def _requirement_findings(config: RadarConfig | None, req: Requirement, why: str = "") -> list[Finding]:
    suffix = f" ({why})" if why else ""
    if config is None or not config.subframes:
        return [Finding(None, None, f"requires {req}{suffix}, but the file is too incomplete to derive {req.field}")]
    targets: list[tuple[Subframe | None, Derived]]
    if req.field in _FRAME_FIELDS:
        targets = [(None, config.derived)]
    else:
        targets = [(s, s.derived) for s in config.subframes]
    out = []
    for sub, derived in targets:
        value = getattr(derived, req.field)
        label = f" in subframe {sub.index}" if sub is not None and config.advanced else ""
        record, command = _source_record(config, sub, req.field)
        line = record.line if record is not None else None
        if value is None:
            out.append(Finding(line, command, f"requires {req}{suffix}, but {req.field} cannot be derived{label}"))
        elif not req.holds(value):
            out.append(Finding(line, command, f"requires {req}{suffix}; the configuration gives {value:.4g}{label}"))
    return out


# --- profiles: bundles of application needs ------------------------------------------------------------------------

ISO13855_APPROACH_MPS = 2.0   # K, the walking approach speed of ISO 13855
SSM_MAX_RANGE_M = 4.0         # the separation the ring must watch: beyond twice the UR10's 1.3 m reach, with margin
SSM_NEAR_RANGE_M = 0.3        # a person at the arm must still be inside the CFAR range window
SSM_RANGE_RESOLUTION_M = 0.10  # keeps the measurement term of the protective distance below the 0.2 m body offset
SSM_MAX_FRAME_PERIOD_MS = 100.0  # one period enters the reaction time T_r: at most 0.2 m of approach at 2 m/s
SSM_POINT_BUDGET = 140        # points per frame a walking person gives the reference rig (up to ~140)
SSM_WIRE_FRACTION = 0.5       # a frame of the budget must leave the data port within half a period
SSM_AZIMUTH_HALF_FOV_DEG = 60  # six modules 60 degrees apart: each must see +-60 so neighbours cover a failed one


def _ssm_findings(config: RadarConfig | None) -> list[Finding]:
    """The ring's needs for speed-and-separation monitoring (ISO/TS 15066) with six modules 60 degrees apart."""
    why = "--profile ssm"
    out = [
        *_requirement_findings(config, Requirement("max_velocity_mps", ">=", ISO13855_APPROACH_MPS),
                               "ssm: the ISO 13855 approach speed must not alias"),
        *_requirement_findings(config, Requirement("max_range_m", ">=", SSM_MAX_RANGE_M),
                               "ssm: the ring must see a person 4 m out"),
        *_requirement_findings(config, Requirement("range_resolution_m", "<=", SSM_RANGE_RESOLUTION_M),
                               "ssm: separation margin"),
        *_requirement_findings(config, Requirement("frame_period_ms", "<=", SSM_MAX_FRAME_PERIOD_MS),
                               "ssm: a frame period enters the reaction time"),
    ]
    if config is None:
        return out
    if config.frame is not None and not config.advanced:
        f = config.frame
        if f.num_frames != 0:
            out.append(Finding(f.line, "frameCfg", f"numFrames {f.num_frames}: the ring must stream until stopped "
                                                   f"(0) ({why})"))
        if f.trigger_select != 1:
            out.append(Finding(f.line, "frameCfg", f"triggerSelect {f.trigger_select}: the ring has no SYNC_IN "
                                                   f"wiring, frames must be software-triggered (1) ({why})"))
    if config.adv_frame is not None and config.advanced and config.adv_frame.num_frames != 0:
        a = config.adv_frame
        out.append(Finding(a.line, "advFrameCfg", f"numFrames {a.num_frames}: the ring must stream until stopped ({why})"))
    period = config.frame_period_ms
    for sub in config.subframes:
        label = f"subframe {sub.index}: " if config.advanced else ""
        gui = sub.gui
        if gui is not None and gui.detected_objects not in (1, 2):
            out.append(Finding(gui.line, "guiMonitor", f"{label}detectedObjects {gui.detected_objects}: the safety "
                                                       f"path needs the point cloud ({why})"))
        d = sub.derived
        size = frame_bytes(gui, SSM_POINT_BUDGET, d.range_bins, d.doppler_bins, d.azimuth_antennas)
        if gui is not None and size is not None and period:
            wire = wire_time_ms(size, config.data_baud)
            if wire > SSM_WIRE_FRACTION * period:
                out.append(Finding(gui.line, "guiMonitor",
                                   f"{label}a frame of {SSM_POINT_BUDGET} points with these TLVs is {size} B, "
                                   f"{wire:.1f} ms on the wire at {config.data_baud} baud: more than half the "
                                   f"{period:g} ms frame period (send only points and side info, lengthen the "
                                   f"period or raise the baud with configDataPort) ({why})"))
        rng = sub.settings.fov_range
        if rng is not None and (rng.min > SSM_NEAR_RANGE_M or rng.max < SSM_MAX_RANGE_M):
            out.append(Finding(rng.line, "cfarFovCfg",
                               f"{label}range window {rng.min:g}..{rng.max:g} m must cover {SSM_NEAR_RANGE_M:g}.."
                               f"{SSM_MAX_RANGE_M:g} m ({why})"))
        dop = sub.settings.fov_doppler
        if dop is not None and (dop.min > -ISO13855_APPROACH_MPS or dop.max < ISO13855_APPROACH_MPS):
            out.append(Finding(dop.line, "cfarFovCfg",
                               f"{label}Doppler window {dop.min:g}..{dop.max:g} m/s must pass +-{ISO13855_APPROACH_MPS:g}"
                               f" m/s ({why})"))
        aoa = sub.settings.aoa_fov
        if aoa is not None and (aoa.min_azimuth_deg > -SSM_AZIMUTH_HALF_FOV_DEG
                                or aoa.max_azimuth_deg < SSM_AZIMUTH_HALF_FOV_DEG):
            out.append(Finding(aoa.line, "aoaFovCfg",
                               f"{label}azimuth window {aoa.min_azimuth_deg}..{aoa.max_azimuth_deg} deg must cover "
                               f"+-{SSM_AZIMUTH_HALF_FOV_DEG} deg so neighbouring modules cover a failed one ({why})"))
    return out


#: Named bundles of application checks for `--profile`.
PROFILES: dict[str, Callable[[RadarConfig | None], list[Finding]]] = {"ssm": _ssm_findings}


# --- checking -------------------------------------------------------------------------------------------------------

def check_text(
    text: str,
    *,
    firmware: Firmware = Firmware.XWR64XX_AOP,
    source: str = "<cfg>",
    requires: Sequence[str] = (),
    profile: str | None = None,
) -> CheckResult:
    """Run `text` through the firmware model of `firmware` from a fresh boot and collect the verdict."""
    firmware = Firmware(firmware)
    parsed = [parse_requirement(r) for r in requires]
    if profile is not None and profile not in PROFILES:
        raise InputError(f"--profile {profile!r}: known profiles are {', '.join(sorted(PROFILES))}")
    findings: list[Finding] = []
    if text.startswith(_BOM):
        findings.append(Finding(1, None, "the file starts with a UTF-8 byte-order mark, which the firmware would "
                                         "take as part of the first command: save it without BOM"))
        text = text[1:]
    lines = _LINE_BREAK.split(text)
    model = FirmwareModel(firmware)
    started = False
    for number, line in enumerate(lines, start=1):
        tokens = tokenize(line) if not line.startswith("%") else []
        started = started or (bool(tokens) and tokens[0] == "sensorStart")
        reply = model.execute(line, number)
        if reply.halted:
            rest = [i for i, later in enumerate(lines[number:], start=number + 1) if tokenize(later)]
            if rest:
                findings.append(Finding(rest[0], None, f"the firmware halted at line {number}: lines {rest[0]}.."
                                                       f"{rest[-1]} are never answered"))
            break
    findings = model.findings + findings
    final = model
    if not started and not model.halted:
        probe = copy.deepcopy(model)
        before = len(probe.findings)
        probe.execute("sensorStart", None)
        findings.append(Finding(None, None, "the file never sends sensorStart; the start-time rules were applied "
                                            "as if it ended with one", "warning"))
        findings += probe.findings[before:]
        final = probe
    config = final.running or final.attempted
    if config is not None:
        for req in parsed:
            findings += _requirement_findings(config, req)
    elif parsed:
        for req in parsed:
            findings += _requirement_findings(None, req)
    if profile is not None:
        findings += PROFILES[profile](config)
    errors = [f for f in findings if f.severity == "error"]
    warnings = [f for f in findings if f.severity != "error"]
    derived: dict[str, float | int | None] = (
        vars(config.derived).copy() if config is not None else {k: None for k in Derived.field_names()})
    return CheckResult(source, firmware, not errors, errors, warnings, derived, config, profile, tuple(requires))


def check_file(path: str | Path, **options) -> CheckResult:
    """`check_text` on a file; InputError (exit 2) when it is missing, a directory, binary or not UTF-8."""
    text = read_text(path, "cfg")
    options.setdefault("source", str(path))
    return check_text(text, **options)


# --- output -----------------------------------------------------------------------------------------------------------

_ROWS: tuple[tuple[str, str, str, float], ...] = (
    # field, label, unit, scale
    ("range_resolution_m", "range resolution", "m", 1),
    ("range_bin_m", "range bin", "m", 1),
    ("max_range_m", "max range (80 % IF)", "m", 1),
    ("max_velocity_mps", "max velocity", "m/s", 1),
    ("velocity_resolution_mps", "velocity resolution", "m/s", 1),
    ("azimuth_resolution_deg", "azimuth resolution", "deg", 1),
    ("elevation_resolution_deg", "elevation resolution", "deg", 1),
    ("centre_frequency_ghz", "centre frequency", "GHz", 1),
    ("sampled_bandwidth_mhz", "sampled bandwidth", "MHz", 1),
    ("chirps_per_frame", "chirps per frame", "", 1),
    ("tx_count", "TX", "", 1),
    ("virtual_antennas", "virtual antennas", "", 1),
    ("range_bins", "range bins", "", 1),
    ("doppler_bins", "Doppler bins", "", 1),
    ("radar_cube_bytes", "radar cube", "KiB", 1 / 1024),
    ("l3_bytes", "L3 RAM used (of 768 KiB)", "KiB", 1 / 1024),
    ("frame_period_ms", "frame period", "ms", 1),
    ("active_frame_time_ms", "active frame time", "ms", 1),
    ("duty_cycle", "duty cycle", "%", 100),
    ("max_frame_bytes", "frame at 500 points", "B", 1),
    ("max_wire_time_ms", "... on the wire", "ms", 1),
)


def _fmt(value: float | int | None, scale: float) -> str:
    if value is None:
        return "-"
    if isinstance(value, int) and scale == 1:
        return str(value)
    scaled = value * scale
    return f"{scaled:.4g}" if abs(scaled) < 1e4 else f"{scaled:.0f}"


def render_table(result: CheckResult) -> str:
    """A readable report of one file: verdict, derived values (a column per subframe), errors, warnings."""
    verdict = "ACCEPTED" if result.accepted else "NOT ACCEPTED"
    extras = [f"profile {result.profile}"] if result.profile else []
    extras += [f"require {r}" for r in result.requires]
    head = f"{result.path}  [{result.firmware.value}]  {verdict}"
    lines = [head + (f"  ({', '.join(extras)})" if extras else "")]
    config = result.config
    columns: list[Derived] = []
    names: list[str] = []
    if config is not None and config.subframes:
        if config.advanced:
            columns = [s.derived for s in config.subframes] + [config.derived]
            names = [f"sub {s.index}" for s in config.subframes] + ["frame"]
        else:
            columns, names = [config.derived], [""]
    if columns:
        if any(names):
            lines.append(f"  {'':28s}" + "".join(f"{n:>12s}" for n in names))
        for name, label, unit, scale in _ROWS:
            cells = "".join(f"{_fmt(getattr(d, name), scale):>12s}" for d in columns)
            lines.append(f"  {label + (f' [{unit}]' if unit else ''):28s}{cells}")
        if config is not None and config.data_baud:   # columns come from a config
            lines.append(f"  {'data port':28s}{config.data_baud:>12d} baud")
    else:
        lines.append("  (no configuration to derive from)")
    for title, findings in (("errors", result.errors), ("warnings", result.warnings)):
        if findings:
            lines.append(f"  {title}:")
            for f in findings:
                where = f"line {f.line}" if f.line is not None else "file"
                cmd = f" {f.command}" if f.command else ""
                lines.append(f"    {where}{cmd}: {f.message}")
    return "\n".join(lines)


def render_json(results: Sequence[CheckResult]) -> str:
    return json.dumps({"files": [r.to_json() for r in results]}, indent=2, allow_nan=False)
