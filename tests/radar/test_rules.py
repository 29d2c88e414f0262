"""Every firmware rule: a minimal cfg that breaks it, the line and command the error names, what the firmware prints."""

from __future__ import annotations

from dataclasses import replace

import pytest

from hil.radar.firmware import FirmwareModel
from hil.radar.firmware_sensor import INIT_CALIBRATION_LINE
from hil.radar.grammar import Firmware
from tests.radar.cfgtext import BASE, BASE_68XX, check, edit, errors_at, line_of

AOP, X68 = Firmware.XWR64XX_AOP, Firmware.XWR68XX
P = "profileCfg 0 60.25 30 6 32 0 0 60 1 128 5000 0 0 158"   # the base profile, for reference


def profile(**fields: float) -> str:
    """The base profile with some arguments changed (by CLI argument name)."""
    names = ["profileId", "startFreq", "idleTime", "adcStartTime", "rampEndTime", "txOutPower", "txPhaseShifter",
             "freqSlopeConst", "txStartTime", "numAdcSamples", "digOutSampleRate", "hpfCornerFreq1",
             "hpfCornerFreq2", "rxGain"]
    values = P.split()[1:]
    for name, value in fields.items():
        values[names.index(name)] = str(value)
    return "profileCfg " + " ".join(values)


def last_reply(lines, firmware):
    """The last line's reply, without the RF-init status line a first start prints before any verdict."""
    model = FirmwareModel(firmware)
    reply = None
    for number, line in enumerate(lines, start=1):
        reply = model.execute(line, number)
    return replace(reply, lines=tuple(text for text in reply.lines if text != INIT_CALIBRATION_LINE))


