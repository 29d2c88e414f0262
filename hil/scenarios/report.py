"""What a played scenario comes to: a readable summary, the JSON `hil demo --json` prints, and a picture.

`Outcome` gathers it all: the recording, the judge's verdict, the stop latencies and the ring's boot report. The
summary has the boot per slot, the frames per radar, the mode changes with their times and reasons, the closest
approach against that instant's S_p, the productivity of the path and of the two-field baseline, the faults and
their deadlines, the stop latency percentiles and the verdict. The picture (PNG, matplotlib's Agg backend) shows the
true separation and the S_p owed over time on the modes' coloured bands, the slider the controller had and the arm's
speed beside the two-field scanner baseline's (`hil.scenarios.baseline`), the stops' arrivals by channel (and which
came first); and a top view of the six modules' fields of view with the person's path and the ring's own path on the
arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.board import Board
from hil.bringup import BootReport
from hil.robot.kinematics import ArmModel, forward
from hil.scenarios import logs
from hil.scenarios.judge import MOVING_MPS, Timeline, Verdict
from hil.scenarios.latency import StopLatency, by_channel_ms, first_arrivals, summary_ms
from hil.scenarios.motion import home
from hil.scenarios.world import Recording

if TYPE_CHECKING:
    from matplotlib.axes import Axes

MODE_COLOURS = {"NORMAL": "#cfeccf", "REDUCED": "#fbe7b0", "STOP": "#f6c3c3"}
#: How far the top view draws each module's field of view.
VIEW_RANGE_M = 4.5


@dataclass
class Outcome:
    """One scenario as played and judged."""

    recording: Recording
    verdict: Verdict
    latencies: list[StopLatency]
    boot: BootReport | None = None
    picture: Path | None = None
    realtime: dict[str, str] | None = None           # each role's scheduling (`World.realtime`)
    stop_channel: str = "rtde"                        # what carried the stops: rtde, can or both

    def latency_ms(self) -> dict[str, float | None]:
        """Each stop's first arrival at the robot, over whichever channel got there first."""
        return summary_ms(first_arrivals(self.latencies))

    def latency_by_channel_ms(self) -> dict[str, dict[str, float | None]]:
        return by_channel_ms(self.latencies)

    @property
    def passed(self) -> bool:
        return self.verdict.passed


def as_json(outcome: Outcome) -> dict[str, Any]:
    """The report's shape: scenario, radars, frames per slot, violations, stop_issued, fail_safe, min_separation_m,
    stop_latency_ms {p50, p99, max} (each stop's first arrival), stop_channel, stop_latency_by_channel_ms {rtde: {p50,
    p99, max, n}, can: {...}}, modes [{t, mode, reason}] (scene seconds), productivity {path, fair_scanner,
    two_field_baseline} (work done over the same window with nobody in the cell; the fair scanner's 0 where its own
    arm broke S_p), baseline_violations (the two-field scanner's own arm judged by the same rule), scanners {fair,
    two_field: {productivity, credited, violations, stopped_s, fields}} and the picture's path."""
    v, rec = outcome.verdict, outcome.recording
    p = v.productivity
    latency = outcome.latency_ms()
    return {
        "scenario": rec.scenario.name,
        "radars": len(rec.frames),
        "frames": {str(slot): int(n) for slot, n in sorted(rec.frames.items())},
        "violations": len(v.violations),
        "stop_issued": v.stop_issued,
        "fail_safe": v.fail_safe,
        "min_separation_m": _finite(v.min_separation_m),
        "stop_latency_ms": {k: latency[k] for k in ("p50", "p99", "max")},
        "stop_channel": outcome.stop_channel,
        "stop_latency_by_channel_ms": outcome.latency_by_channel_ms(),
        "modes": [{"t": m["t"], "mode": m["mode"], "reason": m["reason"]} for m in v.modes],
        "productivity": (p.as_dict() if p is not None
                         else {"path": None, "fair_scanner": None, "two_field_baseline": None}),
        "baseline_violations": p.two_field.violations if p is not None else None,
        "scanners": ({"fair": p.fair.as_dict(), "two_field": p.two_field.as_dict()} if p is not None else None),
        "report": None if outcome.picture is None else str(outcome.picture),
        "realtime": outcome.realtime,
    }


