"""The sensor's life as the demo's CLI drives it (`demo/xwr64xx/mmw/mmw_cli.c`, `main.c`): `sensorStart` and
`sensorStop`, what the firmware tells about itself (the boot banner, `version`, `help`, `queryDemoStatus`) and the
data port it streams on (`configDataPort`).

`sensorStart` is where the stored configuration is judged: it assembles a `RadarConfig` from the stores, runs the
start stages of `rules.py` on it (each violation becomes a finding at the line that causes it), and either starts
the sensor (the pending settings are consumed) or answers as the firmware does when a stage fails: `Error -1`, an
exception, or a silent halt.
"""

from __future__ import annotations

from dataclasses import replace

from hil.radar import rules
from hil.radar.config import RadarConfig
from hil.radar.firmware_state import DONE, HALTED, FirmwareState, Reply, SensorState, Severity, error, ignored
from hil.radar.grammar import CommandSpec, Firmware, Source, commands_for
from hil.radar.records import SUBFRAME_SLOTS, Number
from hil.radar.rules import Finding, Outcome, Violation

SDK_VERSION = "03.05.00.04"
MAX_DATA_BAUD = 3_125_000            # MMWDEMO_DATAUART_MAX_BAUDRATE_SUPPORTED
INIT_CALIBRATION_LINE = "Debug: Init Calibration Status = 0x1ffe"   # as the SDK 3.5 test logs show on ES2.0

#: `version` output after the platform line: the SDK 3.5 test log of an IWR6843 ES2.0 (xR64 profile_3d log).
_VERSION_LINES = (
    f"mmWave SDK Version      : {SDK_VERSION}",
    "Device Info             : {device} ES 02.00",
    "RF F/W Version          : 06.03.02.06.20.08.11",
    "RF F/W Patch            : 00.00.00.00.00.00.00",
    "mmWaveLink Version      : 01.02.06.06",
    "Lot number              : {lot}",
    "Wafer number            : {wafer}",
    "Die coordinates in wafer: X = {x}, Y = {y}",
)

# Where MmwDemo_debugAssert fires when channelCfg/adcCfg/lowPower change after the first start (the demo's
# sensorStart handler). The line numbers are estimates from the source layout, not read off a build.
_OPEN_CFG_ASSERT = {
    Firmware.XWR64XX_AOP: {"channelCfg": "mmw_cli.c, line 244", "lowPower": "mmw_cli.c, line 251",
                           "adcCfg": "mmw_cli.c, line 257"},
    Firmware.XWR68XX: {"channelCfg": "mmw_cli.c, line 253", "lowPower": "mmw_cli.c, line 260",
                       "adcCfg": "mmw_cli.c, line 266"},
}

# The demo's per-subframe settings: which a start consumes (dynamic) and which a stop clears (static).
_DYNAMIC_SLOT_FIELDS = ("gui", "cfar_range", "cfar_doppler", "fov_range", "fov_doppler", "multi_obj", "calib_dc",
                        "clutter", "aoa_fov", "ext_max_vel")
_STATIC_SLOT_FIELDS = ("adcbuf", "lvds", "bpm")
_COMMON_DYNAMIC = ("comp_range_bias", "measure_range_bias")
_COMMON_STATIC = ("analog_monitor",)
_FIELD_COMMAND = {
    "gui": "guiMonitor", "cfar_range": "cfarCfg (procDirection 0)", "cfar_doppler": "cfarCfg (procDirection 1)",
    "fov_range": "cfarFovCfg (procDirection 0)", "fov_doppler": "cfarFovCfg (procDirection 1)",
    "multi_obj": "multiObjBeamForming", "calib_dc": "calibDcRangeSig", "clutter": "clutterRemoval",
    "aoa_fov": "aoaFovCfg", "ext_max_vel": "extendedMaxVelocity", "adcbuf": "adcbufCfg", "lvds": "lvdsStreamCfg",
    "bpm": "bpmCfg", "comp_range_bias": "compRangeBiasAndRxChanPhase",
    "measure_range_bias": "measureRangeBiasAndRxChanPhase", "analog_monitor": "analogMonitor",
}


