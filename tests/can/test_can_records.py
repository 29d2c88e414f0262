"""CAN logs: the recorder's file decoded back, hostile lines reported and skipped, a healthy run's start-up and
teardown no fault while faults in its middle are, `hil can log` exit codes."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fixtures.waits import wait_for
from hil.can.records import decode_log, format_table
from hil.can.srdo import Demand, Fault, Outputs, State, Status, StatusFlags, pair
from hil.cli import COMMANDS, CommandTree
from hil.commands import can as can_command
from hil.errors import InputError


def main(argv):
    """`hil` with only the `can` commands registered (the same dispatch and error mapping as hil.cli)."""
    tree = CommandTree("hil", "test", COMMANDS)
    can_command.register(tree)
    return tree.main(argv)

P_IDS = (0x101, 0x102)


def candump(t: float, cob: int, data: bytes) -> str:
    return f"({t:.6f}) can0 {cob:03X}#{data.hex().upper()} R"


def stream(n: int, start: int = 0, t0: float = 100.0) -> list[str]:
    lines = []
    for k in range(n):
        for cob, data in pair(P_IDS, Demand(State.RUN, (start + k) & 0xFF, 16, 1).payload()):
            lines.append(candump(t0 + k * 0.02 + (0.0002 if cob == 0x102 else 0), cob, data))
    return lines


def test_a_clean_stream_shows_no_fault(tmp_path):
    f = tmp_path / "ok.log"
    f.write_text("\n".join(stream(20)) + "\n")
    d = decode_log(f)
    assert d.faults == [] and d.counts() == {"demand": 20, "demand-inverted": 20}
    assert "demand RUN counter 19 to node 16 from 1" in format_table(d)


def test_faults_in_a_log_are_named_and_a_bad_line_is_skipped(tmp_path):
    lines = stream(5) + ["garbage here", "(100.2) can0 101#ZZ"] + stream(3, start=4, t0=100.1) + stream(2, 20, 100.18)
    lines += stream(2, 22, 101.0)
    f = tmp_path / "faulty.log"
    f.write_text("\n".join(lines) + "\n")
    d = decode_log(f)
    kinds = [x["fault"] for x in d.faults]
    assert kinds == ["REPETITION", "SEQUENCE", "SCT"]
    assert len(d.unreadable) == 2 and "faulty.log:11: not a candump line" in d.unreadable[0]
    assert d.counts()["demand"] == 12                # the stream goes on after the damaged lines


@settings(max_examples=50)
@given(st.lists(st.one_of(st.text(max_size=60),
                          st.builds(candump, st.floats(0, 1e6, allow_nan=False), st.integers(0, 0x7FF),
                                    st.binary(max_size=8))), max_size=30))
def test_hostile_logs_never_raise(tmp_path_factory, lines):
    f = tmp_path_factory.mktemp("h") / "h.log"
    f.write_text("\n".join(line.replace("\r", " ") for line in lines), encoding="utf-8", errors="replace")
    try:
        d = decode_log(f)
    except InputError as err:                       # no frame at all: one line for the user
        assert "h.log" in str(err) and "\n" not in str(err)
        return
    format_table(d)
    json.dumps(d.as_json())


def test_hil_can_log_exit_codes_and_json(tmp_path, capsys):
    ok = tmp_path / "ok.log"
    ok.write_text("\n".join(stream(5)) + "\n")
    assert main(["can", "log", str(ok)]) == 0
    bad = tmp_path / "bad.log"
    bad.write_text("\n".join(stream(3) + stream(3)) + "\n")
    assert main(["can", "log", "--json", str(bad)]) == 1
    doc = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert doc["counts"]["demand"] == 6 and any(f["fault"] == "SEQUENCE" for f in doc["faults"])
    assert main(["can", "log", str(tmp_path / "missing.log")]) == 2
    assert "missing.log: no such file" in capsys.readouterr().err


def test_a_recorded_world_decodes_with_its_sdo_nmt_and_heartbeats(cell):
    world, channel, outputs = cell
    time.sleep(0.25)                                   # a few heartbeats (100 ms) into the log
    channel.gfc()
    wait_for(lambda: world.module.fault.name == "GFC" and world.module.outputs == 0, 5.0, "the GFC's safe state")
    world.recorder.close()
    d = decode_log(world.recorder.path)
    counts = d.counts()
    assert counts["heartbeat"] >= 2 and counts["nmt"] == 1 and counts["gfc"] == 1 and counts["sdo"] >= 20
    text = format_table(d)
    assert "NMT start node 16" in text and "SDO upload response = 0xE55 0x1018sub1 node 16" in text
    assert "heartbeat node 16: operational" in text
    world.recorder = None


def test_the_host_sees_a_module_reset(cell):
    world, channel, outputs = cell
    boots = channel.module.boot_ups
    world.inject("module_reset")
    end = time.monotonic() + 2.0
    while channel.module.boot_ups == boots and time.monotonic() < end:
        time.sleep(0.01)
    assert channel.module.boot_ups > boots and channel.module.nmt_state in (0x00, 0x7F)
    assert world.module.outputs == 0 and world.module.latched and not world.module.operational
    channel.recover()                                  # NMT start and the reset request: RUN again
    wait_for(lambda: world.module.outputs == 0xF and not world.module.latched, 10.0, "the module back in RUN")


#: A healthy run as the emulated world records it at the default rig's timing (SCT 200 ms, SRVT 80 ms, read by the
#: host over SDO at bring-up): boot-up (twice, with no heartbeat between), PRE-OPERATIONAL, SDO, NMT start, STOP
#: with the reset request until the module's latch clears, RUN, STOP, then the host goes away and the module's SCT
#: runs out while the recorder still listens.
HEALTHY = Path(__file__).parent / "logs" / "healthy_run.log"


def _stamp(line: str) -> float:
    return float(line[1:line.index(")")])


def _healthy() -> tuple[list[str], float, float]:
    """The healthy log's lines, when the module first reported its latch clear, and its last demand frame."""
    lines = HEALTHY.read_text().splitlines()
    d = decode_log(HEALTHY)
    clear = next(r.t for r in d.records if r.kind == "status-inverted" and "fault NONE" in r.text)
    last_demand = max(r.t for r in d.records if r.kind.startswith("demand"))
    return lines, clear, last_demand