#: How the picture marks a stop's arrival at the controller: (colour, line style) by what arrived.
STOP_MARKS = {"protective stop": ("#a01010", "--"), logs.SAFEGUARD_STOP: ("#6a2c91", ":"),
              "program": ("#777777", "-.")}


def _first_channel(stops: list[tuple[float, str]]) -> tuple[float, str] | None:
    """The first stop that arrived over a stop channel (a protective stop on RTDE, the Safeguard Stop input on CAN)."""
    return next(((t, what) for t, what in stops if what in ("protective stop", logs.SAFEGUARD_STOP)), None)


def _finite(x: float) -> float | None:
    return round(float(x), 4) if math.isfinite(x) else None


def summary(outcome: Outcome) -> str:
    """The readable summary, several lines."""
    v, rec = outcome.verdict, outcome.recording
    s = rec.scenario
    out = [f"scenario {s.name}: {s.title} ({rec.t_end - rec.t0:.1f} s)", f"  {s.shows}"]
    if outcome.boot is not None:
        out.append(f"boot: {sum(r.ok for r in outcome.boot.slots)}/{len(outcome.boot.slots)} slots in "
                   f"{outcome.boot.boot_s:.2f} s through the sequencer")
        for r in outcome.boot.slots:
            when = f"ready {r.ready_t:.2f} s" if r.ready_t is not None else r.reason
            out.append(f"  slot {r.slot} (hub port {r.hub_port}): {r.state}, {when}, {r.cli} / {r.data}")
    frames = ", ".join(f"{slot}: {n}" for slot, n in sorted(rec.frames.items()))
    out.append(f"frames per radar: {frames}")
    if outcome.realtime:
        out.append("scheduling: " + ", ".join(f"{role.replace('_', ' ')} {policy}"
                                              for role, policy in outcome.realtime.items()))
    out.append(f"modes (scene seconds): {v.mode_at_start} at 0.00 s")
    for m in v.modes:
        out.append(f"  {m['t']:6.2f} s  {m['mode']:<7}  {m['reason']}")
    for t, what in v.stops:
        out.append(f"  stop at the controller {t:6.2f} s: {what}")
    if math.isfinite(v.min_separation_m):
        out.append(f"closest approach (truth): {v.min_separation_m:.2f} m, S_p there {v.s_p_at_min_m:.2f} m "
                   f"(T_r {v.t_r_s * 1000:.0f} ms)")
    else:
        out.append("closest approach: nobody in the cell")
    p = v.productivity
    if p is not None:
        out.append(f"productivity (work done over the same window with nobody in the cell): path {p.path:.2f}, "
                   f"fair scanner {p.fair_scanner:.2f}, two-field scanner {p.two_field_baseline:.2f}; path stopped "
                   f"{p.path_stopped_s:.1f} s")
        for run in p.scanners:
            fields = run.fields
            unsafe = " (counted as 0)" if run.credited != run.productivity else ""
            out.append(f"  {run.scanner.name}: {run.productivity:.2f}{unsafe}, {run.violations} violation(s) of its "
                       f"own by the same judge; fields from the working area: warning {fields.warning_m:.2f} m "
                       f"(slider {fields.reduced_fraction:g}), protective {fields.protective_m:.2f} m (T_r "
                       f"{fields.t_r_s * 1000:.0f} ms, C {fields.c_m:.2f} m); stopped {run.stopped_s:.1f} s")
    for f in v.faults:
        reached = "never" if f.latency_s is None else f"{f.latency_s * 1000:.0f} ms"
        still = "" if f.still_t is None else f", arm still {(f.still_t - f.injected_t) * 1000:.0f} ms after it"
        out.append(f"fault {f.what} at {f.injected_t:.2f} s: {f.safe_state} after {reached} (deadline "
                   f"{f.deadline_s * 1000:.0f} ms){still}")
    latency = outcome.latency_ms()
    if latency["n"]:
        out.append(f"stop latency (frame's last byte -> stop at the controller, stop channel {outcome.stop_channel}): "
                   f"p50 {latency['p50']:.1f} ms, p99 {latency['p99']:.1f} ms, max {latency['max']:.1f} ms over "
                   f"{latency['n']} stop(s)")
        for channel, figures in outcome.latency_by_channel_ms().items():
            if figures["n"]:
                out.append(f"  on {channel:<4}: p50 {figures['p50']:.1f} ms, p99 {figures['p99']:.1f} ms, max "
                           f"{figures['max']:.1f} ms over {figures['n']}")
    else:
        out.append("stop latency: no stop was decided on a frame")
    out.append(f"violations: {len(v.violations)} (arm faster than {MOVING_MPS:g} m/s while the true separation was "
               f"below S_p, over {v.states} arm states)")
    verdict = "PASS" if v.passed else "FAIL: " + "; ".join(v.problems())
    out.append(f"verdict: {verdict}")
    if outcome.picture is not None:
        out.append(f"picture: {outcome.picture}")
    return "\n".join(out)