# (id, firmware, changes, at (line prefix the error must name), command, fragment, firmware's answer to sensorStart)
# answer: "error" = "Error -1"; "halt" = no reply and halted; "exception" = "Exception: ..." and halted;
# "cli" = refused at its own line (sensorStart then fails the full-configuration check)
START_RULES = [
    ("sweep-band", AOP, [profile(startFreq=63.0)], "profileCfg", "profileCfg", "60.0-64.0 GHz", "error"),
    ("sweep-band-low", AOP, [profile(startFreq=59.5)], "profileCfg", "profileCfg", "60.0-64.0 GHz", "error"),
    ("slope", AOP, ["profileCfg 0 60 7 3 10 0 0 251 1 64 12500 0 0 158"], "profileCfg", "profileCfg",
     "250 MHz/us", "error"),
    ("ramp-end", AOP, [profile(rampEndTime=30)], "profileCfg", "profileCfg", "error 41", "error"),
    ("sample-rate-complex1x", AOP, [profile(digOutSampleRate=13000)], "profileCfg", "profileCfg", "complex1x",
     "error"),
    ("sample-rate-range", AOP, [profile(digOutSampleRate=1500, rampEndTime=95)], "profileCfg", "profileCfg",
     "2000..25000", "error"),
    ("idle-time", AOP, [profile(idleTime=6000)], "profileCfg", "profileCfg", "idleTime", "error"),
    ("adc-start-time", AOP, [profile(adcStartTime=41, rampEndTime=70)], "profileCfg", "profileCfg",
     "adcStartTime", "error"),
    ("tx-backoff", AOP, [profile(txOutPower=27)], "profileCfg", "profileCfg", "back-off", "error"),
    ("rx-gain-odd", AOP, [profile(rxGain=31)], "profileCfg", "profileCfg", "rxGain", "error"),
    ("rx-gain-rf", AOP, [profile(rxGain=222)], "profileCfg", "profileCfg", "rxGain", "error"),
    ("hpf", AOP, [profile(hpfCornerFreq1=4)], "profileCfg", "profileCfg", "hpfCornerFreq1", "error"),
    ("profile-id", AOP, [profile(profileId=4), "chirpCfg 0 0 4 0 0 0 0 1", "chirpCfg 1 1 4 0 0 0 0 2",
                         "chirpCfg 2 2 4 0 0 0 0 4"], "profileCfg 4", "profileCfg", "0..3", "error"),
    ("num-loops-0", AOP, ["frameCfg 0 2 0 0 66.667 1 0"], "frameCfg", "frameCfg", "numLoops", "error"),
    ("num-loops-256", AOP, ["frameCfg 0 2 256 0 500 1 0"], "frameCfg", "frameCfg", "numLoops", "error"),
    ("frame-chirps", AOP, ["frameCfg 0 3 16 0 66.667 1 0"], "frameCfg", "frameCfg", "no chirpCfg", "error"),
    ("frame-chirp-index", AOP, ["frameCfg 2 1 16 0 66.667 1 0"], "frameCfg", "frameCfg", "start <= end", "error"),
    ("chirp-index", AOP, ["chirpCfg 2 512 0 0 0 0 0 4", "frameCfg 0 2 16 0 66.667 1 0"], "chirpCfg 2",
     "chirpCfg", "511", "error"),
    ("chirp-tx", AOP, ["channelCfg 15 3 0"], "chirpCfg 2", "chirpCfg", "leaves off", "error"),
    ("frame-time", AOP, ["frameCfg 0 2 64 0 5 1 0"], "frameCfg", "frameCfg", "error 80", "error"),
    ("frame-period-short", AOP, ["frameCfg 0 2 1 0 0.2 1 0"], "frameCfg", "frameCfg", "periodicity", "error"),
    ("frame-period-long", AOP, ["frameCfg 0 2 64 0 1500 1 0"], "frameCfg", "frameCfg", "periodicity", "error"),
    ("num-frames", AOP, ["frameCfg 0 2 64 70000 66.667 1 0"], "frameCfg", "frameCfg", "numFrames", "error"),
    ("trigger", AOP, ["frameCfg 0 2 64 0 66.667 3 0"], "frameCfg", "frameCfg", "triggerSelect", "error"),
    ("channel-rx", AOP, ["channelCfg 0 7 0"], "channelCfg", "channelCfg", "rxChannelEn", "error"),
    ("channel-tx", AOP, ["channelCfg 15 8 0"], "channelCfg", "channelCfg", "txChannelEn", "error"),
    ("channel-cascading", AOP, ["channelCfg 15 7 1"], "channelCfg", "channelCfg", "cascading", "error"),
    ("adc-bits", AOP, ["adcCfg 1 1"], "adcCfg", "adcCfg", "16-bit", "error"),
    ("adc-format", AOP, ["adcCfg 2 0"], "adcCfg", "adcCfg", "complex", "error"),
    ("aop-rx", AOP, ["channelCfg 7 7 0"], "channelCfg", "channelCfg", "all four RX", "error"),
    ("one-tx-per-chirp-aop", AOP, ["chirpCfg 0 0 0 0 0 0 0 3", "channelCfg 15 7 0"], "chirpCfg 0",
     "chirpCfg", "exactly one TX", "error"),
    ("one-tx-per-chirp-68xx", X68, ["chirpCfg 0 0 0 0 0 0 0 5"], "chirpCfg 0", "chirpCfg", "need BPM", "error"),
    ("tdm-order", AOP, ["chirpCfg 1 1 0 0 0 0 0 1"], "chirpCfg 1", "chirpCfg", "repeats TX", "error"),
    ("one-profile", AOP, ["profileCfg 1 60.25 30 6 32 0 0 60 1 128 5000 0 0 158", "chirpCfg 2 2 1 0 0 0 0 4"],
     "chirpCfg 2", "chirpCfg", "one profile", "error"),
    ("slope-sign", AOP, [profile(startFreq=63.9, freqSlopeConst=-60)], "profileCfg", "profileCfg",
     "positive slope", "error"),
    ("adc-buffer", AOP, [profile(numAdcSamples=1100, digOutSampleRate=12500, rampEndTime=100,
                                 freqSlopeConst=30)], "profileCfg", "profileCfg", "ADC buffer", "error"),
    ("adc-samples", AOP, [profile(numAdcSamples=1)], "profileCfg", "profileCfg", "minimum", "error"),
    ("bpm-68xx", X68, [edit_line := "bpmCfg -1 1 0 1"], "bpmCfg", "bpmCfg", "two chirps", "error"),
    ("l3-memory", AOP, [profile(numAdcSamples=1024, digOutSampleRate=12500, rampEndTime=95, freqSlopeConst=30),
                        "frameCfg 0 2 16 0 200 1 0"], "profileCfg", "profileCfg", "L3 RAM", "halt"),
    ("doppler-chirps-68xx", X68, ["frameCfg 0 2 30 0 66.667 1 0"], "frameCfg", "frameCfg", "multiple of 4",
     "halt"),
    ("cfar-window-range", AOP, ["cfarCfg -1 0 2 40 30 3 0 15.0 1"], "cfarCfg -1 0", "cfarCfg", "range CFAR",
     "halt"),
    ("cfar-window-doppler", AOP, ["cfarCfg -1 1 0 24 10 3 1 15.0 1"], "cfarCfg -1 1", "cfarCfg", "Doppler CFAR",
     "halt"),
    ("calib-dc-bins", AOP, [profile(numAdcSamples=16, rampEndTime=12, adcStartTime=5), "calibDcRangeSig -1 1 -20 0 8",
                            "cfarCfg -1 0 2 2 1 1 0 15.0 1"], "calibDcRangeSig", "calibDcRangeSig",
     "outside the 16 range bins", "halt"),
    ("known-issue-1363", AOP, [profile(numAdcSamples=1024, digOutSampleRate=12500, rampEndTime=90,
                                       freqSlopeConst=30), "chirpCfg 0 2 0 0 0 0 0 1", "frameCfg 0 0 16 0 66.667 1 0"],
     "profileCfg", "profileCfg", "MMWSDK-1363", "halt"),
    ("adcbuf-format", AOP, ["adcbufCfg -1 1 1 1 1"], "adcbufCfg", "adcbufCfg", "complex (0)", "halt"),
    ("cq-monitor", AOP, ["analogMonitor 1 0", "CQRxSatMonitor 1 3 5 63 0"], "analogMonitor", "analogMonitor", "CQRxSatMonitor", "exception"),
]


