"""Benchmark: the safety supervisor's per-frame decision, the hot path between a frame's last byte and its command.

Six radars at the ring cfg's frame rate, staggered; a person walking past the arm (140 points split between the
slots that see them, as the reference rig counted for a walking person), 20 clutter points per frame per radar, the
arm moving along a joint-space path (robot states at 500 Hz). Each frame is stitched, fused with the other radars'
latest frames, clustered, judged against the capsules and turned into a decision; the time of `on_frame` is
measured per call, and the share of each stage on the same inputs. Prints p50 / p99 / max in milliseconds.

    .venv/bin/python bench/bench_safety.py [--seconds S]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hil.board import load_board
from hil.coverage import seen_by
from hil.radar.frames import Frame
from hil.robot.kinematics import UR10E
from hil.safety.decisions import RecordedRobotState
from hil.safety.stitch import PointCloud
from hil.safety.supervisor import Supervisor


def percentiles_ms(samples: list[float]) -> str:
    a = np.asarray(samples) * 1000.0
    p50, p99 = np.percentile(a, [50, 99])
    return f"p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  max {a.max():6.3f} ms  (n = {len(a)})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated run time (default 20 s)")
    args = parser.parse_args()
    board = load_board()
    sup = Supervisor.for_board(board, UR10E)
    period = sup.frame_period_s
    rng = np.random.default_rng(5)
    q0 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])

    def arm(t: float) -> tuple[np.ndarray, np.ndarray]:
        w = 2 * np.pi / 8.0
        return q0 + 0.4 * np.sin(w * t) * np.array([1, 0.3, -0.3, 0.5, 0.5, 1]), \
            0.4 * w * np.cos(w * t) * np.array([1, 0.3, -0.3, 0.5, 0.5, 1])

    t = 0.0
    sup.start(t)
    times, n_points = [], []
    stage: dict[str, list[float]] = {"stitch": [], "detect": []}
    slots = [s.index for s in board.slots]
    next_frame = {s: (i + 0.5) * period / len(slots) for i, s in enumerate(slots)}
    numbers = dict.fromkeys(slots, 0)
    while t < args.seconds:
        t += 0.002
        q, qd = arm(t)
        sup.on_robot_state(RecordedRobotState(t, tuple(q), tuple(qd), 1, sup.speed_fraction, 1.0), t)
        for slot in slots:
            if t < next_frame[slot]:
                continue
            next_frame[slot] += period
            numbers[slot] += 1
            pose = sup.capsules.pose(q, qd)
            x = -4.0 + 0.5 * np.sin(t / 3.0)
            body = np.array([x, 2.0 * np.sin(t / 4.0), 0.9]) + rng.normal(0, 0.2, (140, 3))
            m = pose.flange @ sup.stitcher.module_to_flange[slot]
            inv = np.linalg.inv(m)
            ring = np.linalg.inv(pose.flange @ board.ring.ring_to_flange())
            visible = seen_by(board, body @ ring[:3, :3].T + ring[:3, 3], [slot])[:, 0]
            local = (body[visible] @ inv[:3, :3].T + inv[:3, 3])
            clutter = rng.uniform([-3, 0.3, -2], [3, 6, 2], (20, 3))
            pts = np.vstack([local, clutter])
            points = np.column_stack([pts, rng.normal(0, 0.3, len(pts))]).astype(np.float32)
            side = np.column_stack([rng.integers(80, 300, len(pts)), rng.integers(50, 100, len(pts))])
            frame = Frame(numbers[slot], points=points, side_info=side.astype(np.int16), arrival_time=t)
            start = time.perf_counter()
            sup.on_frame(slot, frame, t)
            times.append(time.perf_counter() - start)
            n_points.append(len(points))
            # the stages on the same inputs
            s0 = time.perf_counter()
            sup.stitcher.place(slot, frame, pose)
            s1 = time.perf_counter()
            cloud = PointCloud.concat([r.cloud for r in sup.radars.values()])
            sup.detector.detect(cloud, pose)
            s2 = time.perf_counter()
            stage["stitch"].append(s1 - s0)
            stage["detect"].append(s2 - s1)
    fused = sum(len(r.cloud) for r in sup.radars.values())
    print(f"supervisor on_frame, six radars at {1 / period:.1f} frames/s, {np.mean(n_points):.0f} points per frame, "
          f"{fused} fused points")
    print(f"  decision (on_frame)     {percentiles_ms(times)}")
    print(f"  stitch one frame        {percentiles_ms(stage['stitch'])}")
    print(f"  fuse + detect persons   {percentiles_ms(stage['detect'])}")
    print(f"  frames per second the decision could keep up with (at p99): "
          f"{1.0 / np.percentile(times, 99):.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