def _with(lines: list[str], extra: list[str]) -> list[str]:
    return sorted(lines + extra, key=_stamp)


def _status_pair(t: float, fault: Fault) -> list[str]:
    status = Status(Outputs(0), State.STOP, 0, fault, 0x42, 16, StatusFlags.LATCHED | StatusFlags.OPERATIONAL)
    return [candump(t + k * 0.0003, cob, data) for k, (cob, data) in enumerate(pair((0x103, 0x104), status.payload()))]


def test_a_healthy_run_is_no_fault_its_start_up_and_teardown_are_notes(capsys):
    d = decode_log(HEALTHY)
    assert d.faults == [], d.faults
    assert d.timing["sct_ms"] == 200 and d.timing["srvt_ms"] == 80 and "SDO answers" in d.timing["from"]
    phases = [(n["note"], n["detail"].split(":")[0]) for n in d.notes]
    assert phases[:3] == [("start-up", "node 16 booted"), ("start-up", "node 16 booted again, with no heartbeat "
                                                                          "between"), ("start-up", "module")]
    assert ("teardown", "module") in phases and "module:SCT" in d.notes[-1]["detail"]
    assert main(["can", "log", str(HEALTHY)]) == 0
    out = capsys.readouterr().out
    assert "faults: 0" in out and "SCT 200 ms, SRVT 80 ms" in out


def _shifted(line: str, after: float, by_s: float) -> str:
    t = _stamp(line)
    return line if t < after else f"({t + by_s:.6f}){line[line.index(')') + 1:]}"


def test_gaps_are_judged_with_the_sct_the_module_gave(tmp_path):
    """The bus goes quiet in the middle of the run: a gap of 120 ms more than the refresh is within the module's
    SCT of 200 ms (not the default 50 ms); 300 ms more is not."""
    lines, clear, end = _healthy()
    mid = (clear + end) / 2
    for gap_s, faults in ((0.12, []), (0.3, ["SCT"])):
        f = tmp_path / f"gap{gap_s}.log"
        f.write_text("\n".join(_shifted(x, mid, gap_s) for x in lines) + "\n")
        assert [x["fault"] for x in decode_log(f).faults] == faults


