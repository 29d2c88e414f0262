"""`hil rig boot` on the emulated rig: the JSON the issue gives, progress lines, exit codes."""

import io
import itertools
import json
import subprocess
import sys
from pathlib import Path

import pytest

from fixtures.waits import wait_for
from hil.cli import main
from hil.rig import BENCH_RIG, DEFAULT_RIG

#: Each test boots the emulated ring through the command: not in test-fast
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def quick_rig(tmp_path: Path) -> Path:
    """The default emulated rig with shorter emulation delays and timeouts."""
    text = DEFAULT_RIG.read_text()
    text = (text.replace("enumeration_delay_s = 0.15", "enumeration_delay_s = 0.05")
                .replace("boot_delay_s = 0.25", "boot_delay_s = 0.1")
                .replace("banner_timeout_s = 2.0", "banner_timeout_s = 1.0")
                .replace("dwell_s = 0.05", "dwell_s = 0.02"))
    path = tmp_path / "quick.toml"
    path.write_text(text)
    return path


def test_rig_boot_json_reports_every_slot_ok_and_exits_0(capsys, pytestconfig):
    if pytestconfig.getoption("--hw"):
        pytest.skip("boots the default emulated rig")
    assert main(["rig", "boot", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [s["slot"] for s in out["slots"]] == list(range(6))
    for s in out["slots"]:
        assert s["state"] == "ok" and s["hub_port"] == s["slot"] + 1
        assert s["cli"].startswith("/dev/pts/") and s["data"].startswith("/dev/pts/") and s["serial"]
        assert 0 <= s["powered_t"] < s["enumerated_t"] < out["boot_s"]
    assert [(e["slot"], e["on"]) for e in out["power_events"]] == [(k, True) for k in range(6)]


def test_a_failed_slot_is_reported_and_the_exit_code_is_1(capsys, quick_rig):
    assert main(["rig", "boot", "--rig", str(quick_rig), "--json", "--fail-slot", "3", "--retries", "0"]) == 1
    out = json.loads(capsys.readouterr().out)
    states = {s["slot"]: s["state"] for s in out["slots"]}
    assert states.pop(3) == "no-banner" and set(states.values()) == {"ok"}
    last = out["power_events"][-1]
    assert (last["slot"], last["on"]) == (5, True)
    assert any(e["slot"] == 3 and not e["on"] for e in out["power_events"])


def test_progress_lines_name_each_slot_and_end_with_a_summary(capsys, quick_rig):
    assert main(["rig", "boot", "--rig", str(quick_rig), "--fail-slot", "0", "--retries", "1"]) == 1
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == 7
    assert lines[0].startswith("slot 0 (hub port 1): no-banner: no banner within 1 s")
    assert all(line.startswith(f"slot {k} (hub port {k + 1}): ok") for k, line in enumerate(lines[1:6], start=1))
    assert lines[-1].startswith("5/6 slots ok in ")
    # the power-cycle between the two attempts is said on stderr as it starts
    retry = [line for line in err.splitlines() if "power-cycling" in line]
    assert retry == ["hil: slot 0: no-banner: no banner within 1 s of enumeration and no answer to `version` "
                     "(nothing received); power-cycling it, attempt 2 of 2"]


def test_a_ticker_speaks_after_each_silence_saying_what_is_waited_for_then():
    from hil.commands.progress import Ticker

    stream, asked = io.StringIO(), itertools.count(1)
    with Ticker(lambda: f"waiting {next(asked)}", every_s=0.2, stream=stream):
        wait_for(lambda: stream.getvalue().count("\n") >= 2, 10.0, "two ticks")
    assert stream.getvalue().startswith("hil: waiting 1\nhil: waiting 2\n")


@pytest.mark.parametrize("argv, message", [
    (["--fail-slot", "9"], "--fail-slot 9: the board has slots 0..5"),
    (["--retries", "-1"], "--retries: must be 0 or more"),
    (["--rig", str(BENCH_RIG), "--fail-slot", "1"], "--fail-slot needs an emulated rig"),
    (["--rig", "/nonexistent/rig.toml"], "/nonexistent/rig.toml: no such file"),
])
def test_bad_usage_is_one_line_and_exit_2(capsys, argv, message):
    assert main(["rig", "boot", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_the_installed_command_runs_as_a_process(quick_rig):
    done = subprocess.run([sys.executable, "-m", "hil.cli", "rig", "boot", "--rig", str(quick_rig)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].startswith("6/6 slots ok in ")
