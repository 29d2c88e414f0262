"""The validator: verdicts, requirements, the ssm profile, reading files, the report forms, hostile input."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import InputError
from hil.radar.check import (
    PROFILES,
    check_file,
    check_text,
    parse_requirement,
    render_json,
    render_table,
)
from hil.radar.derived import Derived
from hil.radar.grammar import Firmware
from tests.radar.cfgtext import BASE, RING_CFG, check, edit, line_of

REPORT_KEYS = ["range_resolution_m", "max_range_m", "max_velocity_mps", "velocity_resolution_mps",
               "chirps_per_frame", "tx_count", "virtual_antennas", "range_bins", "doppler_bins", "radar_cube_bytes",
               "l3_bytes", "frame_period_ms", "active_frame_time_ms", "duty_cycle"]


def test_the_ring_cfg_passes_the_ssm_profile():
    result = check_file(RING_CFG, profile="ssm")
    assert result.accepted, result.errors
    assert result.derived["max_velocity_mps"] >= 2.0 and result.derived["max_range_m"] >= 4.0
    # the only warning is the firmware's 500-point ceiling, which no frame period here could carry at 921600 baud
    assert [w.command for w in result.warnings] == ["guiMonitor"]


def test_json_has_exactly_the_issue_shape():
    result = check_file(RING_CFG)
    doc = json.loads(render_json([result]))
    assert list(doc) == ["files"]
    entry = doc["files"][0]
    assert list(entry) == ["path", "firmware", "accepted", "errors", "warnings", "derived"]
    assert list(entry["derived"]) == REPORT_KEYS == list(Derived.REPORT_FIELDS)
    assert entry["firmware"] == "xwr64xx-aop" and entry["accepted"] is True
    for finding in entry["warnings"]:
        assert list(finding) == ["line", "command", "message"]
    broken = json.loads(render_json([check(["sensorStart"])]))["files"][0]
    assert all(value is None for value in broken["derived"].values())
    assert broken["errors"][0]["line"] == 1 and broken["errors"][0]["command"] == "sensorStart"


def test_requirements_name_the_line_that_decides_them():
    result = check(BASE, requires=["max_velocity_mps>=8", "range_bins<=256", "duty_cycle<=0.1"])
    assert not result.accepted
    by_field = {e.message.split()[1].split(">")[0].split("<")[0]: e for e in result.errors}
    assert by_field["max_velocity_mps"].line == line_of(BASE, "profileCfg")
    assert by_field["max_velocity_mps"].command == "profileCfg"
    assert by_field["duty_cycle"].command == "frameCfg" and "gives 0.1786" in by_field["duty_cycle"].message
    assert "range_bins" not in by_field
    assert check(BASE, requires=["max_velocity_mps>=2.0"]).accepted


@pytest.mark.parametrize("bad", ["max_velocity_mps>2", "speed>=2", "max_velocity_mps>=fast", ">=2", ""])
def test_bad_requirements_are_input_errors(bad):
    with pytest.raises(InputError) as err:
        parse_requirement(bad)
    assert "--require" in str(err.value)


def test_unknown_profile_is_an_input_error():
    with pytest.raises(InputError):
        check(BASE, profile="fast")
    assert set(PROFILES) == {"ssm"}


SSM_FAILURES = [
    (["profileCfg 0 60.25 300 6 32 0 0 60 1 128 5000 0 0 158"], "profileCfg", "max_velocity_mps"),
    (["profileCfg 0 60.25 30 6 32 0 0 90 1 64 2500 0 0 158"], "profileCfg", "max_range_m"),
    (["profileCfg 0 60.25 30 6 32 0 0 30 1 128 5000 0 0 158"], "profileCfg", "range_resolution_m"),
    (["frameCfg 0 2 64 0 150 1 0"], "frameCfg", "frame_period_ms"),
    (["frameCfg 0 2 64 100 66.667 1 0"], "frameCfg", "stream until stopped"),
    (["frameCfg 0 2 64 0 66.667 2 0"], "frameCfg", "software-triggered"),
    (["guiMonitor -1 0 0 0 0 0 0"], "guiMonitor", "point cloud"),
    (["guiMonitor -1 1 1 1 0 0 0"], "guiMonitor", "half the"),
    (["cfarFovCfg -1 0 0.5 8.0"], "cfarFovCfg", "must cover"),
    (["cfarFovCfg -1 1 -1.5 1.5"], "cfarFovCfg", "+-2"),
    (["aoaFovCfg -1 -45 45 -65 65"], "aoaFovCfg", "+-60"),
]


@pytest.mark.parametrize(("changes", "command", "fragment"), SSM_FAILURES, ids=[s[2] for s in SSM_FAILURES])
def test_ssm_profile_failures(changes, command, fragment):
    lines = edit(BASE, *changes)
    assert check(lines).accepted
    result = check(lines, profile="ssm")
    assert not result.accepted
    found = [e for e in result.errors if fragment in e.message]
    assert found, result.errors
    assert found[0].command == command and found[0].line == line_of(lines, changes[0])


def test_raising_the_baud_makes_room_on_the_wire():
    lines = edit(BASE, "guiMonitor -1 1 1 1 0 0 0")
    assert not check(lines, profile="ssm").accepted
    faster = [*lines[:-1], "configDataPort 3125000 1", lines[-1]]
    result = check(faster, profile="ssm")
    assert result.accepted, result.errors
    assert result.config.data_baud == 3125000


def test_a_file_without_sensor_start_is_checked_as_if_it_had_one():
    result = check(BASE[:-1])
    assert result.accepted and any("never sends sensorStart" in w.message for w in result.warnings)
    broken = check(edit(BASE, "frameCfg 0 2 64 0 5 1 0")[:-1])
    assert not broken.accepted and any("error 80" in e.message for e in broken.errors)


def test_lines_after_a_halt_are_reported():
    lines = [*edit(BASE, "cfarCfg -1 0 2 60 10 3 0 15.0 1"), "sensorStop", "", "version"]
    result = check(lines)
    assert any("halted at line" in e.message and e.line == len(lines) - 2 for e in result.errors)


def test_crlf_bom_and_trailing_spaces():
    text = "\r\n".join(line + "  " for line in BASE) + "\r\n"
    assert check_text(text).accepted
    result = check_text("\ufeff" + text)
    assert not result.accepted and "byte-order mark" in result.errors[0].message


def test_unreadable_files_are_input_errors(tmp_path):
    binary = tmp_path / "x.cfg"
    binary.write_bytes(b"sensorStop\n\x00\x01")
    latin = tmp_path / "y.cfg"
    latin.write_bytes("% caf\xe9\n".encode("latin-1"))
    for path, fragment in ((tmp_path / "missing.cfg", "cannot read"), (tmp_path, "directory"),
                           (binary, "binary"), (latin, "UTF-8")):
        with pytest.raises(InputError) as err:
            check_file(path)
        assert str(path) in str(err.value) and fragment in str(err.value) and err.value.exit_code == 2


def test_table_shows_verdict_derived_and_findings():
    text = render_table(check_file(RING_CFG, profile="ssm"))
    assert "ACCEPTED" in text and "profile ssm" in text
    assert "max velocity [m/s]" in text and "warnings:" in text and "line 35 guiMonitor" in text
    broken = render_table(check(edit(BASE, "frameCfg 0 2 64 0 5 1 0")))
    assert "NOT ACCEPTED" in broken and "errors:" in broken and "error 80" in broken


def test_table_has_a_column_per_subframe():
    from pathlib import Path
    corpus = Path(__file__).resolve().parents[2] / ".." / "shared" / "corpus" / "cfg"
    name = corpus / "sdk35_xwr68xx_profile_advanced_subframe.cfg"
    if not name.is_file():
        pytest.skip("the public cfg corpus is absent")
    text = render_table(check_file(name, firmware=Firmware.XWR68XX))
    assert "sub 0" in text and "sub 3" in text and "frame" in text


@settings(max_examples=150)
@given(st.text(max_size=400), st.sampled_from(Firmware))
def test_arbitrary_text_never_raises(text, firmware):
    result = check_text(text, firmware=firmware, profile="ssm", requires=["max_range_m>=1"])
    assert isinstance(result.accepted, bool)
    json.loads(render_json([result]), parse_constant=lambda name: pytest.fail(f"{name} in the JSON"))
    render_table(result)


@settings(max_examples=100)
@given(data=st.binary(max_size=300))
def test_arbitrary_bytes_give_a_result_or_an_input_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("cfg") / "any.cfg"
    path.write_bytes(data)
    try:
        result = check_file(path)
    except InputError as err:
        assert str(path) in str(err)
    else:
        assert isinstance(result.accepted, bool)