# --- what the firmware tells about itself, and its data port ---------------------------------------------------------

def banner(firmware: Firmware) -> tuple[str, ...]:
    """The lines the firmware prints at boot, before its first prompt."""
    stars = "*" * 42
    return (stars, f"{firmware.platform} MMW Demo {SDK_VERSION}", stars)


def version_platform(firmware: Firmware) -> str:
    """The platform `version` prints: the AOP build overrides it with "xWR68xx_AOP"."""
    return "xWR68xx_AOP" if firmware is Firmware.XWR64XX_AOP else "xWR68xx"


def version(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    lot, wafer, x, y = fw.die
    device = "IWR68XX QM non-secure AOP" if fw.firmware is Firmware.XWR64XX_AOP else "IWR68XX QM non-secure"
    body = tuple(text.format(device=device, lot=lot, wafer=wafer, x=x, y=y) for text in _VERSION_LINES)
    return Reply((f"Platform                : {version_platform(fw.firmware)}", *body, "Done"), ok=True)


def help_(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    commands = commands_for(fw.firmware).values()
    lines = [f"{s.name}: {' '.join(f'<{a.name}>' for a in s.args) or 'No arguments'}"
             for s in commands if s.source is Source.DEMO]
    lines += ["*" * 52, "mmWave Extension Help", "*" * 52]
    lines += [f"{s.name}: No help available" for s in commands if s.source is Source.MMWAVE]
    return Reply(tuple(lines), ok=True)


def query_demo_status(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    return Reply((f"Sensor State: {int(fw.sensor)}", f"Data port baud rate: {fw.data_baud}", "Done"), ok=True)


def config_data_port(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    baud = int(values[0]) & 0xFFFFFFFF                             # (uint32_t) atoi
    ack = values[1] != 0
    if baud > MAX_DATA_BAUD:
        shown = baud - (1 << 32) if baud >= 1 << 31 else baud
        fw.note(spec.name, f"baudrate {shown} exceeds the firmware's {MAX_DATA_BAUD}: ignored", "warning")
        return ignored(f"Invalid baud rate ({shown}) specified")
    lines: list[str] = []
    changed = None
    if baud != fw.data_baud:
        if baud == 0:
            fw.note(spec.name, "baudrate 0: the data UART cannot be opened")
            return error("Error: Unable to open the Logging UART Instance")
        fw.data_baud = changed = baud
        lines.append(f"Data port baud rate changed to {baud}")
    return Reply((*lines, "Done"), ok=True, data_baud=changed, ack_ping=ack)


# --- stop and start --------------------------------------------------------------------------------------------------

def sensor_stop(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.sensor is not SensorState.STARTED:
        return ignored("Sensor is already stopped")
    for pending in fw.demo.pending:
        pending.difference_update(_STATIC_SLOT_FIELDS)
    fw.demo.common_pending.difference_update(_COMMON_STATIC)
    fw.last_run = fw.running
    fw.running = None
    fw.sensor = SensorState.STOPPED
    return DONE


def sensor_start(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    reconfigure = fw.argc != 1                     # "sensorStart 0" restarts the last run as it was
    if not reconfigure and values[0] != 0:
        fw.note(spec.name, "sensorStart takes no argument (reconfigure) or 0 (restart as configured)")
        return error("Error: Reconfig is not supported, only argument of 0 is",
                     "(do not reconfig, just re-start the sensor) valid")
    refusal = _refusal(fw, spec, reconfigure)
    if refusal is not None:
        return refusal
    if reconfigure:
        config = fw.attempted = _assemble(fw)
    else:
        # Only a STOPPED sensor gets here (a first start needs the full configuration, and that is pending), and
        # every stop keeps the run it ended.
        assert fw.last_run is not None
        config = fw.last_run
    first_open = fw.sensor is SensorState.INIT
    reply = _start_checks(fw, config, first_open, reconfigure)
    if reply is not None:
        if first_open and fw.sensor is SensorState.OPENED:   # RF init ran and reported before the failure
            return replace(reply, lines=(INIT_CALIBRATION_LINE, *reply.lines))
        return reply
    fw.sensor = SensorState.STARTED
    fw.running = config
    for pending in fw.demo.pending:
        pending.difference_update(_DYNAMIC_SLOT_FIELDS)
    fw.demo.common_pending.difference_update(_COMMON_DYNAMIC)
    return Reply((INIT_CALIBRATION_LINE, "Done") if first_open else ("Done",), ok=True)


def _refusal(fw: FirmwareState, spec: CommandSpec, reconfigure: bool) -> Reply | None:
    """What the demo answers when the sensor state and the pending settings do not allow this start, else None."""
    n = _num_subframes(fw)
    missing = _missing(fw, n)
    if fw.sensor in (SensorState.INIT, SensorState.OPENED) and missing:
        fw.note(spec.name, "the first start needs the full configuration; missing: " + ", ".join(missing))
        _preview(fw, _assemble(fw))
        return error("Error: Full configuration must be provided before sensor can be started the first time")
    if fw.sensor is SensorState.STARTED:
        fw.note(spec.name, "the sensor is already running: nothing changes", "warning")
        return ignored("Sensor is already started")
    if not reconfigure:
        if not _any_pending(fw, n):
            return None
        if not missing:
            fw.note(spec.name, "a full new configuration was sent: 'sensorStart 0' would not apply it; use "
                               "'sensorStart'")
            return error('Error: You have provided complete new configuration, issue "sensorStart" (without '
                         'argument) if you want it to take effect')
        fw.note(spec.name, "a partial configuration was sent since the stop; it cannot be undone: send the full "
                           "configuration and 'sensorStart'")
        return _partial_error()
    if not missing:
        return None
    if not _any_pending(fw, n):
        fw.note(spec.name, "no configuration since the stop: use 'sensorStart 0' or send the full configuration")
        return error('Error: You have provided no configuration, issue "sensorStart 0" OR provide full '
                     'configuration and issue "sensorStart"')
    fw.note(spec.name, "a partial configuration since the stop; missing: " + ", ".join(missing))
    return _partial_error()


def _partial_error() -> Reply:
    return error("Error: You have provided partial configuration between stop and this command and partial "
                 'configuration cannot be undone.Issue the full configuration and do "sensorStart" ')


def _num_subframes(fw: FirmwareState) -> int:
    adv_frame = fw.mmwave.adv_frame
    if fw.mmwave.dfe_mode == 3 and adv_frame is not None:
        return max(0, min(adv_frame.num_subframes, SUBFRAME_SLOTS))
    return 1


def _missing(fw: FirmwareState, n: int) -> list[str]:
    """The mandatory commands not pending, e.g. ["guiMonitor (subframe 1)", "analogMonitor"]."""
    static = _STATIC_SLOT_FIELDS if fw.firmware is Firmware.XWR68XX else ("adcbuf", "lvds")
    missing = []
    for name in _DYNAMIC_SLOT_FIELDS + static:
        absent = [i for i in range(n) if name not in fw.demo.pending[i]]
        if absent:
            where = "" if n == 1 else f" (subframe {', '.join(map(str, absent))})"
            missing.append(_FIELD_COMMAND[name] + where)
    missing += [_FIELD_COMMAND[c] for c in _COMMON_DYNAMIC + _COMMON_STATIC if c not in fw.demo.common_pending]
    return missing


def _any_pending(fw: FirmwareState, n: int) -> bool:
    return any(fw.demo.pending[i] for i in range(n)) or bool(fw.demo.common_pending)


def _assemble(fw: FirmwareState) -> RadarConfig:
    """The configuration the stores hold, as a start hands it to the RF and the data path."""
    n = _num_subframes(fw)
    store, demo = fw.mmwave, fw.demo
    return RadarConfig(
        firmware=fw.firmware, dfe_mode=store.dfe_mode, channel=store.channel, adc=store.adc,
        low_power=store.low_power, profiles=tuple(store.profiles), chirps=tuple(store.chirps),
        frame=store.frame, adv_frame=store.adv_frame,
        subframe_cfgs=tuple(store.subframe_cfgs[:n]) if store.dfe_mode == 3 else (),
        demo=tuple(demo.slots[:n]), comp_range_bias=demo.comp_range_bias,
        measure_range_bias=demo.measure_range_bias, analog_monitor=demo.analog_monitor,
        cq_rx_sat=tuple(demo.cq_rx_sat[k] for k in sorted(demo.cq_rx_sat)),
        cq_sig_img=tuple(demo.cq_sig_img[k] for k in sorted(demo.cq_sig_img)),
        calib_data=demo.calib_data, cont_mode=store.cont_mode, bpm_advanced=tuple(store.bpm_advanced),
        data_baud=fw.data_baud,
    )


def _preview(fw: FirmwareState, config: RadarConfig) -> None:
    """Note what the start-time rules would also say once the missing commands are sent (no state changes)."""
    fw.attempted = config
    for stage in (rules.link_rules, rules.parser_rules, rules.datapath_rules, rules.warning_rules):
        for v in stage(config):
            _note_violation(fw, v)


def _start_checks(fw: FirmwareState, config: RadarConfig, first_open: bool, reconfigure: bool) -> Reply | None:
    """Run the start stages; note every violation; return the firmware's reply if the start fails."""
    stages: list[list[Violation]] = []
    if first_open:
        stages.append(rules.open_rules(config))
    else:
        stages.append(_open_cfg_changes(fw, config))
    if reconfigure:
        link = rules.link_rules(config)
        parser = rules.parser_rules(config)
        profile_ids = sorted({s.profile.profile_id for s in config.subframes if s.profile is not None})
        parser += rules.monitor_rules(config, profile_ids) + rules.adcbuf_rules(config)
        stages += [link, parser, rules.datapath_rules(config), rules.warning_rules(config)]
    failure: Violation | None = None
    for stage in stages:
        for v in stage:
            _note_violation(fw, v)
            if failure is None and v.outcome is not Outcome.WARNING:
                failure = v
    if first_open and not any(v.outcome is not Outcome.WARNING for v in stages[0]):
        fw.opened = (config.channel, config.adc, config.low_power)
        fw.sensor = SensorState.OPENED
    if failure is None:
        return None
    if failure.outcome is Outcome.ERROR:
        return error()
    fw.halted = True
    if failure.outcome is Outcome.EXCEPTION:
        return Reply((f"Exception: {failure.where}.",), ok=False, halted=True)
    return HALTED


def _open_cfg_changes(fw: FirmwareState, config: RadarConfig) -> list[Violation]:
    """Later starts compare channelCfg, adcCfg and lowPower with the first start's; a difference asserts."""
    out: list[Violation] = []
    if fw.opened is None:                          # never: a sensor past INIT has been opened
        return out
    names = ("channelCfg", "adcCfg", "lowPower")
    for name, before, now in zip(names, fw.opened, (config.channel, config.adc, config.low_power), strict=True):
        if (before.values() if before else None) != (now.values() if now else None):
            shown = now.to_line() if now else f"no {name} (cleared by flushCfg)"
            was = before.to_line() if before else "none"
            out.append(Violation(
                "open-config-changed", Outcome.EXCEPTION, name, now.line if now else None,
                f"'{shown}' differs from the first start's '{was}'; these settings take effect only after a power "
                f"cycle", where=_OPEN_CFG_ASSERT[fw.firmware][name]))
    return out


def _note_violation(fw: FirmwareState, v: Violation) -> None:
    """A start-time violation as a finding at the line that causes it, saying what the firmware does."""
    at = "sensorStart" if fw.line_no is None else f"sensorStart (line {fw.line_no})"
    if v.outcome is Outcome.ERROR:
        message = f"{v.message}. The firmware checks this at {at} and answers 'Error -1'"
    elif v.outcome is Outcome.EXCEPTION:
        message = f"{v.message}. At {at} the firmware prints 'Exception: {v.where}.' and halts until reset"
    elif v.outcome is Outcome.HALT:
        message = f"{v.message}. At {at} the firmware halts without a reply until reset"
    else:
        message = v.message
    severity: Severity = "warning" if v.outcome is Outcome.WARNING else "error"
    if v.line is None:
        fw.findings.append(Finding(fw.line_no, "sensorStart", f"{v.command}: {message}", severity))
    else:
        fw.findings.append(Finding(v.line, v.command, message, severity))
