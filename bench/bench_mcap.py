"""Figures of a run's ROS 2 recording: its size, topics and message counts, the time to write it, and the read-back.

Takes the directory a `hil demo --out DIR --mcap FILE` run wrote and the MCAP: reads the MCAP with the mcap library
and its ROS 2 decoder (topics, types, counts, size), writes it again from the run's logs to a temporary file to time
`hil.scenarios.mcap.write_run`, and checks it as the demo's test does: each cloud equals the decision log's frame,
and the clouds placed in `base` by the file's own `/tf` lie on the scene's person (the median point-to-body gap of
each cloud of 5 points or more). Prints the machine's load beside the figures.

    .venv/bin/hil demo --out out/demo --mcap out/demo/approach_leave.mcap
    .venv/bin/python bench/bench_mcap.py out/demo out/demo/approach_leave.mcap
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hil.board import load_board
from hil.radar.cloud import cloud
from hil.radar.frames import Frame
from hil.recordings.messages import cloud_points
from hil.robot.kinematics import SERIES
from hil.safety.config import load_safety_config
from hil.safety.decisions import logged_array, read_log
from hil.scenarios.catalog import scenario
from hil.scenarios.mcap import write_run
from hil.scenarios.world import Recording
from hil.scenes.catalog import make_scene


def chain(transforms: list, child: str, root: str) -> np.ndarray:
    """The 4x4 taking points in `child` into `root` along a decoded TFMessage's parent links."""
    by_child = {t.child_frame_id: t for t in transforms}
    m = np.eye(4)
    while child != root:
        t = by_child[child]
        q, p = t.transform.rotation, t.transform.translation
        x, y, z, w = q.x, q.y, q.z, q.w
        step = np.eye(4)
        step[:3, :3] = ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
                        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
                        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))
        step[:3, 3] = (p.x, p.y, p.z)
        m = step @ m
        child = t.header.frame_id
    return m


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the demo's --out directory")
    ap.add_argument("mcap", type=Path, help="the MCAP the demo wrote")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    with open(args.mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = next(m.metadata for m in reader.iter_metadata() if m.name == "hil")
        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        by_topic: dict[str, list] = {}
        types: dict[str, str] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            by_topic.setdefault(channel.topic, []).append((message.log_time / 1e9, decoded))
            types[channel.topic] = schema.name
    size = args.mcap.stat().st_size
    counts = Counter({t: len(v) for t, v in by_topic.items()})
    span = max(t for v in by_topic.values() for t, _ in v)
    print(f"{args.mcap}: {size / 1024:.0f} KiB, {sum(counts.values())} messages on {len(counts)} topics, "
          f"{span:.2f} s of scene ({meta['scenario']})")
    for topic in sorted(counts):
        print(f"  {topic:<20} {types[topic]:<38} {counts[topic]:>6}")

    t0 = float(meta["t0_monotonic_s"])
    chosen = scenario(meta["scenario"])
    arm = next(a for a in SERIES.values() if a.name == meta["arm"])
    rec = Recording(chosen, make_scene(chosen.scene, t0=t0), t0, t0 + span, args.out / "decisions.jsonl",
                    args.out / "ur_emulator.jsonl", args.out / "radar_frames.jsonl")
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        again = write_run(rec, load_board(meta["board"]), arm, load_safety_config(), Path(tmp) / "again.mcap")
        took = time.perf_counter() - started
        again_size = (Path(tmp) / "again.mcap").stat().st_size
    print(f"written again from the logs in {took:.2f} s ({again.messages} messages, {again_size / 1024:.0f} KiB)")

    records = [r for r in read_log(args.out / "decisions.jsonl").records
               if r.event == "frame" and 0.0 <= r.t - t0 <= by_topic["/safety/decisions"][-1][0] + 1e-6]
    equal = total = 0
    for slot in range(6):
        frames = [r for r in records if r.inputs["slot"] == slot]
        clouds = by_topic.get(f"/radar_{slot}/points", [])
        for r, (_, msg) in zip(frames, clouds, strict=False):
            frame = Frame(0, points=logged_array(r.inputs["points"], np.float32, 4),
                          side_info=logged_array(r.inputs["side_info"], np.int16, 2))
            equal += np.array_equal(cloud_points(msg), cloud(frame).astype(np.float32), equal_nan=True)
            total += 1
        if len(frames) != len(clouds):
            print(f"  slot {slot}: {len(frames)} frames logged, {len(clouds)} clouds")
    scene = make_scene(meta["scene"], t0=0.0)
    tf_times = np.array([t for t, _ in by_topic["/tf"]])
    gaps = []
    for slot in range(6):
        for _, msg in by_topic.get(f"/radar_{slot}/points", []):
            points = cloud_points(msg)
            if len(points) < 5 or not scene.people:
                continue
            t = msg.header.stamp.sec + msg.header.stamp.nanosec / 1e9      # the instant of the scene it shows
            tf = by_topic["/tf"][min(int(np.searchsorted(tf_times, t)), len(tf_times) - 1)][1]
            m = chain(tf.transforms, f"radar_{slot}", "base")
            people = scene.people_at(t)
            in_base = points[:, :3] @ m[:3, :3].T + m[:3, 3]
            gap = float(np.median(np.min([p.distance_to(in_base) for p in people], axis=0)))
            offsets = [p.centre - m[:3, 3] for p in people]
            seen = any(np.linalg.norm(o) < 6.0 and o @ m[:3, 1] > np.linalg.norm(o) * np.cos(np.radians(65))
                       for o in offsets)
            gaps.append((gap, seen))
    print(f"read back: {equal} of {total} clouds equal the decision log's frames")
    for label, g in (("all clouds of >= 5 points", np.array([x for x, _ in gaps])),
                     ("those of a module the person stands in front of (65°, 6 m)",
                      np.array([x for x, seen in gaps if seen]))):
        if len(g):
            print(f"  {label}, placed in base by the file's /tf: median gap to the person's body p50 "
                  f"{np.median(g):.3f} m, p90 {np.percentile(g, 90):.3f} m, {np.mean(g < 0.3):.0%} under 0.3 m "
                  f"({len(g)} clouds)")
    print(f"load average (1 min) {load:.1f} before, {os.getloadavg()[0]:.1f} after, {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