@pytest.mark.parametrize(("rule", "firmware", "changes", "at", "command", "fragment", "answer"),
                         START_RULES, ids=[r[0] for r in START_RULES])
def test_start_rule_names_the_causing_line(rule, firmware, changes, at, command, fragment, answer):
    lines = edit(BASE_68XX if firmware is X68 else BASE, *changes)
    if rule == "known-issue-1363":
        lines = [line for line in lines if not line.startswith(("chirpCfg 1 ", "chirpCfg 2 "))]
    result = check(lines, firmware)
    assert not result.accepted
    found = [f for f in errors_at(result, line_of(lines, at)) if fragment in f.message]
    assert found, f"no error with {fragment!r} at line {line_of(lines, at)}: {result.errors}"
    assert found[0].command == command
    start = len(lines)
    assert f"sensorStart (line {start})" in found[0].message
    reply = last_reply(lines, firmware)
    if answer == "error":
        assert reply.lines == ("Error -1",) and "answers 'Error -1'" in found[0].message
    elif answer == "halt":
        assert reply.halted and reply.lines == () and "halts without a reply" in found[0].message
    else:
        assert reply.halted and reply.lines[-1].startswith("Exception: ") and "Exception:" in found[0].message


# CLI-time refusals: the command's own line answers an error, so sensorStart then lacks that setting.
CLI_RULES = [
    ("cfar-threshold", ["cfarCfg -1 0 2 8 4 3 0 100.5 1"], "cfarCfg -1 0",
     ("Error: Maximum value for CFAR thresholdScale is 100.0 dB.", "Error -1")),
    ("calib-negative-bin", ["calibDcRangeSig -1 0 1 8 256"], "calibDcRangeSig",
     ("Error: Invalid negative bin index", "Error -1")),
    ("calib-positive-bin", ["calibDcRangeSig -1 0 -5 -1 256"], "calibDcRangeSig",
     ("Error: Invalid positive bin index", "Error -1")),
    ("calib-span", ["calibDcRangeSig -1 0 -16 16 256"], "calibDcRangeSig",
     ("Error: Number of bins exceeds the limit", "Error -1")),
    ("calib-average", ["calibDcRangeSig -1 0 -5 8 100"], "calibDcRangeSig",
     ("Error: Number of averaged chirps is not power of two", "Error -1")),
    ("chirp-threshold", ["adcbufCfg -1 0 1 1 2"], "adcbufCfg",
     ("Error: chirpThreshold must be 1, multi-chirp is not allowed", "Error -1")),
    ("subframe-index", ["guiMonitor 4 1 0 0 0 0 0"], "guiMonitor", ("Error: Subframe number is invalid", "Error -1")),
    ("argument-count", ["profileCfg 0 60.25 30 6 32 0 0 60 1 128 5000 0 0"], "profileCfg",
     ("Error: Invalid usage of the CLI command", "Error -1")),
    ("chirp-profile", ["chirpCfg 0 0 3 0 0 0 0 1"], "chirpCfg 0", ("Error -204734462",)),
    ("dfe-mode", ["dfeDataOutputMode 4"], "dfeDataOutputMode", ("Error: Invalid mode.", "Error -1")),
    ("lvds-header", ["lvdsStreamCfg -1 0 1 1"], "lvdsStreamCfg",
     ("Error: header must be enabled when both h/w and s/w streaming are enabled", "Error -1")),
    ("calib-data", ["calibData 1 1 0x0"], "calibData",
     ("Error: Save and Restore can be enabled only one at a time", "Error -1")),
]


