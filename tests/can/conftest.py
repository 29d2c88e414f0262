"""An emulated CAN world (bus, slcan adapter on a pty, safety I/O module) and a host channel brought up on it."""

from __future__ import annotations

import threading

import pytest
from can_cell import REALTIME, SDO_TIMEOUT_S, TEST_PARAMS, started_as_emulator

from fixtures.waits import wait_for
from hil.can.emulator.network import CanNetwork
from hil.can.host import SafetyChannel, open_bus
from hil.can.resource import CanResource


class Outputs:
    """The module's output lines as the cabinet sees them, with the time of every change."""

    def __init__(self) -> None:
        self.changes: list[tuple[float, int]] = []
        self.lock = threading.Lock()

    def __call__(self, outputs, t: float) -> None:
        with self.lock:
            self.changes.append((t, int(outputs)))

    def low_after(self, t0: float) -> float | None:
        """Seconds from t0 to the first moment every line was low (None: never)."""
        with self.lock:
            for t, o in self.changes:
                if t >= t0 and o == 0:
                    return t - t0
        return None

    def rose_after(self, t0: float) -> bool:
        with self.lock:
            return any(t > t0 and o != 0 for t, o in self.changes)


@pytest.fixture
def resource() -> CanResource:
    return CanResource("slcan", "emulated", TEST_PARAMS, sleep_after_open_s=0.0)


@pytest.fixture
def cell(tmp_path, resource):
    """(world, channel, outputs): the channel brought up and demanding RUN."""
    outputs = Outputs()
    # on a loaded host a sender or module at normal priority was preempted between a pair's frames: SRVT tripped
    # before the injected fault was seen (load 10-11)
    world = started_as_emulator(lambda: CanNetwork(resource.params, on_outputs=outputs, log_path=tmp_path / "can.log"))
    channel = SafetyChannel(open_bus(resource, world.channel), resource, sdo_timeout_s=SDO_TIMEOUT_S,
                            realtime=REALTIME.policy("path"))
    try:
        channel.bring_up(timeout_s=10.0)
        channel.demand(channel.demanded.RUN)
        wait_for(lambda: world.module.outputs == 0xF, 10.0, "the module's outputs high after RUN")
        yield world, channel, outputs
    finally:
        channel.close()
        world.close()
