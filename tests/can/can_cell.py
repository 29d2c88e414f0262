"""Helpers the CAN tests share (the fixtures are in conftest.py)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

from hil.can.params import ChannelParams
from hil.safety.config import load_safety_config

#: The channel's timing in tests: the defaults' refresh, but an SCT and SRVT a loaded shared machine can keep
#: (a host starved past the SCT trips the module, as it should; the tests would then test the machine). Every
#: deadline is computed from these values.
TEST_PARAMS = ChannelParams(sct_ms=500, srvt_ms=200, status_sct_ms=500)
SDO_TIMEOUT_S = 3.0

T = TypeVar("T")
#: Scheduled as in the scenario world: the module emulator as an emulator, the channel's sender as the path
REALTIME = load_safety_config().realtime


def started_as_emulator(make: Callable[[], T]) -> T:
    """`make()` on a thread with the emulators' policy, so the threads it starts take it (a Linux thread inherits
    its creator's scheduling): the emulated module keeps its clock on a busy host, as a real one does. In the
    world it runs in the UR emulator's process, real-time as a whole; here it shares the test's process."""
    made: list[T] = []
    failed: list[BaseException] = []

    def run() -> None:
        try:
            REALTIME.policy("emulators").apply("the emulated CAN module")
            made.append(make())
        except BaseException as err:  # raised again in the caller
            failed.append(err)

    thread = threading.Thread(target=run, name="can emulator start")
    thread.start()
    thread.join()
    if failed:
        raise failed[0]
    return made[0]
