"""Rig files: the timing overrides, and hostile values that must end in an InputError naming the file and key."""

import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.errors import InputError
from hil.logfiles import LogLimits
from hil.rig import BENCH_RIG, DEFAULT_RIG, load_rig

HOSTILE = ['1' + '0' * 400, '-1', '0', 'nan', 'inf', '"\\u0000"', '"x"', 'true', '[]', '{}', '[[1, 2]]',
           '"' + 'a' * 3000 + '"', '9223372036854775807', '0.0']
KEY_LINE = re.compile(r"^([a-z_]+) = (.+?)(\s+#.*)?$")
KEY_RULE = re.compile(r"^(.+?): (is required|must |is not a known key|lists |not valid TOML)", re.S)


def test_the_emulated_rig_overrides_the_board_timing_and_the_bench_keeps_it():
    emulated, bench = load_rig(DEFAULT_RIG), load_rig(BENCH_RIG)
    assert emulated.timing.dwell_s == 0.05 and emulated.timing.banner_timeout_s == 2.0
    assert bench.timing == bench.board.timing
    assert emulated.emulation.hub_power_switching is None


def test_a_timing_override_that_is_not_positive_is_refused(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(DEFAULT_RIG.read_text().replace("banner_timeout_s = 2.0", "banner_timeout_s = 0"))
    with pytest.raises(InputError, match=r"rig.toml: timing.banner_timeout_s: must be greater than 0 seconds, got 0.0"):
        load_rig(path)


def test_the_sequencer_is_the_model_or_the_firmware(tmp_path):
    assert load_rig(DEFAULT_RIG).emulation.sequencer == "model"
    path = tmp_path / "rig.toml"
    path.write_text(DEFAULT_RIG.read_text().replace('sequencer = "model"', 'sequencer = "fpga"'))
    with pytest.raises(InputError, match=r'rig.toml: emulation.sequencer: must be "model" or "firmware", got .fpga.'):
        load_rig(path)


def test_every_value_of_both_rig_files_replaced_by_a_hostile_one_gives_only_input_errors(tmp_path):
    path = tmp_path / "rig.toml"
    for template in (DEFAULT_RIG, BENCH_RIG):
        lines = template.read_text().splitlines()
        for i, line in enumerate(lines):
            m = KEY_LINE.match(line)
            if not m:
                continue
            for value in HOSTILE:
                path.write_text("\n".join(lines[:i] + [f"{m.group(1)} = {value}"] + lines[i + 1:]) + "\n")
                try:
                    load_rig(path)
                except InputError as err:
                    text = str(err)
                    assert text.startswith(f"{path}"), text
                    assert KEY_RULE.match(text[len(str(path)) + 2:]), text


@settings(max_examples=100, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cut=st.integers(0, len(DEFAULT_RIG.read_text())), junk=st.text(max_size=40))
def test_truncated_and_spliced_rig_files_give_only_input_errors(tmp_path, cut, junk):
    text = DEFAULT_RIG.read_text()
    path = tmp_path / "rig.toml"
    path.write_text(text[:cut] + junk + "\n" + text[cut:], encoding="utf-8", errors="surrogatepass")
    try:
        load_rig(path)
    except InputError as err:
        assert str(err).startswith(str(path))


def test_the_emulated_rigs_size_their_logs_and_a_rig_without_logging_never_rotates(tmp_path):
    assert load_rig(DEFAULT_RIG).logging == LogLimits(max_bytes=64_000_000, keep=3)
    assert load_rig(BENCH_RIG).logging == LogLimits()
    path = tmp_path / "rig.toml"
    path.write_text(DEFAULT_RIG.read_text().replace("max_mb = 64", "max_mb = 0"))
    with pytest.raises(InputError, match=r"rig.toml: logging.max_mb: must be greater than 0 MB"):
        load_rig(path)
