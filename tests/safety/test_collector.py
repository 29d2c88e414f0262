"""The path's own collection of the young generations: by count, and by time when the count says nothing."""

from __future__ import annotations

import gc
from collections import deque

import pytest

from hil.safety.path import YoungCollector


@pytest.fixture
def automatic_collection_off():
    enabled = gc.isenabled()
    gc.disable()
    gc.collect()                              # what exists now is old: the young generations start empty
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def young() -> int:
    return len(gc.get_objects(generation=0)) + len(gc.get_objects(generation=1))


def largest_young_generations(collector: YoungCollector, ring: deque, entries: int) -> int:
    """Replace a full ring's entries one a millisecond, as the path's histories do, and return the most objects
    the young generations held meanwhile."""
    most = 0
    for i in range(entries):
        ring.append({"t": i, "points": [i, i + 1]})
        collector.collect_if_due(i * 0.001)
        most = max(most, young()) if i % 100 == 0 else most
    return most


def test_a_ring_that_replaces_its_entries_is_collected_by_time_though_the_count_stays_low(automatic_collection_off):
    ring: deque = deque(({"t": -1, "points": [0]} for _ in range(5000)), maxlen=5000)
    gc.collect()
    by_time = YoungCollector(pending=2000, interval_s=0.2)
    most = largest_young_generations(by_time, ring, 20_000)
    assert gc.get_count()[0] < 2000                  # the count alone would never have collected
    assert most < 1500, f"the young generations held {most} objects"      # 0.2 s of 2 containers a ms, and slack


def test_by_count_alone_the_young_generations_grow_to_what_the_ring_holds(automatic_collection_off):
    """The case the time rule is for: with no interval, every replaced entry stays young."""
    ring: deque = deque(({"t": -1, "points": [0]} for _ in range(5000)), maxlen=5000)
    gc.collect()
    by_count = YoungCollector(pending=2000, interval_s=float("inf"))
    by_count.collect_if_due(0.0)                     # the first call always collects
    assert largest_young_generations(by_count, ring, 20_000) > 9000


def test_a_pile_of_pending_objects_is_collected_at_once(automatic_collection_off):
    collector = YoungCollector(pending=2000, interval_s=60.0)
    assert collector.collect_if_due(0.0)
    kept = [[i] for i in range(2500)]
    assert collector.collect_if_due(1.0) and len(collector.pauses_s) == 2
    assert not collector.collect_if_due(2.0)
    assert kept
