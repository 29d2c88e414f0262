"""Logs that rotate at a size: what stays on disk, the header on every part, a window read across the parts."""

from __future__ import annotations

import json

import pytest

from hil.logfiles import LogLimits, RotatingFile, log_bytes, log_parts, remove_log
from hil.scenarios import logs


def test_a_log_rotates_at_its_size_and_keeps_only_its_newest_parts(tmp_path):
    path = tmp_path / "x.jsonl"
    f = RotatingFile(path, LogLimits(max_bytes=1000, keep=2))
    lines = [json.dumps({"t": float(i), "pad": "a" * 80}) + "\n" for i in range(100)]
    for line in lines:
        f.write(line)
    f.close()
    assert [p.name for p in log_parts(path)] == ["x.jsonl.2", "x.jsonl.1", "x.jsonl"]
    assert all(p.stat().st_size <= 1000 for p in log_parts(path))
    assert log_bytes(path) <= 3 * 1000 and f.written_bytes == sum(map(len, lines))
    ts = [json.loads(x)["t"] for p in log_parts(path) for x in p.read_text().splitlines()]
    assert ts == sorted(ts) and ts[-1] == 99.0            # the newest lines, whole, in order
    remove_log(path)
    assert log_parts(path) == []


def test_each_new_part_starts_with_what_on_rotate_writes(tmp_path):
    path = tmp_path / "d.jsonl"
    f = RotatingFile(path, LogLimits(max_bytes=200, keep=5), mode="w", on_rotate=lambda r: r.write("HEADER\n"))
    f.write("HEADER\n")
    for _ in range(40):
        f.write("x" * 30 + "\n")
    f.close()
    assert f.rotations >= 3
    assert all(p.read_text().startswith("HEADER\n") for p in log_parts(path))


def test_a_window_is_read_across_the_rotated_parts_and_skips_parts_before_it(tmp_path):
    path = tmp_path / "w.jsonl"
    f = RotatingFile(path, LogLimits(max_bytes=200, keep=20))
    for i in range(60):
        f.write(json.dumps({"t": float(i), "n": i}) + "\n")
    f.close()
    assert len(log_parts(path)) > 3
    assert [r["n"] for r in logs.read_window(path, "t", 10.0, 50.0)] == list(range(10, 51))
    assert [r["n"] for r in logs.iter_window(path, "t", 58.0, 99.0)] == [58, 59]


def test_unlimited_logs_never_rotate(tmp_path):
    path = tmp_path / "u.jsonl"
    f = RotatingFile(path)
    for _ in range(1000):
        f.write("y" * 100 + "\n")
    f.close()
    assert log_parts(path) == [path] and path.stat().st_size == 101_000


@pytest.mark.parametrize("max_bytes, keep", [(0, 1), (-5, 1), (10, -1)])
def test_limits_that_make_no_sense_are_refused(max_bytes, keep):
    with pytest.raises(ValueError):
        LogLimits(max_bytes, keep)
