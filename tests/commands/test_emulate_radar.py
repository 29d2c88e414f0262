"""`hil emulate radar` as a user runs it: a subprocess that prints its ports, serves the drivers, obeys SIGINT and
SIGTERM, answers control commands, and refuses bad options with one line and exit 2."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from fixtures.waits import wait_for
from hil.board import PROFILES_DIR
from hil.cli import COMMANDS, main
from hil.radar.console import RadarCli
from hil.radar.reader import FrameReader

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
TIMEOUT_S = 30.0


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hil.cli", "emulate", "radar", *args], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)


def read_json(proc: subprocess.Popen) -> dict:
    line = proc.stdout.readline()
    assert line, f"no output; stderr: {proc.stderr.read()}"
    return json.loads(line)


def stop(proc: subprocess.Popen, sig: int) -> int:
    proc.send_signal(sig)
    try:
        return proc.wait(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_command_is_in_the_hil_tree():
    assert COMMANDS["emulate radar"][0] == "hil.commands.radar_emulate"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_it_prints_one_json_line_per_module_and_exits_0_on_a_signal(sig):
    proc = start("--count", "2", "--scene", "figure_eight")
    try:
        modules = [read_json(proc) for _ in range(2)]
        assert [m["slot"] for m in modules] == [0, 1]
        assert all(m["cli"].startswith("/dev/pts/") and m["data"].startswith("/dev/pts/") for m in modules)
        with RadarCli(modules[1]["cli"], timeout_s=10.0, start_timeout_s=10.0) as cli, \
                FrameReader(modules[1]["data"]) as reader:
            cli.configure(RING_CFG)
            assert reader.get(10.0).frame_number == 1
    finally:
        code = stop(proc, sig)
    assert code == 0
    assert proc.stderr.read() == ""


def test_control_commands_drive_power_faults_and_the_frame_log():
    proc = start("--slots", "0,4", "--control", "--unpowered", "--boot-delay-s", "0.05")
    try:
        assert [read_json(proc) for _ in range(2)] == [{"slot": 0, "cli": None, "data": None},
                                                         {"slot": 4, "cli": None, "data": None}]

        def ask(**request) -> dict:
            proc.stdin.write(json.dumps(request) + "\n")
            proc.stdin.flush()
            return read_json(proc)

        powered = ask(cmd="power", slot=4, on=True)
        assert powered["ok"] and powered["slot"] == 4 and powered["cli"].startswith("/dev/pts/")
        assert ask(cmd="ports") == {"ok": True, "ports": [
            {"slot": 0, "cli": None, "data": None}, {"slot": 4, "cli": powered["cli"], "data": powered["data"]}]}
        time.sleep(0.2)
        with RadarCli(powered["cli"], timeout_s=10.0, start_timeout_s=10.0) as cli, \
                FrameReader(powered["data"]) as reader:
            cli.configure(RING_CFG)
            reader.get(10.0)
            injected = ask(cmd="inject", slot=4, fault="stall", params={"seconds": 0.1})
            assert injected["ok"] and injected["injected"]["name"] == "stall"
            assert injected["injected"]["params"] == {"seconds": 0.1} and injected["injected"]["where"] == "radar module 4"
            assert ask(cmd="clear", slot=4) == {"ok": True}
            # a frame is logged once its last byte is written: the reader may have it first
            frames = wait_for(lambda: ask(cmd="frames", slot=4, last=1)["frames"], TIMEOUT_S, "the frame log")
            assert len(frames) == 1 and frames[0]["slot"] == 4 and frames[0]["last_byte_s"] > 0
        assert ask(cmd="inject", slot=4, fault="explode")["kind"] == "input"
        assert ask(cmd="power", slot=7, on=True)["ok"] is False
        assert ask(cmd="warp")["error"].startswith("unknown command 'warp'")
        proc.stdin.write("{not json\n")
        proc.stdin.flush()
        assert read_json(proc)["kind"] == "input"
        assert ask(cmd="pose", matrix=[[1, 0], [0, 1]])["ok"] is False
        assert ask(cmd="quit") == {"ok": True, "quit": True}
        assert proc.wait(timeout=TIMEOUT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_end_of_stdin_ends_a_controlled_emulator_cleanly():
    proc = start("--count", "1", "--control")
    try:
        read_json(proc)
        proc.stdin.close()
        assert proc.wait(timeout=TIMEOUT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("args, message", [
    (["--count", "0"], "--count 0"),
    (["--slots", "1,1"], "each slot once"),
    (["--slots", "a"], "slot numbers"),
    (["--scene", "moon"], "unknown scene 'moon'"),
    (["--replay", "/nonexistent/rec.cap"], "rec.cap"),
    (["--flange-pose", "[[1]]"], "4x4"),
    (["--pose-rtde", "127.0.0.1:1"], "--pose-rtde 127.0.0.1:1: "),       # no controller listens there
    (["--frame-log", "/nonexistent/frames.jsonl"], "/nonexistent/frames.jsonl: no such file"),
])
def test_bad_options_give_one_line_and_exit_2(args, message, capsys):
    assert main(["emulate", "radar", *args]) == 2       # in this process: the subprocess tests above run the rest
    out, err = capsys.readouterr()
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert out == ""
