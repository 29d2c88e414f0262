"""`hil.faults`: one fault protocol, the same refusals everywhere, and every emulator speaking it."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.can.emulator.faults import FAULTS as CAN_FAULTS
from hil.errors import InputError
from hil.faults import FaultRegistry, Injected
from hil.radar.emulator.faults import FAULTS as RADAR_FAULTS
from hil.radar.emulator.module import RadarEmulator
from hil.sequencer.emulator.model import SequencerEmulator


def _registry(calls: list) -> FaultRegistry:
    def stall(seconds: float) -> dict:
        calls.append(("stall", seconds))
        return {"until": seconds}

    def drop(count: int = 1, rate: float | None = None) -> None:
        calls.append(("drop", count, rate))

    return FaultRegistry("device 7", {"stall": stall, "drop": drop})


def test_an_injection_returns_its_record_and_runs_the_handler_once():
    calls: list = []
    injected = _registry(calls).inject("stall", seconds=2.5)
    assert calls == [("stall", 2.5)]
    assert (injected.name, injected.where, dict(injected.params), dict(injected.detail)) == \
        ("stall", "device 7", {"seconds": 2.5}, {"until": 2.5})
    assert injected.t > 0
    assert Injected.from_dict(json.loads(json.dumps(injected.as_dict()))) == injected


@pytest.mark.parametrize("name, params, message", [
    ("explode", {}, r"device 7: unknown fault 'explode'; known: stall, drop"),
    ("stall", {}, r"device 7: fault 'stall' needs seconds"),
    ("stall", {"seconds": 1, "minutes": 2}, r"fault 'stall' takes no parameter minutes \(parameters: seconds\)"),
    ("drop", {"name": 1}, r"fault 'drop' takes no parameter name \(parameters: count, rate\)"),
])
def test_a_bad_injection_is_refused_before_anything_happens(name, params, message):
    calls: list = []
    with pytest.raises(InputError, match=message):
        _registry(calls).inject(name, **params)
    assert calls == []


@given(st.text(max_size=10), st.dictionaries(st.text(max_size=8), st.integers() | st.none() | st.text(max_size=4),
                                             max_size=3))
def test_any_name_and_parameters_are_taken_or_refused_with_an_input_error(name, params):
    calls: list = []
    try:
        _registry(calls).inject(name, **params)
    except InputError:
        assert calls == []
        return
    assert name in ("stall", "drop") and len(calls) == 1


def test_a_fault_registered_twice_is_a_programming_error():
    registry = FaultRegistry("device 7", {"stall": lambda seconds: None})
    with pytest.raises(ValueError, match="registered twice"):
        registry.register("stall", lambda seconds: None)


def test_the_radar_module_and_the_sequencer_speak_the_protocol():
    module = RadarEmulator(0)
    assert set(module.faults) == set(RADAR_FAULTS)
    injected = module.inject("slow_cli", seconds=0.25)
    assert injected.where == "radar module 0" and module.fault_state.slow_cli_s == 0.25
    module.clear()
    assert module.fault_state.slow_cli_s == 0.0
    with pytest.raises(InputError, match="radar module 0: unknown fault"):
        module.inject("explode")
    mcu = SequencerEmulator(channels=6)
    try:
        assert mcu.inject("no_power_good", channel=2).where == "sequencer model"
        assert mcu.channels[2].no_power_good
        with pytest.raises(InputError, match="channel 9: the sequencer has channels 0..5"):
            mcu.inject("over_current", channel=9)
        mcu.clear()
        assert not mcu.channels[2].no_power_good
    finally:
        mcu.close()


def test_the_can_faults_are_the_documented_ones():
    from hil.can.emulator import faults
    assert CAN_FAULTS == ("corruption", "repetition", "sequence", "loss", "delay", "insertion", "masquerade",
                          "addressing", "bus_off", "adapter_unplugged", "module_reset")
    for name in CAN_FAULTS:
        assert f"| {name} |" in faults.__doc__
