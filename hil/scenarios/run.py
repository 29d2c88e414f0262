"""Play a scenario in a world and judge it: what `hil demo` and the scenario tests both do."""

from __future__ import annotations

from pathlib import Path

from hil.safety.distance import radar_figures
from hil.scenarios import logs
from hil.scenarios.catalog import Scenario
from hil.scenarios.judge import Judge
from hil.scenarios.latency import stop_latencies
from hil.scenarios.report import Outcome, picture
from hil.scenarios.world import Progress, World


def judge_for(world: World) -> Judge:
    """A judge with the world's board, arm and safety configuration (each slot's figures from its cfg)."""
    return Judge(world.board, world.arm, world.config, radar_figures(world.board, world.config))


def play(world: World, scenario: Scenario, *, judge: Judge | None = None, picture_dir: str | Path | None = None,
         progress: Progress | None = None) -> Outcome:
    """Play `scenario`, wait for the decision log to hold its window, judge it, measure its stops, and draw it into
    `picture_dir` when given."""
    recording = world.play(scenario, progress)
    if progress is not None:
        progress(f"{scenario.name} played; judging it against the ground truth")
    logs.wait_for_decisions(recording.decision_log, recording.t_end)
    verdict = (judge or judge_for(world)).judge(recording)
    latencies = stop_latencies(recording.decision_log, recording.frame_log, recording.ur_log, recording.t0,
                               recording.t_end)
    outcome = Outcome(recording, verdict, latencies, world.boot, realtime=world.realtime(),
                      stop_channel=world.config.stop.channel)
    if picture_dir is not None:
        if progress is not None:
            progress(f"judged; drawing {scenario.name}.png")
        outcome.picture = picture(outcome, Path(picture_dir) / f"{scenario.name}.png", world.board, world.arm)
    return outcome