def picture(outcome: Outcome, path: str | Path, board: Board, arm: ArmModel) -> Path:
    """Write the PNG (see the module docstring) and return its path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v, rec = outcome.verdict, outcome.recording
    fig = plt.figure(figsize=(13, 6.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.7, 1.0), height_ratios=(2.2, 1.0))
    ax, ax_speed, ax_top = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[:, 1])
    _modes_and_stops(ax, ax_speed, v, rec.t_end - rec.t0)
    _separation_and_speed(ax, ax_speed, v)
    _time_labels(ax, ax_speed, v, rec)
    _top_view(ax_top, board, arm, v.timeline)
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _modes_and_stops(ax: Axes, ax_speed: Axes, v: Verdict, end: float) -> None:
    """The modes' coloured bands and the stops' arrivals on both time axes, and which stop channel came first."""
    for a in (ax, ax_speed):
        for t_a, t_b, mode in _bands(v, end):
            a.axvspan(t_a, t_b, color=MODE_COLOURS.get(mode, "#eeeeee"), lw=0)
        for t, what in v.stops:
            colour, style = STOP_MARKS.get(what, STOP_MARKS["program"])
            a.axvline(t, color=colour, lw=1.0, ls=style)
        a.set_xlim(0, end)
    first = _first_channel(v.stops)
    if first is not None:
        t_first, what = first
        channel = "CAN (Safeguard Stop input)" if what == logs.SAFEGUARD_STOP else "RTDE (protective stop)"
        ax.annotate(f"first stop: {channel}", (t_first, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(3, -12), textcoords="offset points", fontsize=8, color=STOP_MARKS[what][0])


def _separation_and_speed(ax: Axes, ax_speed: Axes, v: Verdict) -> None:
    """The true separation against the S_p owed, the violations; the slider and arm speed beside the baseline's."""
    tl = v.timeline
    if tl is None or not len(tl.t):
        return
    sep = np.where(np.isfinite(tl.separation_m), tl.separation_m, np.nan)
    ax.plot(tl.t, sep, color="#1f4e9e", lw=1.6, label="true separation")
    ax.plot(tl.t, tl.s_p_m, color="#b03030", lw=1.2, label="S_p owed (truth)")
    for viol in v.violations:
        ax.plot(viol.t, viol.separation_m, "x", color="black", ms=6)
    ax_speed.plot(tl.t, tl.speed_fraction, color="#333333", lw=1.2, label="slider")
    ax_speed.plot(tl.t, tl.arm_speed_mps, color="#2f8f2f", lw=1.0, label="arm speed [m/s]")
    p = v.productivity
    if p is not None and len(p.fair.fraction) == len(tl.t):
        ax_speed.plot(tl.t, p.fair.fraction, color="#d07000", lw=1.0, ls="--", label="fair scanner: slider")
        ax_speed.plot(tl.t, p.fair.speed_mps, color="#d07000", lw=0.8, alpha=0.7, label="fair scanner: arm speed")
        ax_speed.set_title(f"productivity: path {p.path:.2f}, fair scanner {p.fair_scanner:.2f}, two-field scanner "
                           f"{p.two_field_baseline:.2f}", fontsize=9)


