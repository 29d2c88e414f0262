"""The emulated world a scenario test module plays in (brought up once per module), and its judge.

The world needs the emulators' ground truth and fault injection, so these tests skip on a bench rig. They are
`slow` and share the world, so they carry `xdist_group("world")`: xdist keeps them on one worker, in order.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from hil.rig import RigDescription
from hil.safety.config import load_safety_config
from hil.scenarios.judge import Judge
from hil.scenarios.run import judge_for
from hil.scenarios.world import World


@pytest.fixture(scope="module")
def world(request: pytest.FixtureRequest, rig: RigDescription,
          tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    if not rig.emulated:
        pytest.skip("the scenarios need the emulators' ground truth and fault injection: not on the bench rig")
    # HIL_SCENARIO_SAFETY: a safety config over the shipped defaults for the whole world (e.g. the directed v_h mode)
    override = os.environ.get("HIL_SCENARIO_SAFETY")
    config = load_safety_config(override) if override else None
    # The stop channel: HIL_STOP_CHANNEL (rtde, can or both: `make test-channels` plays on each), else the test
    # module's STOP_CHANNEL, else rtde
    channel = os.environ.get("HIL_STOP_CHANNEL") or getattr(request.module, "STOP_CHANNEL", "rtde")
    # the sensor: the test module's REALISM ("real" or "ideal"), else the world's default (WORLD_REALISM)
    w = World(rig, tmp_path_factory.mktemp("world"), config=config, stop_channel=channel, progress=print,
              realism=getattr(request.module, "REALISM", ""))
    try:
        w.start()
        yield w
    finally:
        w.close()


@pytest.fixture(scope="module")
def judge(world: World) -> Judge:
    return judge_for(world)
