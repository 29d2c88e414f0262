"""`hil safety config` and `hil safety log`: output, JSON shape, exit codes."""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest

from hil.cli import main
from hil.safety.decisions import DecisionLog, log_header
from tests.safety.ring import RingDriver, make_supervisor


@pytest.fixture(scope="module")
def log_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("safety") / "run.jsonl"
    sup = make_supervisor()
    driver = RingDriver(sup)
    def person(t):                      # stands 0.5 s at 1.8 m, then walks out of range, seen all the way
        if 1001.5 < t < 1002.0:
            return np.array([-1.8, -0.17, 0.7]), np.zeros(3)
        if 1002.0 <= t < 1004.0:
            return np.array([-1.8 - 2.4 * (t - 1002.0), -0.17, 0.7]), np.array([-2.4, 0.0, 0.0])
        return None
    driver.person = person
    driver.run(8.0)
    with DecisionLog(path, log_header(sup)) as log:
        for d in driver.decisions:
            log.write(d, latency_s=0.002) if d.event == "frame" else log.write(d)
    return path


def test_config_shows_values_and_protective_distances(capsys):
    assert main(["safety", "config"]) == 0
    out = capsys.readouterr().out
    assert "default.toml" in out and "[human]" in out and "approach_speed_mps" in out
    assert "S_p for a person walking" in out


def test_config_json_over_a_user_file(tmp_path, capsys):
    path = tmp_path / "cell.toml"
    path.write_text("[distance]\nintrusion_m = 0.2\n")
    assert main(["safety", "config", "--json", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config"]["distance"]["intrusion_m"] == 0.2
    rows = doc["protective_distance"]
    assert [r["range_m"] for r in rows] == [1.0, 2.0, 3.0]
    assert all(r["s_p_slowest_m"] < r["s_p_full_speed_m"] for r in rows)


def test_a_bad_config_is_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "cell.toml"
    path.write_text("[distance]\nintrusion = 0.2\n")
    assert main(["safety", "config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"hil: {path}: distance.intrusion: is not a known key"


def test_log_summary(log_file, capsys):
    assert main(["safety", "log", str(log_file)]) == 0
    out = capsys.readouterr().out
    assert "mode changes:" in out and "protective stops: 1" in out and "closest approach against S_p" in out
    assert "frame latency" in out


def test_log_json_and_replay(log_file, capsys):
    assert main(["safety", "log", "--json", "--replay", str(log_file)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [m["mode"] for m in doc["modes"]] == ["STOP", "NORMAL", "STOP", "NORMAL"]
    assert len(doc["stops"]) == 1 and len(doc["unlocks"]) == 1
    assert doc["replay"]["differing"] == 0
    assert doc["latency_ms"]["p50"] == pytest.approx(2.0)
    assert doc["closest_approach"]["separation_m"] < doc["closest_approach"]["s_p_m"]


def test_a_tampered_log_fails_the_replay(log_file, tmp_path, capsys):
    lines = log_file.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"protective_stop"' in line)
    record = json.loads(lines[k])
    record["commands"] = [c for c in record["commands"] if c["kind"] != "protective_stop"]
    lines[k] = json.dumps(record)
    tampered = tmp_path / "tampered.jsonl"
    tampered.write_text("\n".join(lines) + "\n")
    assert main(["safety", "log", "--replay", str(tampered)]) == 1
    assert f"first at line {k + 1}" in capsys.readouterr().out


def test_a_malformed_log_is_exit_2(tmp_path, capsys):
    path = tmp_path / "x.jsonl"
    path.write_text("not json\n")
    assert main(["safety", "log", str(path)]) == 2
    assert capsys.readouterr().err.startswith(f"hil: {path}:1: not a JSON line")


def test_config_says_where_each_value_came_from(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HIL_STOP_CHANNEL", raising=False)
    monkeypatch.delenv("HIL_SCENARIO_SAFETY", raising=False)
    path = tmp_path / "cell.toml"
    path.write_text('[distance]\nintrusion_m = 0.2\n[stop]\nchannel = "can"\n')
    assert main(["safety", "config", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert f"  intrusion_m                0.2          file {path}" in lines
    assert f'  channel                    "can"        file {path}' in lines
    assert "  robot_uncertainty_m        0.05         default" in lines
    monkeypatch.setenv("HIL_STOP_CHANNEL", "both")
    assert main(["safety", "config", "--json", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config"]["stop"]["channel"] == "both"
    assert doc["sources"]["stop.channel"] == "environment HIL_STOP_CHANNEL"
    assert doc["sources"]["distance.intrusion_m"] == f"file {path}"
    assert main(["safety", "config", "--json", "--stop-channel", "rtde", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc["config"]["stop"]["channel"], doc["sources"]["stop.channel"]) == ("rtde", "option --stop-channel")


def test_the_environments_safety_file_is_named_as_the_source(tmp_path, capsys, monkeypatch):
    path = tmp_path / "directed.toml"
    path.write_text('[tracking]\nv_h_mode = "directed"\n')
    monkeypatch.setenv("HIL_SCENARIO_SAFETY", str(path))
    monkeypatch.setenv("HIL_STOP_CHANNEL", "sideways")
    assert main(["safety", "config"]) == 2
    assert capsys.readouterr().err.strip() == ("hil: environment HIL_STOP_CHANNEL: stop.channel: must be rtde, can or "
                                               "both, got 'sideways'")
    monkeypatch.delenv("HIL_STOP_CHANNEL")
    assert main(["safety", "config", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["sources"]["tracking.v_h_mode"] == f"environment HIL_SCENARIO_SAFETY ({path})"


def _peak_bytes(args: list[str], capsys) -> tuple[int, str]:
    """The peak memory of one command, and what it printed."""
    tracemalloc.start()
    try:
        assert main(args) == 0
        return tracemalloc.get_traced_memory()[1], capsys.readouterr().out
    finally:
        tracemalloc.stop()


def test_a_long_log_is_summarised_and_replayed_in_the_memory_of_a_short_one(log_file, tmp_path, capsys):
    """One pass, bounded state: a log eight times as long costs no more memory to summarise and replay."""
    lines = log_file.read_text().splitlines(keepends=True)
    long_log = tmp_path / "long.jsonl"
    long_log.write_text(lines[0] + "".join(lines[1:]) * 8)
    _peak_bytes(["safety", "log", "--json", str(log_file)], capsys)        # imports and caches warmed up
    short, _ = _peak_bytes(["safety", "log", "--json", "--replay", str(log_file)], capsys)
    long, out = _peak_bytes(["safety", "log", "--json", str(long_log)], capsys)
    assert long < 1.5 * short, f"peak {long / 1e6:.1f} MB for the long log, {short / 1e6:.1f} MB for the short"
    doc = json.loads(out)
    assert doc["stop_count"] == 8 and doc["decisions"] == 8 * (len(lines) - 1)
