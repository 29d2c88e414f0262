"""A module's frames over a stretch of scene time, computed at once rather than streamed: the clouds and arrival
times an emulated capture of the scene holds, for measuring the emulator against recordings (`hil capture stats`'s
figures) without ports or waiting for real time.

The clouds are the data port's (`Scene.echoes`, then `Scene.detect`, as `hil.radar.emulator.dataport` calls
them); the arrival times follow its schedule: frame k at k periods plus `latency_s`, held back by the host's late
reads (`hil.scenes.realism.late_read_s`) and never before the previous frame's. Wire time is left out (a constant
offset on an uncrowded port).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from hil.scenes.realism import late_read_s
from hil.scenes.scene import Scene
from hil.scenes.sensing import Sensing


def frames(scene: Scene, sensing: Sensing, module_pose: np.ndarray, period_s: float, seconds: float,
           rng: np.random.Generator, *, latency_s: float = 0.015) -> Iterator[tuple[float, np.ndarray]]:
    """(arrival time [s], (N, 5) cloud x, y, z, Doppler, SNR dB as `hil.radar.cloud.cloud` gives it) for each frame
    of a module at the static `module_pose` over `seconds` of scene time from 0."""
    last = -np.inf
    for k in range(int(seconds / period_s)):
        t = k * period_s
        points, side = scene.detections(module_pose, sensing, t, rng)
        last = max(t + latency_s + late_read_s(scene.realism, period_s, rng), last)
        yield last, np.column_stack([points.astype(np.float64), side[:, 0] / 10.0])