@pytest.mark.parametrize(("rule", "changes", "at", "answer"), CLI_RULES, ids=[r[0] for r in CLI_RULES])
def test_cli_rule_is_refused_at_its_own_line(rule, changes, at, answer):
    lines = edit(BASE, *changes)
    number = line_of(lines, at)
    model = FirmwareModel()
    replies = [model.execute(line, i) for i, line in enumerate(lines, start=1)]
    assert replies[number - 1].lines == answer and not replies[number - 1].ok
    result = check(lines)
    assert not result.accepted
    assert errors_at(result, number), result.errors
    assert errors_at(result, number)[0].command == at.split()[0]


def test_a_fifth_profile_gets_a_silent_error():
    extra = [f"profileCfg {i} 60.25 30 6 32 0 0 60 1 128 5000 0 0 158" for i in (1, 2, 3, 0)]
    lines = edit(BASE)
    at = line_of(lines, "profileCfg")
    lines[at:at] = extra
    model = FirmwareModel()
    replies = [model.execute(line, i) for i, line in enumerate(lines, start=1)]
    assert replies[at + 3].lines == ("Error -1",)
    assert any("fifth profile" in f.message and f.line == at + 4 for f in check(lines).errors)


def test_missing_mandatory_command_is_named_at_sensor_start():
    lines = edit(BASE, drop=("guiMonitor", "analogMonitor"))
    result = check(lines)
    start = errors_at(result, len(lines))
    assert start and start[0].command == "sensorStart"
    assert "guiMonitor" in start[0].message and "analogMonitor" in start[0].message
    assert last_reply(lines, AOP).lines == (
        "Error: Full configuration must be provided before sensor can be started the first time", "Error -1")


def test_68xx_needs_bpmcfg_and_aop_does_not_know_it():
    result = check(BASE, Firmware.XWR68XX)
    assert not result.accepted and "bpmCfg" in result.errors[-1].message
    aop = check(BASE_68XX, AOP)
    assert aop.accepted
    assert any(w.command == "bpmCfg" and "not recognized" in w.message for w in aop.warnings)
    enabled = check(edit(BASE_68XX, "bpmCfg -1 1 0 1"), AOP)
    assert any(e.command == "bpmCfg" and "BPM" in e.message for e in enabled.errors)


