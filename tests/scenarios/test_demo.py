"""`hil demo`: the list, bad usage, and one whole run as `make demo` runs it, with `--json` and the picture."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fixtures.waits import machine_load, wait_for
from hil.cli import main
from hil.scenarios.catalog import DEFAULT_SCENARIO, SCENARIOS

REPO = Path(__file__).resolve().parents[2]
#: The stops a busy host's lateness makes (the path's own deadline, a stale robot state, every radar stale, and in
#: radar_loss, whose fault takes slot 1 only, a neighbour of it lost too: the radar emulator's frames came over 1.5
#: periods apart, seen when this test's world and the world test group's shared the two cores)
LATE_HOST = ("robot state stale", "the path overran", "every radar is stale", "adjacent radars lost")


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


@pytest.mark.parametrize(("argv", "says"), [
    (["--runs", "3"], "--runs goes with --catalog"),
    (["--catalog", "--runs", "0"], "--runs must be 1 or more"),
    (["--scenario", "standing", "--scenario", "walk_away"], "several go with --catalog"),
    (["--catalog", "--mcap", "run.mcap"], "not with --catalog"),
    (["--catalog", "--scenario", "juggling"], "unknown scenario 'juggling'"),
])
def test_a_catalog_option_out_of_place_is_bad_usage_before_anything_starts(argv, says, capsys):
    assert main(["demo", *argv]) == 2
    assert says in capsys.readouterr().err


def test_a_bench_rig_is_refused_with_the_reason(capsys):
    assert main(["demo", "--rig", str(REPO / "rigs" / "bench.toml")]) == 2
    assert "emulated rig" in capsys.readouterr().err


def test_a_bad_safety_config_is_refused_naming_the_key(tmp_path, capsys):
    cell = tmp_path / "cell.toml"
    cell.write_text("[human]\napproach_speed_mps = -1.0\n")
    assert main(["demo", "--safety", str(cell)]) == 2
    assert "approach_speed_mps" in capsys.readouterr().err


def test_an_mcap_where_no_folder_can_be_made_is_refused_before_the_run(capsys):
    assert main(["demo", "--mcap", "/proc/no-such-process/run.mcap"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["hil: /proc/no-such-process: --mcap: cannot make the directory: No such file or directory"]


@pytest.mark.slow
@pytest.mark.xdist_group("world")    # a whole world of its own (real-time emulators): one world at a time
def test_a_whole_demo_run_prints_the_issues_json_and_draws_its_picture(rig, tmp_path):
    if not rig.emulated:
        pytest.skip("the demo runs the emulated rig")
    out = tmp_path / "demo"
    done = subprocess.run([sys.executable, "-m", "hil.cli", "demo", "--scenario", "radar_loss", "--json",
                           "--out", str(out), "--mcap", str(tmp_path / "ros" / "radar_loss.mcap")], capture_output=True,
                          text=True, timeout=180, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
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
                         "productivity", "baseline_violations", "scanners", "report", "realtime"]
    assert doc["stop_channel"] == "both" and set(doc["stop_latency_by_channel_ms"]) == {"rtde", "can"}
    assert doc["scenario"] == "radar_loss" and doc["radars"] == 6 and doc["violations"] == 0
    assert doc["fail_safe"]          # the stop: a protective stop, or the speed scaled to 0 while its ramp keeps S_p
    assert set(doc["productivity"]) == {"path", "fair_scanner", "two_field_baseline"}
    assert Path(doc["report"]).read_bytes()[:4] == b"\x89PNG"
    assert "slot 5 (hub port 6): ok" in done.stderr and "validated, sent, sensor started" in done.stderr
    for log in ("decisions.jsonl", "ur_emulator.jsonl", "radar_frames.jsonl", "can.log"):
        assert (out / log).stat().st_size > 0
    assert "CAN safety channel up" in done.stderr
    assert f"ROS 2 recording {tmp_path / 'ros' / 'radar_loss.mcap'}: " in done.stderr     # its folder made
    _check_the_runs_recording(tmp_path / "ros" / "radar_loss.mcap", out / "decisions.jsonl")
    # ur_rtde's own warnings are counted in one line at the end, not printed one by one
    ur_rtde = [line for line in done.stderr.splitlines() if "RTDEControlInterface:" in line]
    assert all(line.startswith("hil: ur_rtde printed ") for line in ur_rtde) and len(ur_rtde) <= 1, ur_rtde[:3]


TOPIC_TYPES = {"/tf": "tf2_msgs/msg/TFMessage", "/joint_states": "sensor_msgs/msg/JointState",
               "/arm/capsules": "visualization_msgs/msg/MarkerArray",
               "/person/truth": "visualization_msgs/msg/MarkerArray",
               "/safety/s_p": "visualization_msgs/msg/MarkerArray", "/safety/mode": "std_msgs/msg/String",
               "/safety/decisions": "diagnostic_msgs/msg/DiagnosticStatus",
               **{f"/radar_{k}/points": "sensor_msgs/msg/PointCloud2" for k in range(6)}}


def _check_the_runs_recording(path: Path, decision_log: Path) -> None:
    """The demo's MCAP as the mcap library reads it: every topic with its type; as many clouds and decisions as the
    decision log holds in the scenario's window, each cloud the logged frame's points; and the clouds, placed in
    the base frame by the recording's own TF tree, on the scene's true person."""
    from mcap.reader import make_reader

    from hil.radar.cloud import cloud
    from hil.radar.frames import Frame
    from hil.recordings.messages import cloud_points
    from hil.safety.decisions import logged_array, read_log
    from hil.scenes.catalog import make_scene
    from tests.recordings.readback import chain, read_back

    with open(path, "rb") as f:
        meta = next(m.metadata for m in make_reader(f).iter_metadata() if m.name == "hil")
    t0 = float(meta["t0_monotonic_s"])
    back = read_back(path)
    assert {topic: reads[0].type for topic, reads in back.items()} == TOPIC_TYPES
    last = back["/safety/decisions"][-1].log_time_s
    records = [r for r in read_log(decision_log).records if 0.0 <= r.t - t0 <= last + 1e-6]
    assert len(records) == len(back["/safety/decisions"]) and len(back["/tf"]) == len(back["/joint_states"]) > 400
    for k in range(6):
        frames = [r for r in records if r.event == "frame" and r.inputs["slot"] == k]
        clouds = back[f"/radar_{k}/points"]
        assert len(frames) == len(clouds) > 0
        for r, c in zip(frames, clouds, strict=True):
            frame = Frame(0, points=logged_array(r.inputs["points"], np.float32, 4),
                          side_info=logged_array(r.inputs["side_info"], np.int16, 2))
            assert np.array_equal(cloud_points(c.message), cloud(frame).astype(np.float32), equal_nan=True)
    scene = make_scene(meta["scene"], t0=0.0)
    tf_times = np.array([r.log_time_s for r in back["/tf"]])
    gaps: list[float] = []
    for k in range(6):
        for c in back[f"/radar_{k}/points"]:
            points = cloud_points(c.message)
            if len(points) < 5:
                continue
            stamp = c.message.header.stamp.sec + c.message.header.stamp.nanosec / 1e9     # the scene it shows
            tf = back["/tf"][min(int(np.searchsorted(tf_times, stamp)), len(tf_times) - 1)]
            m = chain(tf.message.transforms, f"radar_{k}", "base")
            people = scene.people_at(stamp)
            if not any(_in_view(p.centre - m[:3, 3], m[:3, 1]) for p in people):
                continue
            in_base = points[:, :3] @ m[:3, :3].T + m[:3, 3]
            gap = np.min([p.distance_to(in_base) for p in people], axis=0)
            gaps.append(float(np.percentile(gap, 25)))
    # a typical cloud lies on the body (a few cm: the radar's cells); a wrong transform puts it a metre off. The
    # realistic sensor's clouds also carry clutter, leakage and mirror images (often as many points as the body's),
    # so each cloud's lower quartile is what lies on the body
    assert len(gaps) > 20 and float(np.median(gaps)) < 0.15, f"median gap {np.median(gaps):.2f} m, {len(gaps)} clouds"


def _in_view(offset: np.ndarray, boresight: np.ndarray) -> bool:
    """Whether a person `offset` from a module stands in its view: within 65° of boresight and the path's 6 m."""
    distance = float(np.linalg.norm(offset))
    return distance < 6.0 and float(offset @ boresight) > distance * np.cos(np.radians(65.0))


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
