"""The decision log: written by its thread, read back, replayed to the same decisions; hostile lines refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import InputError
from hil.logfiles import LogLimits, log_parts
from hil.safety.commands import CommandKind, Mode
from hil.safety.decisions import (
    DecisionLog,
    LogSummary,
    dumps,
    iter_log,
    log_header,
    logged_array,
    parse_log,
    read_log,
    replay,
    timeline,
)
from tests.safety.ring import RingDriver, make_supervisor


def person_comes_and_goes(t0: float):
    """Walks up to 1 m behind the robot and back out of the ring's range, seen all the way (the restart interlock
    holds a person who vanishes close by)."""
    def person(t):
        dt = t - t0
        if 1.5 < dt < 2.5:
            return np.array([-1.8 + 0.8 * (dt - 1.5), -0.17, 0.7]), np.array([0.8, 0.0, 0.0])
        if 2.5 <= dt < 5.0:
            return np.array([-1.0 - 2.4 * (dt - 2.5), -0.17, 0.7]), np.array([-2.4, 0.0, 0.0])
        return None
    return person


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A run with start-up, a stop, a radar lost and the resume, logged to a file."""
    path = tmp_path_factory.mktemp("log") / "run.jsonl"
    sup = make_supervisor()
    with DecisionLog(path, log_header(sup)) as log:
        driver = RingDriver(sup)
        driver.person = person_comes_and_goes(driver.t)
        driver.run(8.0)
        driver.silent = {2}
        driver.run(1.0)
        driver.silent = set()
        driver.run(1.5)
        for d in driver.decisions:
            log.write(d, handed_at=d.t + 0.001)
    return path, driver.decisions


def test_every_decision_is_one_line_after_the_header(recorded):
    path, decisions = recorded
    lines = path.read_text().splitlines()
    assert len(lines) == len(decisions) + 1
    header = json.loads(lines[0])
    assert header["kind"] == "header" and header["arm"] == "UR10e" and set(header["radars"]) == set("012345")
    first = json.loads(lines[1])
    assert first["event"] == "start" and first["mode"] == "STOP"


def test_the_log_reads_back_what_was_decided(recorded):
    path, decisions = recorded
    log = read_log(path)
    assert len(log.records) == len(decisions)
    for record, decision in zip(log.records, decisions, strict=True):
        assert record.same_decision(decision)
        assert record.t == decision.t and record.event == decision.event
        assert record.extra["handed_at"] == pytest.approx(decision.t + 0.001)
    modes = {r.mode for r in log.records}
    assert modes == {Mode.STOP, Mode.NORMAL, Mode.REDUCED}
    frame = next(r for r in log.records if r.event == "frame" and r.inputs["persons"])
    points = logged_array(frame.inputs["points"], np.float32, 4)
    assert len(points) > 0 and points.dtype == np.float32


def test_replay_reproduces_every_decision(recorded):
    path, decisions = recorded
    pairs = replay(read_log(path))
    assert len(pairs) == len(decisions)
    for record, again in pairs:
        assert record.same_decision(again), (record.line, record.reason, again.reason)
    stops = [r for r, d in pairs if any(c.kind is CommandKind.PROTECTIVE_STOP for c in d.commands)]
    unlocks = [r for r, d in pairs if any(c.kind is CommandKind.UNLOCK_PROTECTIVE_STOP for c in d.commands)]
    assert stops and unlocks


def test_a_changed_config_replays_to_different_decisions(recorded):
    path, _ = recorded
    log = read_log(path)
    log.header["config"]["distance"]["intrusion_m"] = 0.0
    log.header["config"]["human"]["approach_speed_mps"] = 0.2
    log.header["config"]["human"]["near_approach_speed_mps"] = 0.2
    pairs = replay(log)
    assert not all(record.same_decision(again) for record, again in pairs)


@pytest.mark.parametrize("text, message", [
    ("", "empty"),
    ("{nope\n", ":1: not a JSON line"),
    ("[1, 2]\n", ":1: must be a JSON object"),
    ('{"kind": "decision"}\n', ":1: the first line must be the header"),
    ('{"kind": "header", "version": 2}\n', ":1: version: must be 1, got 2"),
    ('{"kind": "header", "version": 1, "board": "b", "arm": "UR3", "data_baud": 1, "radars": {}, "config": {}}\n',
     ":1: arm: must be one of"),
    ('{"kind": "header", "version": 1, "board": "b", "arm": "UR10", "data_baud": 1, "radars": {"x": {}}, '
     '"config": {}}\n', ":1: radars.x: must map a slot number"),
])
def test_malformed_logs_name_the_line_and_the_rule(text, message):
    with pytest.raises(InputError) as err:
        parse_log(text, "run.jsonl")
    assert str(err.value).startswith("run.jsonl")
    assert message in str(err.value)


HEADER = ('{"kind":"header","version":1,"board":"b","arm":"UR10","data_baud":921600,"radars":{"0":'
          '{"frame_period_s":0.1,"range_resolution_m":0.04,"azimuth_resolution_rad":0.5,'
          '"elevation_resolution_rad":0.5}},"config":{}}')


