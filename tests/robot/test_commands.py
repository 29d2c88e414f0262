import json
import subprocess
import sys

from hil.robot.emulator.process import free_loopback_host


def hil(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "hil.cli", *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def test_emulate_ur_says_where_it_listens_and_stops_with_its_stdin():
    host = free_loopback_host()
    proc = hil("emulate", "ur", "--host", host, "--series", "cb3", "--control")
    try:
        listening = json.loads(proc.stdout.readline())
        assert listening["event"] == "listening" and listening["host"] == host
        assert listening["frequency_hz"] == 125.0 and listening["ports"]["rtde"] == 30004
        proc.stdin.write('{"id": 1, "op": "state"}\n{"id": 2, "op": "no_such_op"}\n')
        proc.stdin.flush()
        state, refused = json.loads(proc.stdout.readline()), json.loads(proc.stdout.readline())
        assert state["ok"] and state["result"]["safety_mode"] == 1
        assert not refused["ok"] and "no_such_op" in refused["error"]
        proc.stdin.close()
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_taken_address_is_one_clear_line_and_exit_2():
    host = free_loopback_host()
    first = hil("emulate", "ur", "--host", host, "--control")
    try:
        first.stdout.readline()
        second = hil("emulate", "ur", "--host", host)
        out, err = second.communicate(timeout=20)
        assert second.returncode == 2         # bad usage, as hil lab serve on a taken port
        assert err.count("\n") == 1 and host in err and "in use" in err
    finally:
        first.kill()
        first.wait()


def test_a_bad_host_is_bad_usage():
    proc = hil("emulate", "ur", "--host", "not-an-address")
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 2 and "--host" in err
