"""CAN logs: the recorder's file decoded back, hostile lines reported and skipped, `hil can log` exit codes."""

from __future__ import annotations

import json
import time

from hypothesis import given, settings, strategies as st

from hil.can.records import decode_log, format_table
from hil.can.srdo import Demand, State, pair

from can_cell import wait_for
from hil.cli import COMMANDS, CommandTree
from hil.commands import can as can_command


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


@settings(max_examples=50, deadline=None)
@given(st.lists(st.one_of(st.text(max_size=60),
                          st.builds(candump, st.floats(0, 1e6, allow_nan=False), st.integers(0, 0x7FF),
                                    st.binary(max_size=8))), max_size=30))
def test_hostile_logs_never_raise(tmp_path_factory, lines):
    f = tmp_path_factory.mktemp("h") / "h.log"
    f.write_text("\n".join(line.replace("\r", " ") for line in lines), encoding="utf-8", errors="replace")
    d = decode_log(f)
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
    assert "missing.log: no such CAN log file" in capsys.readouterr().err


def test_a_recorded_world_decodes_with_its_sdo_nmt_and_heartbeats(cell):
    world, channel, outputs = cell
    time.sleep(0.25)
    channel.gfc()
    time.sleep(0.1)
    assert world.module.fault.name == "GFC" and world.module.outputs == 0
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
