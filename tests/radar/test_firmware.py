"""The firmware model's CLI: reply grammar, sensor state machine, dynamic updates, halts, hostile lines."""

from __future__ import annotations

import string

from hypothesis import given, settings
from hypothesis import strategies as st

from hil.radar.firmware import DISPATCH, FirmwareModel, Reply, SensorState, run_lines
from hil.radar.firmware_frontend import encode_mmwave_error
from hil.radar.firmware_sensor import INIT_CALIBRATION_LINE
from hil.radar.grammar import COMMANDS, Firmware
from tests.radar.cfgtext import BASE, BASE_68XX, edit


def started(lines=BASE, firmware=Firmware.XWR64XX_AOP) -> FirmwareModel:
    model = run_lines(lines, firmware)
    assert model.state is SensorState.STARTED, model.findings
    return model


def test_every_command_of_both_images_has_one_handler():
    assert sorted(DISPATCH) == sorted(COMMANDS)


def test_reply_grammar_for_comments_blanks_unknown_and_usage():
    model = FirmwareModel()
    assert model.execute("% a comment") == Reply(("Skipped",), ok=True)
    assert model.execute("") == Reply((), ok=True)
    assert model.execute("   \r") == Reply((), ok=True)
    assert model.execute("frobnicate 1 2") == Reply(("'frobnicate' is not recognized as a CLI command",), ok=False)
    assert model.execute("  % not a comment: the first byte is a space").lines == (
        "'%' is not recognized as a CLI command",)
    usage = model.execute("channelCfg 15 7")
    assert usage.lines == ("Error: Invalid usage of the CLI command", "Error -1") and usage.error_code == -1


def test_trailing_spaces_and_cr_are_token_separators():
    model = FirmwareModel()
    assert model.execute("dfeDataOutputMode 1   \r").ok
    assert model.execute("channelCfg 15 7 0\r").ok


def test_first_start_prints_the_calibration_status_then_done():
    model = run_lines(BASE[:-1])
    reply = model.execute("sensorStart", len(BASE))
    assert reply.lines == (INIT_CALIBRATION_LINE, "Done") and reply.ok
    assert model.state is SensorState.STARTED
    assert model.running is not None and model.running.frame_period_ms == 66.667
    assert model.execute("sensorStart").lines == ("Ignored: Sensor is already started", "Done")


def test_stop_restart_and_reconfigure():
    model = started()
    assert model.execute("sensorStop").lines == ("Done",)
    assert model.state is SensorState.STOPPED and model.running is None
    assert model.execute("sensorStop").lines == ("Ignored: Sensor is already stopped", "Done")
    restart = model.execute("sensorStart 0")
    assert restart.lines == ("Done",) and model.state is SensorState.STARTED
    model.execute("sensorStop")
    assert model.execute("sensorStart").lines[0].startswith("Error: You have provided no configuration")
    model.execute("guiMonitor -1 1 0 0 0 0 0")
    assert model.execute("sensorStart 0").lines[0].startswith("Error: You have provided partial configuration")
    assert model.execute("sensorStart").lines[0].startswith("Error: You have provided partial configuration")
    for line in BASE[2:-1]:                     # the full configuration again (no flushCfg: profiles stay)
        if not line.startswith(("profileCfg", "chirpCfg")):
            model.execute(line)
    assert model.execute("sensorStart 0").lines[0].startswith("Error: You have provided complete new configuration")
    assert model.execute("sensorStart").lines == ("Done",)


def test_sensor_start_1_is_refused():
    model = run_lines(BASE[:-1])
    reply = model.execute("sensorStart 1")
    assert reply.lines == ("Error: Reconfig is not supported, only argument of 0 is",
                           "(do not reconfig, just re-start the sensor) valid", "Error -1")


def test_query_demo_status_and_config_data_port():
    model = FirmwareModel()
    assert model.execute("queryDemoStatus").lines == ("Sensor State: 0", "Data port baud rate: 921600", "Done")
    reply = model.execute("configDataPort 3125000 1")
    assert reply.lines == ("Data port baud rate changed to 3125000", "Done")
    assert reply.data_baud == 3125000 and reply.ack_ping and model.data_baud == 3125000
    same = model.execute("configDataPort 3125000 0")
    assert same.lines == ("Done",) and same.data_baud is None and not same.ack_ping
    assert model.execute("configDataPort 4000000 1").lines == ("Ignored: Invalid baud rate (4000000) specified", "Done")
    assert model.execute("configDataPort 921600").halted      # argc is not checked: reads past argv


def test_commands_not_allowed_while_running_are_ignored():
    model = started()
    for line in ("adcbufCfg -1 0 1 1 1", "lvdsStreamCfg -1 0 0 0", "analogMonitor 0 0", "CQSigImgMonitor 0 63 4",
                 "configDataPort 115200 1", "calibData 0 0 0x0"):
        assert model.execute(line).lines == ("Ignored: This command is not allowed after sensor has started", "Done")
    assert model.data_baud == 921600


def test_dynamic_commands_change_the_running_configuration():
    model = started()
    assert model.running.subframes[0].range_window_m == (0.2, 8.0)
    assert model.execute("cfarFovCfg -1 0 0.5 6").ok
    assert model.running.subframes[0].range_window_m == (0.5, 6.0)
    model.execute("guiMonitor 0 2 1 0 0 0 1")
    assert model.running.subframes[0].gui.detected_objects == 2 and model.running.subframes[0].gui.stats_info == 1
    model.execute("clutterRemoval -1 0")
    assert not model.running.subframes[0].clutter_removal
    model.execute("sensorStop")
    assert model.execute("sensorStart 0").ok
    assert model.running.subframes[0].range_window_m == (0.5, 6.0)   # the restart keeps the runtime changes


