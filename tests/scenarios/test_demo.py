"""`hil demo`: the list, bad usage, and one whole run as `make demo` runs it, with `--json` and the picture."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fixtures.waits import machine_load, wait_for
from hil.cli import main
from hil.scenarios.catalog import DEFAULT_SCENARIO, SCENARIOS

REPO = Path(__file__).resolve().parents[2]
#: The stops a busy host's lateness makes (the path's own deadline, a stale robot state, every radar stale)
LATE_HOST = ("robot state stale", "the path overran", "every radar is stale")


def _late_host_stop(modes: list[dict]) -> str | None:
    """The reason of a stop for the host's lateness that came before any slowdown, else None."""
    for m in modes:
        if m["mode"] == "REDUCED":
            return None
        if m["mode"] == "STOP":
            return m["reason"] if any(k in m["reason"] for k in LATE_HOST) else None
    return None


def test_the_list_names_every_scenario_and_the_default(capsys):
    assert main(["demo", "--list"]) == 0
    out = capsys.readouterr().out
    for name, s in SCENARIOS.items():
        assert f"{name} " in out and s.title in out
    assert f"{DEFAULT_SCENARIO} " in out and "(default)" in out


def test_an_unknown_scenario_is_bad_usage(capsys):
    assert main(["demo", "--scenario", "juggling"]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'juggling'" in err and "approach_leave" in err


def test_a_bench_rig_is_refused_with_the_reason(capsys):
    assert main(["demo", "--rig", str(REPO / "rigs" / "bench.toml")]) == 2
    assert "emulated rig" in capsys.readouterr().err


def test_a_bad_safety_config_is_refused_naming_the_key(tmp_path, capsys):
    cell = tmp_path / "cell.toml"
    cell.write_text("[human]\napproach_speed_mps = -1.0\n")
    assert main(["demo", "--safety", str(cell)]) == 2
    assert "approach_speed_mps" in capsys.readouterr().err


@pytest.mark.slow
def test_a_whole_demo_run_prints_the_issues_json_and_draws_its_picture(rig, tmp_path):
    if not rig.emulated:
        pytest.skip("the demo runs the emulated rig")
    out = tmp_path / "demo"
    done = subprocess.run([sys.executable, "-m", "hil.cli", "demo", "--scenario", "radar_loss", "--json",
                           "--out", str(out)], capture_output=True, text=True, timeout=180, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        doc = json.loads(done.stdout)
    except json.JSONDecodeError:
        pytest.fail(f"no JSON summary (exit {done.returncode}): " + done.stdout + done.stderr[-2000:])
    modes = [m["mode"] for m in doc["modes"]]
    late = _late_host_stop(doc["modes"])
    if late is None:
        assert done.returncode == 0, done.stdout + done.stderr[-2000:]
        assert modes[-1] == "STOP" and "REDUCED" in modes
    else:
        # Safe, and a FAIL: the 4.5 s scenario ends before UR's 5 s unlock, so its slowdown cannot show
        print(f"radar_loss: the path stopped for its own lateness first ({late}; {machine_load()})")
        assert done.returncode == 1 and modes[-1] == "STOP"
    assert list(doc) == ["scenario", "radars", "frames", "violations", "stop_issued", "fail_safe",
                         "min_separation_m", "stop_latency_ms", "stop_channel", "stop_latency_by_channel_ms", "modes",
                         "productivity", "baseline_violations", "report", "realtime"]
    assert doc["stop_channel"] == "both" and set(doc["stop_latency_by_channel_ms"]) == {"rtde", "can"}
    assert doc["scenario"] == "radar_loss" and doc["radars"] == 6 and doc["violations"] == 0
    assert doc["fail_safe"]          # the stop: a protective stop, or the speed scaled to 0 while its ramp keeps S_p
    assert set(doc["productivity"]) == {"path", "two_field_baseline"}
    assert Path(doc["report"]).read_bytes()[:4] == b"\x89PNG"
    assert "slot 5 (hub port 6): ok" in done.stderr and "validated, sent, sensor started" in done.stderr
    for log in ("decisions.jsonl", "ur_emulator.jsonl", "radar_frames.jsonl", "can.log"):
        assert (out / log).stat().st_size > 0
    assert "CAN safety channel up" in done.stderr
    # ur_rtde's own warnings are counted in one line at the end, not printed one by one
    ur_rtde = [line for line in done.stderr.splitlines() if "RTDEControlInterface:" in line]
    assert all(line.startswith("hil: ur_rtde printed ") for line in ur_rtde) and len(ur_rtde) <= 1, ur_rtde[:3]


def _rig_without_can(tmp_path: Path) -> Path:
    text = (REPO / "rigs" / "emulated.toml").read_text()
    rig = tmp_path / "no_can.toml"
    rig.write_text(text[:text.index("[can]")])
    return rig


def test_the_safety_files_stop_channel_is_not_replaced_by_the_demos_default(tmp_path, capsys, monkeypatch):
    # the rig has no CAN bus: the demo refuses the CAN channel before it starts anything, naming the channel it chose
    monkeypatch.delenv("HIL_STOP_CHANNEL", raising=False)
    monkeypatch.delenv("HIL_SCENARIO_SAFETY", raising=False)
    cell = tmp_path / "cell.toml"
    cell.write_text('[stop]\nchannel = "can"\n')
    argv = ["demo", "--rig", str(_rig_without_can(tmp_path)), "--safety", str(cell), "--out", str(tmp_path / "o")]
    assert main(argv) == 1
    out, err = capsys.readouterr()
    assert f"stop channel can (file {cell})" in out
    assert "the stop channel 'can' needs the rig's [can] section" in err
    monkeypatch.setenv("HIL_STOP_CHANNEL", "both")           # the environment over the file, the option over both
    assert main(argv) == 1
    assert "stop channel both (environment HIL_STOP_CHANNEL)" in capsys.readouterr().out
    assert main([*argv, "--stop-channel", "can"]) == 1
    assert "stop channel can (option --stop-channel)" in capsys.readouterr().out


def test_without_a_setting_the_demo_stops_on_both_channels(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HIL_STOP_CHANNEL", raising=False)
    monkeypatch.delenv("HIL_SCENARIO_SAFETY", raising=False)
    assert main(["demo", "--rig", str(_rig_without_can(tmp_path)), "--out", str(tmp_path / "o")]) == 1
    out, err = capsys.readouterr()
    assert "stop channel both (default of hil demo)" in out and "'both' needs the rig's [can] section" in err


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_status_line_wider_than_the_terminal_is_printed_whole(monkeypatch):
    from hil.commands.demo import _Progress

    monkeypatch.setenv("COLUMNS", "80")
    screen = _Terminal()
    progress = _Progress(screen)
    short = "  t= 1.00 s / 12 s  NORMAL  slider 1.00  nobody  (clear)"
    long = ("  t= 2.00 s / 12 s  REDUCED slider 0.40  person  2.1 m from the base  (separation 1.62 m < S_p 2.45 m at "
            "slider 1.00 + margin 0.10 m: slider 0.40, S_p 1.48 m)")
    progress.status(short)
    progress.status(long)
    progress.done()
    text = screen.getvalue()
    assert "\r" + short.strip().ljust(79) in text
    assert "\n" + long.strip() + "\n" in text        # whole, on a line of its own, never cut at the width


def test_a_silent_step_gets_a_line_saying_what_came_last():
    from hil.commands.demo import _Progress
    from hil.commands.progress import Ticker

    stream = io.StringIO()
    progress = _Progress(stream)
    with Ticker(progress.waiting, every_s=0.2, say=progress.line) as ticker:
        progress.ticker = ticker
        progress.line("robot link up")
        wait_for(lambda: "still going" in stream.getvalue(), 10.0, "a tick")
    lines = stream.getvalue().splitlines()
    assert lines[0].endswith("] robot link up")
    assert "] ... still going, 0 s after: robot link up" in lines[1]
