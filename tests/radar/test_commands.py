"""The SDK 3.5 command table and the two readings of a token: the firmware's C conversions and the strict grammar."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.radar.grammar import (
    COMMANDS,
    Arg,
    ArgKind,
    Firmware,
    c_atof,
    c_atoi,
    c_hex,
    commands_for,
    format_number,
    strict_problem,
    tokenize,
)

# argument counts after the command word, as the reference table lists them
COUNTS = {
    "dfeDataOutputMode": 1, "channelCfg": 3, "adcCfg": 2, "profileCfg": 14, "chirpCfg": 8, "frameCfg": 7,
    "advFrameCfg": 5, "subFrameCfg": 10, "lowPower": 2, "contModeCfg": 9, "bpmCfgAdvanced": 3, "guiMonitor": 7,
    "cfarCfg": 9, "multiObjBeamForming": 3, "calibDcRangeSig": 5, "clutterRemoval": 2, "adcbufCfg": 5,
    "compRangeBiasAndRxChanPhase": 25, "measureRangeBiasAndRxChanPhase": 3, "aoaFovCfg": 5, "cfarFovCfg": 4,
    "extendedMaxVelocity": 2, "bpmCfg": 4, "CQRxSatMonitor": 5, "CQSigImgMonitor": 3, "analogMonitor": 2,
    "lvdsStreamCfg": 4, "configDataPort": 2, "queryDemoStatus": 0, "calibData": 3, "version": 0, "flushCfg": 0,
    "sensorStop": 0, "sensorStart": 1, "help": 0,
}


def test_the_table_has_every_command_with_its_argument_count():
    assert {name: spec.arg_count for name, spec in COMMANDS.items()} == COUNTS


def test_images_differ_by_bpmcfg_only():
    aop, isk = commands_for(Firmware.XWR64XX_AOP), commands_for(Firmware.XWR68XX)
    assert set(isk) - set(aop) == {"bpmCfg"} and set(aop) <= set(isk)


def test_argc_unchecked_commands_and_subframe_commands():
    unchecked = {name for name, spec in COMMANDS.items() if not spec.argc_checked}
    assert {"configDataPort", "calibData", "sensorStart"} <= unchecked
    subframe = {name for name, spec in COMMANDS.items() if spec.subframe_arg}
    assert subframe == {"guiMonitor", "cfarCfg", "multiObjBeamForming", "calibDcRangeSig", "clutterRemoval",
                        "adcbufCfg", "aoaFovCfg", "cfarFovCfg", "extendedMaxVelocity", "bpmCfg", "lvdsStreamCfg"}
    assert COMMANDS["aoaFovCfg"].args[1].kind is ArgKind.INT     # atoi: degrees are integers
    assert COMMANDS["profileCfg"].usage().startswith("profileCfg <profileId> <startFreq>")


def test_tokens_split_on_space_cr_lf_only():
    assert tokenize("  a  b\r\nc ") == ["a", "b", "c"]
    assert tokenize("a\tb") == ["a\tb"]
    assert tokenize("") == []


@pytest.mark.parametrize(("token", "value"), [("12", 12), ("-3", -3), ("12abc", 12), ("abc", 0), ("1.9", 1),
                                              ("  +7", 7), ("0x10", 0), ("4294967297", 1), ("2147483648", -2**31)])
def test_atoi(token, value):
    assert c_atoi(token) == value


@pytest.mark.parametrize(("token", "value"), [("1.", 1.0), (".5", 0.5), ("-2e3x", -2000.0), ("0x10", 16.0),
                                              ("abc", 0.0), ("1e", 1.0), ("-0x1p1", -2.0)])
def test_atof(token, value):
    assert c_atof(token) == value


def test_atof_inf_and_nan():
    assert math.isinf(c_atof("inf")) and math.isnan(c_atof("nan"))
    assert c_hex("0x1f0000") == 0x1F0000 and c_hex("0") == 0 and c_hex("zz") == 0


@pytest.mark.parametrize(("token", "kind", "ok"), [
    ("15", ArgKind.INT, True), ("-1", ArgKind.INT, True), ("1.5", ArgKind.INT, False), ("1e3", ArgKind.INT, False),
    ("99999999999", ArgKind.INT, False), ("60.25", ArgKind.FLOAT, True), ("1.", ArgKind.FLOAT, True),
    ("1e-3", ArgKind.FLOAT, True), ("inf", ArgKind.FLOAT, False), ("0x10", ArgKind.FLOAT, False),
    ("0x1f", ArgKind.HEX, True), ("0", ArgKind.HEX, True), ("31", ArgKind.HEX, False),
])
def test_strict_grammar(token, kind, ok):
    assert (strict_problem(token, Arg("x", kind)) is None) == ok


@settings(max_examples=300)
@given(st.text(max_size=40))
def test_c_conversions_never_raise(token):
    assert isinstance(c_atoi(token), int) and -2**31 <= c_atoi(token) < 2**31
    assert isinstance(c_atof(token), float)
    assert 0 <= c_hex(token) < 2**32
    for kind in ArgKind:
        problem = strict_problem(token, Arg("x", kind))
        assert problem is None or isinstance(problem, str)


@settings(max_examples=300)
@given(st.one_of(st.integers(-2**31, 2**31 - 1), st.floats(allow_nan=False, allow_infinity=False, width=64)))
def test_numbers_written_back_read_the_same(value):
    text = format_number(value)
    kind = ArgKind.INT if isinstance(value, int) else ArgKind.FLOAT
    assert strict_problem(text, Arg("x", kind)) is None
    assert (c_atoi(text) if kind is ArgKind.INT else c_atof(text)) == value