def test_profile_and_chirp_need_a_frame_mode_and_a_known_profile():
    model = FirmwareModel()
    reply = model.execute("profileCfg 0 60.25 30 6 32 0 0 60 1 128 5000 0 0 158")
    assert reply.lines == ("Error: Configuration is valid only if the DFE Output Mode is Frame or Advanced Frame",
                           "Error -1")
    model.execute("dfeDataOutputMode 1")
    missing = model.execute("chirpCfg 0 0 0 0 0 0 0 1")
    assert missing.error_code == encode_mmwave_error(-3124) == -204734462
    assert missing.lines == ("Error -204734462",)


def test_flushcfg_clears_the_mode_profiles_and_chirps():
    model = run_lines(BASE[:-1])
    model.execute("flushCfg")
    assert model.execute("chirpCfg 0 0 0 0 0 0 0 1").lines[0].startswith("Error: Configuration is valid only")
    model.execute("dfeDataOutputMode 1")
    assert model.execute("chirpCfg 0 0 0 0 0 0 0 1").error_code == -204734462


def test_first_start_failing_a_radarss_rule_answers_error_and_leaves_it_opened():
    lines = edit(BASE, "frameCfg 0 2 64 0 5 1 0")
    model = run_lines(lines)
    assert model.state is SensorState.OPENED and not model.halted
    assert model.attempted is not None and model.running is None
    fixed = model.execute("frameCfg 0 2 64 0 66.667 1 0")
    assert fixed.ok
    assert model.execute("sensorStart").lines == ("Done",)   # RF init happened at the first attempt


def test_a_halted_firmware_answers_nothing():
    model = run_lines(edit(BASE, "cfarCfg -1 0 2 60 10 3 0 15.0 1"))
    assert model.halted and model.state is not SensorState.STARTED
    assert model.execute("version") == Reply((), ok=False, halted=True)


def test_version_lines():
    aop = FirmwareModel().execute("version")
    assert aop.lines[0] == "Platform                : xWR68xx_AOP"
    assert aop.lines[1] == "mmWave SDK Version      : 03.05.00.04"
    assert aop.lines[-1] == "Done" and any(line.startswith("RF F/W Version") for line in aop.lines)
    isk = FirmwareModel(Firmware.XWR68XX).execute("version")
    assert isk.lines[0] == "Platform                : xWR68xx"
    assert FirmwareModel().banner()[1] == "xWR64xx MMW Demo 03.05.00.04"
    assert Firmware.XWR64XX_AOP.platform == "xWR64xx" and Firmware.XWR68XX.platform == "xWR68xx"


def test_bpmcfg_only_exists_on_68xx():
    assert FirmwareModel().execute("bpmCfg -1 0 0 1").lines == ("'bpmCfg' is not recognized as a CLI command",)
    started(BASE_68XX, Firmware.XWR68XX)


def test_findings_cite_the_line_number_given():
    model = FirmwareModel()
    model.execute("channelCfg 15 x 0", 7)
    assert model.findings[0].line == 7 and model.findings[0].command == "channelCfg"
    assert "'x' is not an integer" in model.findings[0].message and "reads it as 0" in model.findings[0].message


def test_help_lists_the_commands():
    lines = FirmwareModel().execute("help").lines
    assert any(line.startswith("sensorStart:") for line in lines)
    assert "mmWave Extension Help" in lines


def test_long_lines_and_many_tokens_are_findings():
    model = FirmwareModel()
    model.execute("guiMonitor " + " ".join(["0"] * 45), 3)
    assert any("at most 40" in f.message for f in model.findings)
    model.execute("flushCfg " + "x" * 300, 4)
    assert any("255" in f.message and f.line == 4 for f in model.findings)


# --- hostile input -------------------------------------------------------------------------------------------------

_WORDS = st.sampled_from(sorted(COMMANDS) + ["sensorStart 0", "%", "", "0x1f", "-1", "1e9", "nan"])
_TOKEN = st.one_of(_WORDS, st.text(alphabet=string.printable, max_size=12),
                   st.integers(-2**40, 2**40).map(str), st.floats(allow_nan=True).map(str))
_LINE = st.lists(_TOKEN, max_size=30).map(" ".join)


@settings(max_examples=150)
@given(lines=st.lists(st.one_of(_LINE, st.text(max_size=80), st.sampled_from(BASE)), max_size=40),
       firmware=st.sampled_from(Firmware))
def test_arbitrary_lines_never_raise(lines, firmware):
    model = FirmwareModel(firmware)
    for number, line in enumerate(lines, start=1):
        reply = model.execute(line, number)
        assert isinstance(reply, Reply) and all(isinstance(text, str) and "\n" not in text for text in reply.lines)
        assert model.state in SensorState
    assert all(f.line is None or 1 <= f.line <= len(lines) for f in model.findings)


@settings(max_examples=60)
@given(mutations=st.lists(st.tuples(st.integers(0, len(BASE) - 1), st.integers(1, 14), _TOKEN), max_size=6))
def test_mutated_ring_cfg_never_raises(mutations):
    lines = list(BASE)
    for index, position, token in mutations:
        words = lines[index].split()
        if position < len(words):
            words[position] = token
        lines[index] = " ".join(words)
    model = run_lines(lines)
    assert model.state in SensorState
