"""`hil demo [--scenario NAME | --catalog [--runs N]] [--stop-channel rtde|can|both] [--json] [--out DIR] [--list]
[--rig PATH] [--safety FILE] [--mcap FILE]`: the main job.

Brings up the whole emulated rig as a user would (the UR emulator and the robot link, the six radars booted one at a
time through the sequencer and the hub, each cfg validated and sent), starts the safety path and the arm's work,
plays one scenario (default `approach_leave`: slow down, stop, resume in one run) with a progress line, judges it
from ground truth, and prints a summary (or with `--json` one document: scenario, radars, frames, violations,
stop_issued, fail_safe, min_separation_m, stop_latency_ms {p50, p99, max}, stop_channel, stop_latency_by_channel_ms
{rtde: {...}, can: {...}}, modes [{t, mode, reason}], productivity {path, fair_scanner, two_field_baseline},
baseline_violations, scanners {fair, two_field}, report, realtime).
`--catalog` plays every scenario (`--runs` times each) in the one world instead and prints one table, or with
`--json` one document (`hil.scenarios.campaign`): each play's productivity beside the fair and the two-field
scanner's, the violations of each, time stopped, and the totals over the scenarios that measure work.
Everything it writes goes under `--out` (default `./out/demo/`): the picture `<scenario>.png`, the decision log, the
UR emulator's and the radars' logs; `--mcap FILE` writes the run for ROS 2 tools as well (`hil.scenarios.mcap`).
Exit 0 when the verdict passes, 1 when it fails, 2 for bad usage.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import textwrap
import threading
import time
from pathlib import Path

from hil.commands.progress import Ticker
from hil.errors import InputError
from hil.safety.config import STOP_CHANNEL_ENV
from hil.scenarios.catalog import DEFAULT_SCENARIO, SCENARIOS, scenario

DEFAULT_OUT = Path("out") / "demo"
#: The demo's own default for `[stop] channel`: it shows both channels (the shipped default is RTDE alone).
DEFAULT_STOP_CHANNEL = "both"


def register(tree) -> None:
    p = tree.add("demo", None, run,
                 description="Boot the emulated ring through the sequencer, send each radar its cfg, start the UR "
                             "emulator, the safety path and the arm's motion, play a scenario and judge it against "
                             "the ground truth: no instant where the arm moves while a person is within S_p.")
    p.add_argument("--scenario", metavar="NAME", action="append",
                   help=f"what to play (default {DEFAULT_SCENARIO}; --list shows them all); with --catalog, given "
                        "once or more, the scenarios the catalog plays (default: all)")
    p.add_argument("--stop-channel", choices=("rtde", "can", "both"), default=None,
                   help="what carries a stop: RTDE's protective stop, the CAN safety channel to the robot's "
                        f"Safeguard Stop input, or both at once (default: {STOP_CHANNEL_ENV}, else the --safety "
                        f"file's [stop] channel, else {DEFAULT_STOP_CHANNEL})")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--catalog", action="store_true",
                   help="play every scenario (each --runs times) in one world and print one table: the path's "
                        "productivity beside the fair and the two-field scanner's, violations, time stopped, totals "
                        "(--json: one document; both also written to --out as catalog.txt and catalog.json)")
    p.add_argument("--runs", type=int, default=1, metavar="N", help="with --catalog: how often each scenario is "
                   "played (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print one JSON document (progress goes to stderr)")
    p.add_argument("--out", metavar="DIR", default=str(DEFAULT_OUT), help="where the picture and logs go "
                   "(default %(default)s)")
    p.add_argument("--rig", metavar="PATH", help="an emulated rig description (default: rigs/emulated.toml)")
    p.add_argument("--safety", metavar="FILE", help="a safety config over the shipped defaults")
    p.add_argument("--mcap", metavar="FILE", help="also write the run as an MCAP of ROS 2 messages (ros2 bag play, "
                   "RViz, Foxglove), from its logs once it has been judged; its directory made if missing")
    p.add_argument("--verbose", action="store_true",
                   help="pass ur_rtde's own warnings on as they come (by default they are counted: one line at the end)")


def run(args: argparse.Namespace) -> int:
    if args.list:
        for s in SCENARIOS.values():
            marker = " (default)" if s.name == DEFAULT_SCENARIO else ""
            print(f"{s.name:<16} {s.title}{marker}, {s.duration_s:g} s")
            print(textwrap.fill(s.shows, 110, initial_indent=" " * 17, subsequent_indent=" " * 17))
        return 0
    if args.runs < 1:
        raise InputError(f"--runs must be 1 or more, not {args.runs}")
    if args.runs != 1 and not args.catalog:
        raise InputError("--runs goes with --catalog")
    if args.catalog and args.mcap:
        raise InputError("--mcap writes one scenario's run: not with --catalog")
    names = args.scenario or ([] if args.catalog else [DEFAULT_SCENARIO])
    if len(names) > 1 and not args.catalog:
        raise InputError("--scenario names one scenario (several go with --catalog)")
    chosen = [scenario(name) for name in names] or list(SCENARIOS.values())
    from hil.rig import load_rig
    from hil.safety.config import resolve_safety_config
    from hil.scenarios.report import as_json, summary
    from hil.scenarios.run import play
    from hil.scenarios.world import World

    description = load_rig(args.rig)
    if not description.emulated:
        raise InputError("the demo plays scenarios on the emulated rig (ground truth, fault injection); "
                         f"{description.path} describes a bench", path=str(description.path))
    config = resolve_safety_config(args.safety, command="hil demo",
                                   command_defaults={"stop.channel": DEFAULT_STOP_CHANNEL},
                                   options={"stop.channel": ("--stop-channel", args.stop_channel)})
    mcap = Path(args.mcap) if args.mcap else None
    if mcap is not None:                      # made as --out is, before the run rather than refused after it
        try:
            mcap.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(f"--mcap: cannot make the directory: {err.strerror}", path=str(mcap.parent)) from None
    out = Path(args.out)
    progress = _Progress(sys.stderr if args.json else sys.stdout)
    progress.line(f"stop channel {config.stop.channel} ({config.sources['stop.channel']})")
    world = World(description, out, config=config, stop_channel=None, progress=progress.line, verbose=args.verbose)
    ticker = Ticker(progress.waiting, say=progress.line)      # a step that takes seconds says it is still going
    progress.ticker = ticker
    try:
        world.start()
        if args.catalog:
            return _catalog(world, chosen, args, out, progress)
        outcome = play(world, chosen[0], picture_dir=out, progress=progress.status)
    finally:
        ticker.close()
        progress.done()
        world.close()
        _say_ur_rtde_output(world.ur_rtde_output, args.verbose)
    if mcap is not None:
        from hil.scenarios.mcap import write_run
        progress.line(write_run(outcome.recording, world.board, world.arm, world.config, mcap).line())
    if args.json:
        print(json.dumps(as_json(outcome), indent=2))
    else:
        print(summary(outcome))
    return 0 if outcome.passed else 1


def _catalog(world, scenarios: list, args: argparse.Namespace, out: Path, progress: _Progress) -> int:
    """`scenarios` `--runs` times each in the started `world`: the table (or the JSON) printed and written to
    `out`."""
    from hil.scenarios.campaign import Campaign
    from hil.scenarios.run import play

    campaign = Campaign(world.config.stop.channel, args.runs, scenarios)
    campaign.play_all(lambda s, run: play(world, s, progress=progress.status), progress.line,
                      can=world.config.stop.can)
    doc = campaign.as_json()
    table = campaign.table()
    out.mkdir(parents=True, exist_ok=True)
    (out / "catalog.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "catalog.txt").write_text(table + "\n")
    progress.done()
    print(json.dumps(doc, indent=2) if args.json else table)
    return 0 if campaign.passed else 1


def _say_ur_rtde_output(counts: dict[str, int], verbose: bool) -> None:
    from hil.robot.link.output import summary

    line = summary(counts)
    if line is not None:
        print(f"hil: {line}" + ("" if verbose else " (--verbose shows each as it comes)"), file=sys.stderr)


class _Progress:
    """Set-up steps as lines; while the scenario plays, one status line rewritten in place on a terminal (a line a
    second elsewhere). A line is never cut: one wider than the terminal is printed whole, as a line of its own."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.started = time.monotonic()
        self.ticker: Ticker | None = None
        self._pending = False
        self._last = 0.0
        self._said = "starting"
        self._said_at = self.started
        self._lock = threading.Lock()      # the ticker's thread writes lines too

    def waiting(self) -> str:
        """What the ticker says: the last step and how long ago it was."""
        return f"... still going, {time.monotonic() - self._said_at:.0f} s after: {self._said}"

    def line(self, text: str) -> None:
        with self._lock:
            self._end_status()
            self.stream.write(f"[{time.monotonic() - self.started:5.1f} s] {text}\n")
            self.stream.flush()
            if not text.startswith("... "):
                self._said, self._said_at = text, time.monotonic()
        self._heard()

    def _heard(self) -> None:
        if self.ticker is not None:
            self.ticker.said()

    def status(self, text: str) -> None:
        with self._lock:
            self._status(text)
            if not text.startswith("  t="):
                self._said, self._said_at = text.strip(), time.monotonic()
        self._heard()

    def _status(self, text: str) -> None:
        playing, text = text.startswith("  t="), text.strip()
        width = shutil.get_terminal_size().columns - 1
        in_place = self.tty and playing and len(text) <= width
        if playing and not in_place:             # a line of its own: one a second
            now = time.monotonic()
            if now - self._last < 1.0:
                return
            self._last = now
        if in_place:
            self.stream.write("\r" + text.ljust(width))
            self._pending = True
        else:
            self._end_status()
            self.stream.write(text + "\n")
        self.stream.flush()

    def _end_status(self) -> None:
        if self._pending:
            self.stream.write("\n")
            self._pending = False

    def done(self) -> None:
        self._end_status()
        self.stream.flush()
