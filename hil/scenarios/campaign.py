"""The catalog played several times in one world (`hil demo --catalog --runs N`): a row per play, one table, totals.

Each play gives the path's productivity beside both baselines' (`hil.scenarios.baseline`: the fair scanner, counted
as 0 where its own arm broke S_p, and the older two-field scanner), the violations of each, the time each arm stood
stopped, the tracker's directed velocity against truth (`hil.scenarios.track_truth`: RMSE, and how often its
stated sigmas covered the error) and the verdict. The totals are over the scenarios that measure a cell's work: a person in the cell and no
injected fault (a fault's safe state costs the path work that no scanner is asked to give; an empty cell is 1.0 for
everyone). Per run: each total and the path's ratio to each baseline; over the runs: the smallest ratio, and per
scenario the path's worst shortfall against the fair scanner. A scenario the world cannot play on its stop channel
(a CAN fault without the CAN channel) is listed as skipped, with why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from hil.scenarios.catalog import Scenario
from hil.scenarios.report import Outcome
from hil.scenes.catalog import make_scene


@dataclass(frozen=True)
class Play:
    """One scenario, one run."""

    scenario: str
    run: int
    passed: bool
    violations: int
    path: float
    fair_scanner: float              # credited: 0 where its arm broke S_p
    fair_scanner_work: float         # its work, credited or not
    two_field_baseline: float
    fair_violations: int
    two_field_violations: int
    path_stopped_s: float
    fair_stopped_s: float
    problems: tuple[str, ...] = ()   # why the verdict failed (`Verdict.problems`)
    track_rmse_mps: float = math.nan          # the tracker's directed velocity against truth (`track_truth`)
    track_coverage: float = math.nan
    track_estimates: int = 0

    @classmethod
    def of(cls, outcome: Outcome, run: int) -> Play:
        v = outcome.verdict
        p = v.productivity
        nan = math.nan
        return cls(
            scenario=outcome.recording.scenario.name, run=run, passed=v.passed, violations=len(v.violations),
            path=p.path if p else nan, fair_scanner=p.fair_scanner if p else nan,
            fair_scanner_work=p.fair.productivity if p else nan, two_field_baseline=p.two_field_baseline if p else nan,
            fair_violations=p.fair.violations if p else 0, two_field_violations=p.two_field.violations if p else 0,
            path_stopped_s=p.path_stopped_s if p else nan, fair_stopped_s=p.fair.stopped_s if p else nan,
            problems=() if v.passed else tuple(v.problems()),
            track_rmse_mps=v.tracking.directed_rmse_mps if v.tracking else nan,
            track_coverage=v.tracking.coverage if v.tracking else nan,
            track_estimates=v.tracking.estimates if v.tracking else 0)


def measures_work(scenario: Scenario) -> bool:
    """Whether the scenario counts in the totals: someone in the cell and no injected fault."""
    return not scenario.faults and bool(make_scene(scenario.scene, t0=0.0).people)


def playable(scenario: Scenario, *, can: bool) -> str | None:
    """Why the world cannot play `scenario` (None: it can): a CAN fault needs the CAN stop channel."""
    if not can and any(f.target == "can" for f in scenario.faults):
        return "a CAN channel fault: needs --stop-channel can or both"
    return None


@dataclass
class Campaign:
    """Every play of the catalog, and what they come to."""

    channel: str
    runs: int
    scenarios: list[Scenario]
    plays: list[Play] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)      # scenario -> why

    def play_all(self, play: Callable[[Scenario, int], Outcome], say: Callable[[str], None] | None = None,
                 *, can: bool) -> None:
        """Play every playable scenario `runs` times, run by run (`play(scenario, run)` plays and judges one)."""
        self.skip_unplayable(can=can)
        for run in range(1, self.runs + 1):
            for s in self.scenarios:
                if s.name in self.skipped:
                    continue
                result = Play.of(play(s, run), run)
                self.plays.append(result)
                if say is not None:
                    say(f"run {run}/{self.runs} {s.name}: {_line(result)}")

    def skip_unplayable(self, *, can: bool) -> None:
        """Note each scenario the world cannot play, with why (`playable`)."""
        for s in self.scenarios:
            if (why := playable(s, can=can)) is not None:
                self.skipped[s.name] = why

    @property
    def passed(self) -> bool:
        return bool(self.plays) and all(p.passed for p in self.plays)

    def counted(self) -> list[str]:
        return [s.name for s in self.scenarios if s.name not in self.skipped and measures_work(s)]

    def of(self, name: str) -> list[Play]:
        return [p for p in self.plays if p.scenario == name]

    def totals(self) -> list[dict[str, Any]]:
        """Per run: the counted scenarios' sums and the path's ratio to each baseline."""
        counted = set(self.counted())
        out = []
        for run in range(1, self.runs + 1):
            plays = [p for p in self.plays if p.run == run and p.scenario in counted]
            path, fair, two = (sum(getattr(p, k) for p in plays) for k in ("path", "fair_scanner",
                                                                             "two_field_baseline"))
            out.append({"run": run, "path": round(path, 4), "fair_scanner": round(fair, 4),
                        "two_field_baseline": round(two, 4), "ratio_fair": _ratio(path, fair),
                        "ratio_two_field": _ratio(path, two)})
        return out

    def worst_shortfall(self, name: str) -> float:
        """The path's largest shortfall against the fair scanner in one run of `name` (negative: it did more in
        every run)."""
        return max((p.fair_scanner - p.path for p in self.of(name)), default=math.nan)

    def as_json(self) -> dict[str, Any]:
        totals = self.totals()
        counted = self.counted()
        return {
            "stop_channel": self.channel, "runs": self.runs, "passed": self.passed,
            "violations": sum(p.violations for p in self.plays),
            "counted": counted,
            "skipped": self.skipped,
            "totals": totals,
            "min_ratio_fair": min((t["ratio_fair"] for t in totals), default=None),
            "min_ratio_two_field": min((t["ratio_two_field"] for t in totals), default=None),
            "scenarios": [{"scenario": s.name, "counted": s.name in counted,
                           "worst_shortfall_vs_fair": _rounded(self.worst_shortfall(s.name)),
                           "plays": [_play_json(p) for p in self.of(s.name)]}
                          for s in self.scenarios if s.name not in self.skipped],
        }

    def table(self) -> str:
        """The readable table: a row per scenario (each run's figures, comma-separated), then the totals."""
        counted = set(self.counted())
        head = ("scenario", "counted", "path", "fair scanner", "two-field", "worst path - fair", "violations",
                "fair's violations", "stopped path / fair s", "track v RMSE / cover")
        rows = [head]
        for s in self.scenarios:
            plays = self.of(s.name)
            if not plays:
                continue
            rows.append((s.name, "yes" if s.name in counted else "no",
                         _runs(p.path for p in plays), _runs(_fair(p) for p in plays),
                         _runs(p.two_field_baseline for p in plays),
                         _signed(-self.worst_shortfall(s.name)) if s.name in counted else "",
                         str(sum(p.violations for p in plays)), str(sum(p.fair_violations for p in plays)),
                         f"{_mean(p.path_stopped_s for p in plays):.1f} / {_mean(p.fair_stopped_s for p in plays):.1f}",
                         _track(plays)))
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        for t in self.totals():
            lines.append(f"run {t['run']}: total over {len(counted)} scenarios path {t['path']:.2f}, fair scanner "
                         f"{t['fair_scanner']:.2f} (x{t['ratio_fair']}), two-field {t['two_field_baseline']:.2f} "
                         f"(x{t['ratio_two_field']})")
        for name, why in self.skipped.items():
            lines.append(f"skipped {name}: {why}")
        for p in self.plays:
            if not p.passed:
                lines.append(f"FAIL run {p.run} {p.scenario}: " + "; ".join(p.problems))
        lines.append(f"stop channel {self.channel}, {self.runs} run(s), {len(self.plays)} plays, "
                     f"{sum(p.violations for p in self.plays)} violation(s) of the path: "
                     + ("PASS" if self.passed else "FAIL (" + ", ".join(
                         sorted({p.scenario for p in self.plays if not p.passed})) + ")"))
        lines.append("fair scanner: * = its own arm broke its S_p, its work counted as 0 (the figure is its work)")
        return "\n".join(lines)


def _track(plays: list[Play]) -> str:
    """The tracker's figures over the plays, each estimate weighted alike ("" when nothing was tracked)."""
    n = sum(p.track_estimates for p in plays)
    if not n:
        return ""
    ms = sum(p.track_rmse_mps ** 2 * p.track_estimates for p in plays if p.track_estimates) / n
    cover = sum(p.track_coverage * p.track_estimates for p in plays if p.track_estimates) / n
    return f"{math.sqrt(ms):.2f} / {cover:.0%}"


def _line(p: Play) -> str:
    verdict = "pass" if p.passed else "FAIL: " + "; ".join(p.problems)
    track = f"; track v RMSE {_track([p])}" if p.track_estimates else ""
    return (f"path {p.path:.2f}, fair scanner {_fair(p)}, two-field {p.two_field_baseline:.2f}; "
            f"{p.violations} violation(s){track}, {verdict}")


def _fair(p: Play) -> str:
    return f"{p.fair_scanner_work:.2f}*" if p.fair_violations and p.fair_scanner == 0.0 else f"{p.fair_scanner:.2f}"


def _runs(values: Iterable[float | str]) -> str:
    return ", ".join(v if isinstance(v, str) else f"{v:.2f}" for v in values)


def _mean(values: Iterable[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return sum(v) / len(v) if v else math.nan


def _signed(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:+.2f}"


def _ratio(a: float, b: float) -> float | None:
    return round(a / b, 3) if b > 0 else None


def _rounded(x: float) -> float | None:
    return round(x, 4) if math.isfinite(x) else None


def _play_json(p: Play) -> dict[str, Any]:
    def plain(v: Any) -> Any:
        if isinstance(v, float):
            return round(v, 4) if math.isfinite(v) else None
        return list(v) if isinstance(v, tuple) else v

    return {k: plain(v) for k, v in asdict(p).items() if k != "scenario"}