def test_bpm_on_68xx_allows_two_tx_per_chirp():
    lines = edit(BASE_68XX, "chirpCfg 0 0 0 0 0 0 0 5", "chirpCfg 1 1 0 0 0 0 0 5", "frameCfg 0 1 64 0 66.667 1 0",
                 "bpmCfg -1 1 0 1", drop=())
    lines = [line for line in lines if not line.startswith("chirpCfg 2 ")]
    result = check(lines, Firmware.XWR68XX)
    assert result.accepted, result.errors
    assert result.derived["tx_count"] == 2 and result.derived["virtual_antennas"] == 8


def test_channel_change_after_the_first_start_asserts_at_the_changed_line():
    lines = [*BASE, "sensorStop", *edit(BASE, "channelCfg 15 5 0", "chirpCfg 1 1 0 0 0 0 0 4")[1:]]
    lines = [line for line in lines if not (line.startswith("chirpCfg 2 ") and lines.index(line) > len(BASE))]
    model = FirmwareModel()
    replies = [model.execute(line, i) for i, line in enumerate(lines, start=1)]
    assert replies[-1].halted and replies[-1].lines[0].startswith("Exception: mmw_cli.c, line ")
    changed = len(BASE) + line_of(lines[len(BASE):], "channelCfg")
    assert any(f.line == changed and f.command == "channelCfg" and "power cycle" in f.message for f in model.findings)
    assert model.execute("version").halted


def test_hwa_doppler_memory_limits_the_chirps_per_range_bin():
    lines = ["sensorStop", "flushCfg", "dfeDataOutputMode 3", "channelCfg 15 7 0", "adcCfg 2 1",
             "adcbufCfg -1 0 1 1 1", "lowPower 0 0", "profileCfg 0 60.25 7 6 12 0 0 60 1 16 5000 0 0 158",
             "chirpCfg 0 0 0 0 0 0 0 1", "chirpCfg 1 1 0 0 0 0 0 2", "chirpCfg 2 2 0 0 0 0 0 4",
             "advFrameCfg 1 0 0 1 0", "subFrameCfg 0 0 0 3 255 40 0 1 2 40",
             *BASE[BASE.index("guiMonitor -1 1 0 0 0 0 0"):]]
    lines = edit(lines, "cfarCfg -1 0 2 2 1 1 0 15.0 1", "calibDcRangeSig -1 0 -2 2 256")
    result = check(lines)
    at = line_of(lines, "subFrameCfg")
    assert any("HWA Doppler" in f.message and f.command == "subFrameCfg" for f in errors_at(result, at)), result.errors
    assert last_reply(lines, AOP).halted


def test_advanced_frame_rules_name_the_subframe_line():
    lines = ["sensorStop", "flushCfg", "dfeDataOutputMode 3", "channelCfg 15 7 0", "adcCfg 2 1",
             "adcbufCfg -1 0 1 1 1", "lowPower 0 0", "profileCfg 0 60.25 30 6 32 0 0 60 1 128 5000 0 0 158",
             "chirpCfg 0 0 0 0 0 0 0 1", "chirpCfg 1 1 0 0 0 0 0 4", "advFrameCfg 2 0 0 1 0",
             "subFrameCfg 0 0 0 2 16 10 0 1 1 30", "subFrameCfg 1 0 0 2 16 10 0 2 1 30",
             *BASE[BASE.index("guiMonitor -1 1 0 0 0 0 0"):]]
    result = check(lines)
    second = line_of(lines, "subFrameCfg 1")
    assert any("one burst" in f.message for f in errors_at(result, second)), result.errors
    ok = check([line.replace("0 2 1 30", "0 1 1 30") for line in lines])
    assert ok.accepted, ok.errors
    assert ok.config.num_subframes == 2 and ok.derived["frame_period_ms"] == 60.0
    missing = check([line for line in lines if not line.startswith("subFrameCfg 1")])
    assert any("subframe 1 has no subFrameCfg" in f.message for f in missing.errors)


