"""Stop latency from the three logs: a protective stop, a stop by the slider and a STOP on CAN, each matched to its own
arrival."""

from __future__ import annotations

import json

import pytest

from hil.scenarios.latency import (
    PROTECTIVE,
    SAFEGUARD,
    SLIDER,
    by_channel_ms,
    first_arrivals,
    stop_latencies,
    summary_ms,
)


def write_lines(path, records) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def frame_decision(t: float, slot: int, number: int, arrival: float, commands: list[dict]) -> dict:
    return {"kind": "decision", "t": t, "event": "frame", "mode": "STOP", "speed_fraction": 0.0, "reason": "",
            "commands": commands, "inputs": {"slot": slot, "frame_number": number, "arrival_time": arrival}}


def test_each_stop_is_matched_to_its_own_kind_of_arrival(tmp_path):
    decisions, frames, ur = tmp_path / "d.jsonl", tmp_path / "f.jsonl", tmp_path / "u.jsonl"
    write_lines(decisions, [
        {"kind": "header"},
        frame_decision(10.002, 0, 5, 10.0015, [{"kind": "set_speed_fraction", "value": 0.0}]),      # slider stop
        frame_decision(11.0, 1, 9, 10.999, [{"kind": "set_speed_fraction", "value": 0.5}]),         # no stop
        frame_decision(12.003, 2, 7, 12.002, [{"kind": "protective_stop", "value": None},
                                              {"kind": "set_speed_fraction", "value": 0.0}]),
    ])
    write_lines(frames, [{"slot": 0, "frame_number": 5, "last_byte_s": 10.001},
                         {"slot": 2, "frame_number": 7, "last_byte_s": 12.0025}])
    write_lines(ur, [
        {"t": 10.006, "event": "command", "name": "speed_slider", "args": {"fraction": 0.0}},
        {"t": 11.004, "event": "command", "name": "speed_slider", "args": {"fraction": 0.5}},
        {"t": 12.006, "event": "command", "name": "speed_slider", "args": {"fraction": 0.0}},
        {"t": 12.009, "event": "command", "name": "triggerProtectiveStop", "args": {}},
    ])
    samples = stop_latencies(decisions, frames, ur, 9.0, 13.0)
    assert [(s.kind, s.slot) for s in samples] == [(SLIDER, 0), (PROTECTIVE, 2)]
    assert samples[0].latency_s == pytest.approx(0.005)          # last byte 10.001 -> the slider's 0 at 10.006
    assert samples[1].latency_s == pytest.approx(0.007)   # the earlier of 12.0025 and the host's 12.002 -> 12.009
    assert summary_ms(samples)["n"] == 2


def test_a_stop_the_link_never_sent_has_no_sample(tmp_path):
    decisions, frames, ur = tmp_path / "d.jsonl", tmp_path / "f.jsonl", tmp_path / "u.jsonl"
    write_lines(decisions, [frame_decision(10.0, 0, 1, 9.999, [{"kind": "protective_stop", "value": None}])])
    write_lines(frames, [{"slot": 0, "frame_number": 1, "last_byte_s": 9.998}])
    write_lines(ur, [{"t": 10.01, "event": "command", "name": "speed_slider", "args": {"fraction": 0.0}}])
    assert stop_latencies(decisions, frames, ur, 9.0, 11.0) == []


def test_a_stop_on_both_channels_gives_a_sample_on_each_and_the_first_arrival_counts(tmp_path):
    decisions, frames, ur = tmp_path / "d.jsonl", tmp_path / "f.jsonl", tmp_path / "u.jsonl"
    write_lines(decisions, [
        frame_decision(10.002, 3, 4, 10.0015, [{"kind": "protective_stop", "value": None},
                                               {"kind": "set_speed_fraction", "value": 0.0},
                                               {"kind": "demand", "value": "STOP"}]),
    ])
    write_lines(frames, [{"slot": 3, "frame_number": 4, "last_byte_s": 10.001}])
    write_lines(ur, [
        {"t": 10.004, "event": "safety_input", "line": "safeguard_b", "level": True},      # a rise: not a stop
        {"t": 10.007, "event": "safety_input", "line": "safeguard_a", "level": False},
        {"t": 10.0072, "event": "safety_input", "line": "safeguard_b", "level": False},
        {"t": 10.009, "event": "command", "name": "triggerProtectiveStop", "args": {}},
    ])
    samples = stop_latencies(decisions, frames, ur, 9.0, 11.0)
    assert sorted((s.kind, s.channel) for s in samples) == [(PROTECTIVE, "rtde"), (SAFEGUARD, "can")]
    by_kind = {s.kind: s.latency_s for s in samples}
    assert by_kind[SAFEGUARD] == pytest.approx(0.006) and by_kind[PROTECTIVE] == pytest.approx(0.008)
    first = first_arrivals(samples)
    assert len(first) == 1 and first[0].kind == SAFEGUARD
    channels = by_channel_ms(samples)
    assert channels["can"]["n"] == channels["rtde"]["n"] == 1 and channels["can"]["p50"] == pytest.approx(6.0)