def _time_labels(ax: Axes, ax_speed: Axes, v: Verdict, rec: Recording) -> None:
    """The time axes' titles, units and legends (the modes' colours among them)."""
    import matplotlib.pyplot as plt

    ax.set_ylabel("m")
    ax.set_title(f"{rec.scenario.name}: {rec.scenario.title} - "
                 f"{'PASS' if v.passed else 'FAIL'}, {len(v.violations)} violation(s)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in MODE_COLOURS.values()]
    ax.legend(ax.get_legend_handles_labels()[0] + handles,
              ax.get_legend_handles_labels()[1] + list(MODE_COLOURS), loc="upper right", fontsize=8)
    ax_speed.set_xlabel("scene time [s] (dashed: a stop arrives at the controller)")
    ax_speed.set_ylim(0, 1.1)
    ax_speed.legend(loc="upper right", fontsize=8)


def _top_view(ax_top: Axes, board: Board, arm: ArmModel, tl: Timeline | None) -> None:
    """The ring at the motion's home, each module's field of view, the paths of the ring and of the people."""
    from matplotlib.patches import Wedge

    flange = forward(arm, home(arm))
    to_flange = board.ring.ring_to_flange()
    half = board.radar.fov_azimuth_deg / 2
    for slot in board.slots:
        m = flange @ to_flange @ slot.extrinsic()
        origin, boresight = m[:2, 3], m[:2, 1]
        heading = math.degrees(math.atan2(boresight[1], boresight[0]))
        ax_top.add_patch(Wedge(origin, VIEW_RANGE_M, heading - half, heading + half, alpha=0.07, color="#1f4e9e"))
        tip = origin + boresight / max(np.linalg.norm(boresight), 1e-9) * 0.5
        ax_top.annotate(str(slot.index), tip, fontsize=8, ha="center", va="center")
    ax_top.plot([0], [0], "ks", ms=8, label="robot base")
    if tl is not None and len(tl.t):
        ax_top.plot(tl.flange_xy[:, 0], tl.flange_xy[:, 1], color="#2f8f2f", lw=2, label="ring on the arm")
        for i in range(tl.person_xy.shape[1]):
            xy = tl.person_xy[:, i]
            ax_top.plot(xy[:, 0], xy[:, 1], lw=1.4, label=f"person {i}")
            ax_top.plot(xy[0, 0], xy[0, 1], "o", ms=4, color="black")
    ax_top.set_aspect("equal")
    ax_top.set_xlim(-6.5, 6.5)
    ax_top.set_ylim(-6.5, 6.5)
    ax_top.set_title(f"top view: fields of view to {VIEW_RANGE_M:g} m, paths (dot: start)")
    ax_top.legend(loc="lower left", fontsize=8)


def _bands(v: Verdict, end: float) -> list[tuple[float, float, str]]:
    """(from, to, mode) intervals of the window, from the decision log's mode changes."""
    changes = [(0.0, v.mode_at_start)] + [(m["t"], m["mode"]) for m in v.modes]
    out = []
    for (t_a, mode), (t_b, _) in zip(changes, changes[1:] + [(end, "")], strict=True):
        out.append((max(0.0, t_a), min(end, t_b), mode))
    return out