def test_subframe_numbers_beyond_the_advanced_frame_are_refused():
    model = FirmwareModel()
    for line in ("dfeDataOutputMode 3", "advFrameCfg 2 0 0 1 0"):
        assert model.execute(line).ok
    assert model.execute("subFrameCfg 3 0 0 2 16 10 0 1 1 30", 5).lines == ("Error: Invalid subframe number.", "Error -1")
    assert model.execute("frameCfg 0 1 16 0 30 1 0", 6).lines == (
        "Error: Configuration is valid only if the DFE Output Mode is Chirp", "Error -1")


WARNINGS = [
    ("if-bandwidth", ["cfarFovCfg -1 0 0.2 12"], "cfarFovCfg -1 0", "IF bandwidth"),
    ("cfar-noise-shift", ["cfarCfg -1 0 2 8 4 4 0 15.0 1"], "cfarCfg -1 0", "noiseDiv"),
    ("fov-empty", ["aoaFovCfg -1 10 -10 -65 65"], "aoaFovCfg", "lets no point through"),
    ("blank-time", ["frameCfg 0 2 64 0 12.0 1 0"], "frameCfg", "blank time"),
    ("wire-time", ["guiMonitor -1 1 1 1 0 0 1"], "guiMonitor", "overruns the data port"),
    ("multi-obj-threshold", ["multiObjBeamForming -1 1 1.5"], "multiObjBeamForming", "fraction"),
]


@pytest.mark.parametrize(("rule", "changes", "at", "fragment"), WARNINGS, ids=[w[0] for w in WARNINGS])
def test_warning_names_the_line_and_keeps_the_file_accepted(rule, changes, at, fragment):
    lines = edit(BASE, *changes)
    result = check(lines)
    assert result.accepted, result.errors
    assert any(fragment in w.message and w.line == line_of(lines, at) for w in result.warnings), result.warnings


def test_at_most_32_chirps_per_loop():
    chirps = [f"chirpCfg {i} {i} 0 0 0 0 0 {1 << (i % 3)}" for i in range(33)]
    lines = [line for line in BASE if not line.startswith("chirpCfg")]
    at = line_of(lines, "frameCfg")
    lines[at - 1:at] = [*chirps, "frameCfg 0 32 2 0 66.667 1 0"]
    result = check(lines)
    frame = line_of(lines, "frameCfg")
    assert any("at most 32" in f.message and f.command == "frameCfg" for f in errors_at(result, frame)), result.errors


@pytest.mark.parametrize(("changes", "drop", "fragment"), [
    ([], ("dfeDataOutputMode",), "no dfeDataOutputMode"),
    ([], ("frameCfg",), "no frameCfg"),
    (["adcCfg 3 3"], (), "numADCBits 3 must be 0..2"),
    (["lowPower 0 2"], (), "lpAdcMode 2"),
    (["dfeDataOutputMode 2"], (), "continuous"),
], ids=["dfe-mode-missing", "frame-missing", "adc-range", "low-power", "continuous-mode"])
def test_missing_or_unsupported_basics(changes, drop, fragment):
    result = check(edit(BASE, *changes, drop=drop))
    assert any(fragment in f.message for f in result.errors), result.errors


def test_advanced_frame_needs_one_to_four_subframes():
    lines = ["dfeDataOutputMode 3", "channelCfg 15 7 0", "adcCfg 2 1", "advFrameCfg 5 0 0 1 0",
             *BASE[BASE.index("guiMonitor -1 1 0 0 0 0 0"):]]
    result = check(lines)
    assert any("numOfSubFrames 5 must be 1..4" in f.message and f.line == 4 for f in result.errors), result.errors
