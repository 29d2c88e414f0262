"""The out-of-box demo's CLI and sensor state, one line at a time: one model of the firmware for the validator and
the emulator.

`FirmwareModel.execute(line)` takes one CLI line exactly as the firmware receives it (no line end) and returns what
the firmware prints after echoing it (`Reply`), while keeping what the firmware keeps: the mmWave extension's stored
profiles, chirps and frame, the demo's per-subframe settings with their "pending" flags, the sensor state
(INIT/OPENED/STARTED/STOPPED), the data-port baud, and the configuration in force while the sensor runs
(`running`). Every problem it meets is kept as a `Finding` naming the causing line: the CLI-time refusals, the
`sensorStart`-time rules of `rules.py` (cited at the line whose values break them), and the validator's stricter
reading of arguments (a token such as `1.5` where the firmware's `atoi` wants an integer is answered `Done` by the
firmware but is an error here: the firmware silently reads 1).

It knows nothing of UARTs: the banner, the echo, the `\\n\\r` line ends and the `mmwDemo:/>` prompt belong to the
emulator. Behaviour follows the SDK 3.5.0.4 sources (`utils/cli/src/cli.c`, `cli_mmwave.c`, the demos'
`mmw_cli.c` and `main.c`); where the source is silent the choice is documented at the handler.

This module does the CLI utility's part: it splits the line, checks the argument count, the tokens and the
subFrameIdx, and hands the values to the command's handler in `DISPATCH`. The handlers live in modules named for
what they configure (`firmware_sensor`, `firmware_frontend`, `firmware_chain`, `firmware_monitoring`) and work on
the plain state of `firmware_state`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from hil.radar import firmware_chain as chain
from hil.radar import firmware_frontend as frontend
from hil.radar import firmware_monitoring as monitoring
from hil.radar import firmware_sensor as sensor
from hil.radar.config import RadarConfig
from hil.radar.firmware_state import (
    BLANK,
    DONE,
    HALTED,
    SKIPPED,
    USAGE,
    FirmwareState,
    Handler,
    Reply,
    SensorState,
    error,
    ignored,
)
from hil.radar.grammar import (
    COMMANDS,
    MAX_LINE_BYTES,
    MAX_TOKENS,
    CommandSpec,
    Firmware,
    c_atoi,
    c_value,
    commands_for,
    strict_problem,
    tokenize,
)
from hil.radar.records import DEFAULT_DATA_BAUD, SUBFRAME_SLOTS
from hil.radar.rules import Finding

__all__ = ["Firmware", "SensorState", "Reply", "FirmwareModel", "RadarConfig", "Finding", "DISPATCH", "run_lines"]

#: Every command of both images and its handler, grouped by what the command configures.
DISPATCH: Mapping[str, Handler] = {
    # The sensor's life, what the firmware tells about itself, its data port (firmware_sensor).
    "sensorStart": sensor.sensor_start,
    "sensorStop": sensor.sensor_stop,
    "help": sensor.help_,
    "version": sensor.version,
    "queryDemoStatus": sensor.query_demo_status,
    "configDataPort": sensor.config_data_port,
    # The RF front end, as the mmWave extension stores it until flushCfg (firmware_frontend).
    "flushCfg": frontend.flush_cfg,
    "dfeDataOutputMode": frontend.dfe_data_output_mode,
    "channelCfg": frontend.channel_cfg,
    "adcCfg": frontend.adc_cfg,
    "lowPower": frontend.low_power,
    "profileCfg": frontend.profile_cfg,
    "chirpCfg": frontend.chirp_cfg,
    "frameCfg": frontend.frame_cfg,
    "advFrameCfg": frontend.adv_frame_cfg,
    "subFrameCfg": frontend.sub_frame_cfg,
    "contModeCfg": frontend.cont_mode_cfg,
    "bpmCfgAdvanced": frontend.bpm_cfg_advanced,
    # The demo's processing chain, per subframe (firmware_chain).
    "guiMonitor": chain.gui_monitor,
    "cfarCfg": chain.cfar_cfg,
    "multiObjBeamForming": chain.multi_obj_beam_forming,
    "calibDcRangeSig": chain.calib_dc_range_sig,
    "clutterRemoval": chain.clutter_removal,
    "aoaFovCfg": chain.aoa_fov_cfg,
    "cfarFovCfg": chain.cfar_fov_cfg,
    "extendedMaxVelocity": chain.extended_max_velocity,
    "adcbufCfg": chain.adcbuf_cfg,
    "lvdsStreamCfg": chain.lvds_stream_cfg,
    "bpmCfg": chain.bpm_cfg,
    # Calibration and monitoring, common to all subframes (firmware_monitoring).
    "compRangeBiasAndRxChanPhase": monitoring.comp_range_bias_and_rx_chan_phase,
    "measureRangeBiasAndRxChanPhase": monitoring.measure_range_bias_and_rx_chan_phase,
    "CQRxSatMonitor": monitoring.cq_rx_sat_monitor,
    "CQSigImgMonitor": monitoring.cq_sig_img_monitor,
    "analogMonitor": monitoring.analog_monitor,
    "calibData": monitoring.calib_data,
}


class FirmwareModel:
    """The out-of-box demo's CLI and sensor state, one line at a time; used by the validator and the emulator."""

    def __init__(
        self,
        firmware: Firmware = Firmware.XWR64XX_AOP,
        data_baud: int = DEFAULT_DATA_BAUD,
        *,
        die: tuple[int, int, int, int] = (3837693, 7, 19, 9),   # lot, wafer, die X, die Y (the SDK test log's)
    ) -> None:
        self._fw = FirmwareState(Firmware(firmware), data_baud, die)
        self._commands = commands_for(self._fw.firmware)

    # --- the contract ---------------------------------------------------------------------------------------------

    @property
    def firmware(self) -> Firmware:
        return self._fw.firmware

    @property
    def state(self) -> SensorState:
        return self._fw.sensor

    @property
    def data_baud(self) -> int:
        return self._fw.data_baud

    @property
    def halted(self) -> bool:
        return self._fw.halted

    @property
    def running(self) -> RadarConfig | None:
        """The configuration in force while STARTED (dynamic commands sent since are applied), else None."""
        return self._fw.running if self._fw.sensor is SensorState.STARTED else None

    @property
    def attempted(self) -> RadarConfig | None:
        """The configuration the last sensorStart assembled, whether or not the sensor started with it."""
        return self._fw.attempted

    @property
    def findings(self) -> list[Finding]:
        """Every finding so far (errors and warnings), each with the line number that caused it."""
        return list(self._fw.findings)

    @property
    def version_platform(self) -> str:
        """The platform `version` prints: the AOP build overrides it with "xWR68xx_AOP"."""
        return sensor.version_platform(self._fw.firmware)

    def banner(self) -> tuple[str, ...]:
        """The lines the firmware prints at boot, before its first prompt."""
        return sensor.banner(self._fw.firmware)

    def execute(self, line: str, line_no: int | None = None) -> Reply:
        """Answer one CLI line as the firmware would; `line_no` is what findings cite."""
        fw = self._fw
        fw.line_no = line_no
        if fw.halted:
            return HALTED
        line = line.split("\x00", 1)[0]               # the CLI works on C strings
        raw = line.encode("utf-8", "replace")
        if len(raw) > MAX_LINE_BYTES:
            fw.note(None, f"the line is {len(raw)} bytes; the CLI reads at most {MAX_LINE_BYTES} and takes the rest "
                          f"as the next command")
            line = raw[:MAX_LINE_BYTES].decode("utf-8", "ignore")
        if line.startswith("%"):
            return SKIPPED
        tokens = tokenize(line)
        if not tokens:
            return BLANK
        name = tokens[0]
        if len(tokens) > MAX_TOKENS:
            fw.note(name, f"{len(tokens)} tokens; the CLI keeps at most {MAX_TOKENS} (the command word included)")
            tokens = tokens[:MAX_TOKENS]
        spec = self._commands.get(name)
        if spec is None:
            self._unknown(name, tokens[1:])
            return Reply((f"'{name}' is not recognized as a CLI command",), ok=False)
        return self._run(spec, tokens[1:])

    # --- the CLI utility's part: argument count, argument tokens, subFrameIdx -------------------------------------

    def _run(self, spec: CommandSpec, args: list[str]) -> Reply:
        """Check the arguments as the CLI and the demo's helpers do, then hand the values to the command's handler."""
        fw = self._fw
        fw.argc = len(args)
        refusal = self._refusal(spec, args)
        if refusal is not None:
            return refusal
        # `args` may be longer than `spec.args` (extra ones, noted by _refusal) or shorter (optional ones).
        for token, arg in zip(args, spec.args, strict=False):
            problem = strict_problem(token, arg)
            if problem is not None:
                value = c_value(token, arg.kind)
                shown = f"{value:g}" if isinstance(value, float) else f"{value}"
                fw.note(spec.name, f"{problem}; the firmware does not check and reads it as {shown}")
        values = [c_value(t, a.kind) for t, a in zip(args, spec.args, strict=False)]
        if spec.subframe_arg:
            subframe = (c_atoi(args[0]) + 128) % 256 - 128     # (int8_t) atoi(argv[1])
            if subframe >= SUBFRAME_SLOTS:
                fw.note(spec.name, f"subFrameIdx {subframe} must be -1 (all) or 0..3")
                return error("Error: Subframe number is invalid")
            if subframe < -1:
                fw.note(spec.name, f"subFrameIdx {subframe} must be -1 (all) or 0..3; the firmware does not check "
                                   f"negative values and writes outside its subframe table")
                return DONE
            values[0] = subframe
        return DISPATCH[spec.name](fw, spec, values)

    def _refusal(self, spec: CommandSpec, args: list[str]) -> Reply | None:
        """What the firmware answers when the sensor state or the argument count stops the command, else None."""
        fw = self._fw
        if spec.not_after_start and fw.sensor is SensorState.STARTED:
            fw.note(spec.name, "this command is not allowed while the sensor runs: the firmware ignores it", "warning")
            return ignored("This command is not allowed after sensor has started")
        expected = spec.arg_count
        if spec.argc_checked and len(args) != expected:
            fw.note(spec.name, f"takes {expected} argument{'s' if expected != 1 else ''} ({spec.usage()}), got "
                               f"{len(args)}: the firmware answers 'Error -1'")
            return USAGE
        if not spec.argc_checked and len(args) < expected - spec.optional_args:
            # configDataPort and calibData read argv without checking argc: the handler reads past the table.
            fw.note(spec.name, f"takes {expected} arguments ({spec.usage()}), got {len(args)}; the firmware does not "
                               f"check and reads past its arguments, which halts it")
            fw.halted = True
            return HALTED
        if len(args) > expected:
            fw.note(spec.name, f"{len(args) - expected} extra argument(s) ignored by the firmware ({spec.usage()})",
                    "warning")
        return None

    def _unknown(self, name: str, args: list[str]) -> None:
        """Note why `name` is not a command of this image: the other image's, bpmCfg on the AOP, or none at all."""
        fw = self._fw
        other = COMMANDS.get(name)
        shown = name if len(name) <= 40 else name[:37] + "..."
        if name == "bpmCfg" and fw.firmware is Firmware.XWR64XX_AOP:
            enabled = len(args) >= 2 and c_atoi(args[1]) != 0
            if not enabled:
                fw.note(name, "the AOP image has no bpmCfg ('not recognized'); harmless here: it disables BPM, which "
                              "the AOP image never uses", "warning")
                return
            fw.note(name, "the AOP image has no bpmCfg and cannot run BPM-MIMO: this cfg is for the xwr68xx image")
            return
        if other is not None:
            fw.note(name, f"{name} exists only in the {', '.join(sorted(f.value for f in other.firmwares))} image")
        else:
            fw.note(shown, f"'{shown}' is not a command of the SDK 3.5 out-of-box demo (a cfg for other firmware, or "
                           f"a misspelling)")

def run_lines(lines: Sequence[str], firmware: Firmware = Firmware.XWR64XX_AOP) -> FirmwareModel:
    """A fresh model that has executed `lines` (numbered from 1)."""
    model = FirmwareModel(firmware)
    for number, text in enumerate(lines, start=1):
        model.execute(text, number)
    return model
