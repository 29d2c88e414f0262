"""Hostile input to the emulator's parsers: random bytes on the CLI port, random control commands, random faults.
Nothing escapes but the suite's own `InputError`/`HilError`, and the emulator keeps serving."""

from __future__ import annotations

import json
import time

import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.commands.radar_emulate import _execute
from hil.errors import HilError, InputError
from hil.faults import FaultRegistry
from hil.radar.emulator.faults import FAULTS, FaultState
from hil.radar.emulator.host import LocalModules
from hil.scenes.catalog import make_scene

TIMEOUT_S = 10.0


@pytest.fixture(scope="module")
def unpaced():
    """One module for every example, unpaced so that hostile input goes through fast."""
    host = LocalModules([0], scene=make_scene("empty"), boot_delay_s=0.0, wire_pacing=False)
    host.set_power(0, True)
    assert host.module(0).wait_booted(TIMEOUT_S)
    yield host
    host.close()


def ask_status(port: serial.Serial) -> bytes:
    port.write(b"\nqueryDemoStatus\n")
    data, deadline = bytearray(), time.monotonic() + TIMEOUT_S
    while not (b"Sensor State: " in data and data.endswith(b"mmwDemo:/>")) and time.monotonic() < deadline:
        data += port.read(port.in_waiting or 1)
    return bytes(data)


@settings(max_examples=80, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.binary(max_size=600) | st.lists(st.sampled_from(
    [b"sensorStart", b"sensorStop", b"flushCfg", b" ", b"\r", b"\n", b"%", b"-1", b"0", b"\x00", b"\xff"]),
    max_size=40).map(b"".join))
def test_random_bytes_on_the_cli_never_stop_the_emulator_answering(unpaced, junk):
    module = unpaced.module(0)
    with serial.Serial(unpaced.ports(0)[0], 115200, timeout=0.05) as port:
        port.write(junk)
        reply = ask_status(port)
        if module.model.halted:                       # the junk held a command that halts the firmware
            module.power_off()
            module.power_on()
            assert module.wait_booted(TIMEOUT_S)
            return
    assert b"Sensor State: " in reply, reply[-200:]


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 10) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12)


@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.fixed_dictionaries({"cmd": st.sampled_from(["power", "ports", "inject", "frames", "pose", "warp"])},
                             optional={"slot": json_values, "on": json_values, "fault": st.sampled_from(FAULTS) |
                                       st.text(max_size=6), "params": json_values, "last": json_values,
                                       "matrix": json_values}))
def test_random_control_commands_are_answered_or_refused(unpaced, request):
    request = json.loads(json.dumps(request))
    if request.get("cmd") == "power" or request.get("fault") in ("halt", "disconnect", "dead", "hang_after_boot"):
        request["slot"] = 5                           # keep the shared module serving: slot 5 is not hosted
    try:
        answer = _execute(unpaced, request)
    except HilError:
        return
    assert answer["ok"] is True
    json.dumps(answer)


@settings(max_examples=200)
@given(st.text(max_size=12) | st.sampled_from(FAULTS),
       st.dictionaries(st.sampled_from(["seconds", "count", "rate", "bytes", "frames", "keep_fraction",
                                        "power_ons", "junk"]), json_values, max_size=3))
def test_random_faults_are_taken_or_refused_with_an_input_error(fault, params):
    faults = FaultRegistry("radar", FaultState().handlers())
    try:
        faults.inject(fault, **params)
    except InputError:
        return
    assert fault in FAULTS
