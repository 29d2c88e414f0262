"""The safety config: shipped defaults, overrides, validation of every key, and hostile TOML."""

from __future__ import annotations

import dataclasses
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import InputError
from hil.safety.config import (
    DEFAULT_CONFIG,
    SafetyConfig,
    load_safety_config,
    safety_config_from_dict,
    safety_config_from_text,
)


def test_defaults_load_with_the_values_of_the_shipped_file():
    config = load_safety_config()
    assert config.human.approach_speed_mps == 1.6
    assert config.human.near_approach_speed_mps == 2.0
    assert config.human.near_distance_m == 0.5
    assert config.radar.lost_after_periods == 1.5
    assert config.modes.unlock_delay_s == 5.0
    assert config.source == str(DEFAULT_CONFIG)


def test_every_default_is_documented_by_a_comment():
    """Each key sits in a block that a comment opens (or has its own comment): its value's source."""
    documented = False
    undocumented = []
    for line in DEFAULT_CONFIG.read_text().splitlines():
        stripped = line.strip()
        if not stripped:
            documented = False
        elif stripped.startswith("#"):
            documented = True
        elif stripped.startswith("["):
            documented = False
        elif "=" in stripped and not documented and "#" not in stripped:
            undocumented.append(stripped)
    assert not undocumented


def test_every_field_is_in_the_default_file():
    text = DEFAULT_CONFIG.read_text()
    for section in dataclasses.fields(SafetyConfig):
        if section.name in ("source", "sources"):      # where the values came from, not a section
            continue
        assert f"[{section.name}]" in text
        for f in dataclasses.fields(getattr(load_safety_config(), section.name)):
            assert re.search(rf"^{f.name} = ", text, re.M), f.name


def test_a_user_file_overrides_only_what_it_names(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text("[distance]\nintrusion_m = 0.128\n\n[modes]\nclear_hold_s = 2\n")
    config = load_safety_config(path)
    assert config.distance.intrusion_m == 0.128
    assert config.modes.clear_hold_s == 2.0
    assert config.human == load_safety_config().human
    assert str(path) in config.source


@pytest.mark.parametrize("text, message", [
    ("[distance]\nintrusoin_m = 0.1\n", "distance.intrusoin_m: is not a known key"),
    ("[nosuch]\n", "nosuch: is not a known key"),
    ("[modes]\nmin_speed_fraction = 0\n", "modes.min_speed_fraction: must be in (0, 1], got 0.0"),
    ("[modes]\nmin_speed_fraction = 1.5\n", "modes.min_speed_fraction: must be in (0, 1], got 1.5"),
    ("[person]\nmin_points = 2.5\n", "person.min_points: must be an integer, got 2.5"),
    ("[person]\nmin_points = true\n", "person.min_points: must be an integer, got True"),
    ("[distance]\nstop_category = 3\n", "distance.stop_category: must be 0, 1 or 2, got 3"),
    ("[distance]\nintrusion_m = -0.1\n", "distance.intrusion_m: must be 0 or more, got -0.1"),
    ("[distance]\nintrusion_m = nan\n", "distance.intrusion_m: must be a finite number, got nan"),
    ("[distance]\nintrusion_m = \"far\"\n", "distance.intrusion_m: must be a number, got 'far'"),
    ("[radar]\nlost_after_periods = 1\n", "radar.lost_after_periods: must be in (1, 100] frame periods, got 1.0"),
    ("human = 3\n", "human: must be a table, got 3"),
    ("[human]\nnear_approach_speed_mps = 1.0\n", "human.near_approach_speed_mps: must be at least"),
    ("[modes]\ndegraded_speed_fraction = 0.05\n", "modes.degraded_speed_fraction: must be at least"),
    ("[modes]\nfraction_step = 0.2\n", "modes.fraction_step: must be at most modes.min_speed_fraction"),
    ("[restart]\nclaim_radius_m = 0\n", "restart.claim_radius_m: must be in 0.05..3, got 0.0"),
    ("[restart]\ninterlock = 1\n", "restart.interlock: must be"),
    ("[distance\n", "not valid TOML"),
])
def test_bad_values_name_the_file_key_and_rule(text, message):
    with pytest.raises(InputError) as err:
        safety_config_from_text(text, "cell.toml")
    assert str(err.value).startswith("cell.toml: ")
    assert message in str(err.value)


def test_unreadable_and_binary_files_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_safety_config(tmp_path / "missing.toml")
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match=r"binary.toml: binary data \(NUL byte at offset 2\)"):
        load_safety_config(path)


def test_as_dict_round_trips():
    config = safety_config_from_text("[tool]\nlength_m = 0.35\n")
    again = safety_config_from_dict(config.as_dict())
    assert again == config


def test_recorded_config_is_validated_like_a_file():
    data = load_safety_config().as_dict()
    data["radar"]["max_range_m"] = -1.0
    with pytest.raises(InputError, match="radar.max_range_m: must be greater than 0"):
        safety_config_from_dict(data, "run.jsonl")


_DEFAULTS = load_safety_config()
_SECTIONS = {name: [f.name for f in dataclasses.fields(getattr(_DEFAULTS, name))] for name in _DEFAULTS.as_dict()}
_names = st.sampled_from(sorted({k for keys in _SECTIONS.values() for k in keys}) + ["x", "1", "a b", "é"])
_scalars = st.one_of(
    st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(max_size=8), st.just("1979-05-27T07:32:00Z"),
)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return '"' + v.replace("\\", "\\\\").replace('"', '\\"').encode("unicode_escape").decode() + '"'


@st.composite
def _toml_docs(draw) -> str:
    lines = []
    for section in draw(st.lists(st.sampled_from(sorted(_SECTIONS) + ["extra"]), max_size=4)):
        lines.append(f"[{section}]")
        for _ in range(draw(st.integers(0, 4))):
            key = draw(st.sampled_from(_SECTIONS.get(section, ["k"])) | _names)
            value = draw(_scalars | st.lists(_scalars, max_size=3))
            lines.append(f'"{key}" = {_toml_value(value)}')
    return "\n".join(lines)


@settings(max_examples=150)
@given(_toml_docs())
def test_hostile_toml_documents_raise_only_input_error(text):
    try:
        config = safety_config_from_text(text, "hostile.toml")
    except InputError as err:
        assert str(err).startswith("hostile.toml")
    else:
        assert isinstance(config, SafetyConfig)


@settings(max_examples=150)
@given(st.text(max_size=200))
def test_arbitrary_text_raises_only_input_error(text):
    try:
        safety_config_from_text(text, "noise.toml")
    except InputError:
        pass