@pytest.mark.parametrize("record, message", [
    ('{"kind": "note"}', ':2: kind: must be "decision"'),
    ('{"kind": "decision", "t": "soon"}', ":2: t: must be a number, got 'soon'"),
    ('{"kind": "decision", "t": 1, "event": "dance"}', ":2: event: must be one of"),
    ('{"kind": "decision", "t": 1, "event": "tick", "mode": "FAST"}', ":2: mode: must be NORMAL, REDUCED or STOP"),
    ('{"kind": "decision", "t": 1, "event": "tick", "mode": "STOP", "speed_fraction": 2}', ":2: speed_fraction"),
    ('{"kind": "decision", "t": 1, "event": "tick", "mode": "STOP", "speed_fraction": 0, "commands": [{"kind": '
     '"jump"}]}', ":2: commands: each must be"),
    ('{"kind": "decision", "t": 1, "event": "tick", "mode": "STOP", "speed_fraction": 0, "commands": [{"kind": '
     '"demand", "value": "GO"}]}', ":2: commands: a demand's value must be one of RUN, REDUCED, STOP, got 'GO'"),
    ('{"kind": "decision", "t": 1, "event": "tick", "mode": "STOP", "speed_fraction": 0, "commands": [{"kind": '
     '"set_speed_fraction", "value": "STOP"}]}', ":2: commands: value must be a number or null, got 'STOP'"),
    ('{"kind": "decision", "t": 1, "event": "tick", "mode": "STOP", "speed_fraction": true}',
     ":2: speed_fraction: must be a number, got True"),
    ('{"kind": "decision", "t": NaN}', ":2: not a JSON line"),
])
def test_malformed_records_name_the_line_and_the_rule(record, message):
    with pytest.raises(InputError) as err:
        parse_log(HEADER + "\n" + record + "\n", "run.jsonl")
    assert message in str(err.value)


def test_unreadable_files_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_log(tmp_path / "none.jsonl")
    (tmp_path / "bin.jsonl").write_bytes(b"\xff\xfe")
    with pytest.raises(InputError, match=r"bin.jsonl: not UTF-8 text \(byte 0xff at offset 0\)"):
        read_log(tmp_path / "bin.jsonl")


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)
_keys = st.sampled_from(["kind", "t", "event", "mode", "speed_fraction", "commands", "reason", "inputs", "x"])
_records = st.dictionaries(_keys, _json_values | st.sampled_from(["decision", "tick", "STOP", 0.5]), max_size=9)


@settings(max_examples=200)
@given(st.lists(_records, max_size=4), st.text(max_size=40))
def test_hostile_lines_raise_only_input_error(records, noise):
    text = "\n".join([HEADER] + [json.dumps(r) for r in records] + [noise])
    try:
        log = parse_log(text, "hostile.jsonl")
    except InputError as err:
        assert str(err).startswith("hostile.jsonl")
    else:
        assert len(log.records) <= len(records) + 1


@settings(max_examples=100)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_raise_only_input_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("b") / "x.jsonl"
    path.write_bytes(data)
    try:
        read_log(path)
    except InputError:
        pass


def test_the_writer_keeps_going_after_an_unserialisable_record(tmp_path):
    sup = make_supervisor()
    with DecisionLog(tmp_path / "x.jsonl", log_header(sup)) as log:
        d = sup.start(0.0)
        log.write(d, bad=object())
        log.write(d)
    assert isinstance(log.error, TypeError)
    assert log.written == 1
    assert len(read_log(tmp_path / "x.jsonl").records) == 1


@given(st.lists(st.tuples(*[st.floats(-1e6, 1e6, width=32)] * 4), max_size=40))
@settings(max_examples=50)
def test_arrays_are_logged_as_their_exact_bytes(rows):
    points = np.array(rows, dtype=np.float32).reshape(-1, 4)
    logged = json.loads(dumps({"points": points}))["points"]
    np.testing.assert_array_equal(logged_array(logged, np.float32, 4), points)
    np.testing.assert_array_equal(logged_array(points.tolist(), np.float32, 4), points)


@pytest.mark.parametrize("value", [{"dtype": "<f4", "shape": [1, 4], "base64": "not base64!"},
                                   {"dtype": "<f4", "shape": [3, 4], "base64": "AAAA"}, {"shape": [1]}])
def test_a_broken_logged_array_is_a_value_error(value):
    with pytest.raises(ValueError):
        logged_array(value, np.float32, 4)


def test_a_rotated_log_begins_every_part_with_its_header_and_each_part_replays(recorded, tmp_path):
    _, decisions = recorded
    path = tmp_path / "rotating.jsonl"
    sup = make_supervisor()
    with DecisionLog(path, log_header(sup), LogLimits(max_bytes=400_000, keep=50)) as log:
        for d in decisions:
            log.write(d, handed_at=d.t + 0.001)
    parts = log_parts(path)
    assert len(parts) >= 2
    total = 0
    for part in parts:
        contents = read_log(part)
        total += len(contents.records)
        assert contents.header["kind"] == "header"
    assert total == len(decisions)
    first = read_log(parts[0])                 # the first part begins at the start: it replays exactly
    assert all(rec.same_decision(d) for rec, d in replay(first))


@settings(max_examples=100)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_streamed_raise_only_input_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("s") / "x.jsonl"
    path.write_bytes(data)
    try:
        header, records = iter_log(path)
        summary = LogSummary()
        for r in records:
            summary.add(r)
    except InputError as err:
        assert str(err).startswith(str(path))


def test_the_streamed_summary_agrees_with_the_timeline(recorded):
    path, _ = recorded
    header, records = iter_log(path)
    summary = LogSummary()
    for r in records:
        summary.add(r)
    line = timeline(read_log(path))
    assert summary.modes == [(pytest.approx(t), m, why) for t, m, why in line.mode_changes]
    assert summary.stop_count == len(line.stops) and summary.decisions == len(line.t)