@pytest.mark.parametrize("extra, expected", [
    pytest.param(lambda t: [candump(t, 0x710, b"\x00")], ["boot-up"], id="a boot-up"),
    pytest.param(lambda t: [candump(t, 0x000, b"\x81\x10"), candump(t + 0.001, 0x710, b"\x00")], ["boot-up"],
                 id="an NMT reset and its boot-up"),
    pytest.param(lambda t: _status_pair(t, Fault.SCT), ["module:SCT"], id="the module reporting SCT"),
    pytest.param(lambda t: _status_pair(t, Fault.NMT), ["module:NMT"], id="the module reporting NMT"),
    pytest.param(lambda t: [candump(t, 0x001, b"")], ["GFC"], id="a GFC"),
])
def test_a_fault_in_the_middle_of_a_healthy_run_is_a_fault(tmp_path, extra, expected):
    lines, clear, end = _healthy()
    mid = next(_stamp(x) for x in lines if " 104#" in x and _stamp(x) > (clear + end) / 2)   # no pair half-way
    f = tmp_path / "mid.log"
    f.write_text("\n".join(_with(lines, extra(mid + 0.0001))) + "\n")
    assert [x["fault"] for x in decode_log(f).faults] == expected
    assert main(["can", "log", str(f)]) == 1


def test_a_node_stopped_or_reset_at_the_end_is_teardown(tmp_path):
    lines, clear, end = _healthy()
    t = _stamp(lines[-1]) + 0.01
    for command in (b"\x02\x10", b"\x81\x10", b"\x81\x00"):
        tail = [candump(t, 0x000, command)]
        if command[0] == 0x81:
            tail += [candump(t + 0.001, 0x710, b"\x00"), candump(t + 0.002, 0x710, b"\x7f")]
        f = tmp_path / f"end{command.hex()}.log"
        f.write_text("\n".join(lines + tail) + "\n")
        d = decode_log(f)
        assert d.faults == [], (command, d.faults)


def test_a_module_that_never_clears_its_latch_is_no_run(tmp_path):
    lines, clear, end = _healthy()
    f = tmp_path / "latched.log"
    f.write_text("\n".join(x for x in lines if _stamp(x) < clear - 0.0003) + "\n")
    assert [x["fault"] for x in decode_log(f).faults] == ["no-run"]


@pytest.mark.parametrize("name, content", [
    ("random.log", bytes(range(256)) * 8),
    ("text.log", b"hello\nworld\n"),
    ("empty.log", b""),
    ("blank.log", b"\n  \n"),
    ("text.asc", b"hello\nworld\n"),
    ("text.csv", b"hello\n"),
    ("random.blf", bytes(range(256)) * 8),
    ("random.bin", bytes(range(256)) * 8),
])
def test_hil_can_log_refuses_a_file_that_is_not_a_can_log(tmp_path, capsys, name, content):
    f = tmp_path / name
    f.write_bytes(content)
    assert main(["can", "log", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert name in err and len(err.splitlines()) == 1, err


def test_a_recorded_healthy_run_decodes_with_no_fault_and_one_boot_up(cell):
    """The emulated world's own record of a run: bring-up, RUN, STOP, the host gone and the module's SCT run out."""
    world, channel, outputs = cell
    channel.demand(State.STOP)
    wait_for(lambda: world.module.outputs == 0, 10.0, "the outputs low after STOP")
    channel.close()
    wait_for(lambda: world.module.fault is Fault.SCT, 10.0, "the module's SCT once the host left")
    world.recorder.close()
    d = decode_log(world.recorder.path)
    world.recorder = None
    assert d.faults == [], d.faults
    assert [r.data for r in d.records if r.kind == "heartbeat"][:2] == ["00", "7f"]
    assert sum(1 for r in d.records if r.kind == "heartbeat" and r.data == "00") == 1


def test_hil_can_log_summary_leaves_out_the_frames_and_keeps_the_rest(capsys):
    assert main(["can", "log", str(HEALTHY)]) == 0
    full = capsys.readouterr().out.splitlines()
    assert main(["can", "log", "--summary", str(HEALTHY)]) == 0
    short = capsys.readouterr().out.splitlines()
    frames = int(full[0].split(": ")[1].split()[0])         # the header, the channel, a line per frame, the rest
    assert short[:2] == full[:2] and short[3:] == full[2 + frames:] and len(short) == len(full) - frames + 1
    assert short[2] == "frames over 0.983 s (--summary: each frame left out)"
    assert main(["can", "log", "--summary", "--json", str(HEALTHY)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "records" not in doc and doc["counts"]["heartbeat"] > 0 and doc["faults"] == []
