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
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from hil.radar import rules
from hil.radar.config import DemoSubframe, RadarConfig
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
from hil.radar.records import (
    DEFAULT_DATA_BAUD,
    SUBFRAME_SLOTS,
    AdcBufCfg,
    AdcCfg,
    AdvFrameCfg,
    AnalogMonitor,
    AoaFov,
    BpmCfg,
    BpmCfgAdvanced,
    CalibData,
    CalibDcRangeSig,
    CfarCfg,
    ChannelCfg,
    Chirp,
    ClutterRemoval,
    CompRangeBias,
    ContModeCfg,
    CqRxSatMonitor,
    CqSigImgMonitor,
    ExtendedMaxVelocity,
    FovWindow,
    FrameCfg,
    GuiMonitor,
    LowPower,
    LvdsStreamCfg,
    MeasureRangeBias,
    MultiObjBeamForming,
    Profile,
    SubFrameCfg,
)
from hil.radar.rules import Finding, Outcome, Violation

__all__ = ["Firmware", "SensorState", "Reply", "FirmwareModel", "RadarConfig", "Finding", "encode_mmwave_error"]

SDK_VERSION = "03.05.00.04"
MAX_DATA_BAUD = 3_125_000            # MMWDEMO_DATAUART_MAX_BAUDRATE_SUPPORTED
MAX_PROFILES = 4                     # MMWAVE_MAX_PROFILE
MMWAVE_ENOTFOUND = -3124             # MMWAVE_ERRNO_BASE (-3100) - 24
INIT_CALIBRATION_LINE = "Debug: Init Calibration Status = 0x1ffe"   # as the SDK 3.5 test logs show on ES2.0

# Where MmwDemo_debugAssert fires when channelCfg/adcCfg/lowPower change after the first start (the demo's
# sensorStart handler). The line numbers are estimates from the source layout, not read off a build.
_OPEN_CFG_ASSERT = {
    Firmware.XWR64XX_AOP: {"channelCfg": "mmw_cli.c, line 244", "lowPower": "mmw_cli.c, line 251",
                           "adcCfg": "mmw_cli.c, line 257"},
    Firmware.XWR68XX: {"channelCfg": "mmw_cli.c, line 253", "lowPower": "mmw_cli.c, line 260",
                       "adcCfg": "mmw_cli.c, line 266"},
}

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


class SensorState(enum.IntEnum):
    """What `queryDemoStatus` prints as "Sensor State: N"."""

    INIT = 0
    OPENED = 1
    STARTED = 2
    STOPPED = 3


@dataclass(frozen=True)
class Reply:
    """What the firmware prints after echoing one command line, in order, without line ends."""

    lines: tuple[str, ...]
    ok: bool                          # the handler returned 0 (Done / Ignored + Done / Skipped / a blank line)
    error_code: int | None = None     # the N of "Error N"
    halted: bool = False              # the firmware stopped; an EXCEPTION halt ends in "Exception: <file>, line N."
    data_baud: int | None = None      # configDataPort changed the data port to this baud
    ack_ping: bool = False            # configDataPort asked for 16 x 0xFF on the data port


DONE = Reply(("Done",), ok=True)
SKIPPED = Reply(("Skipped",), ok=True)
BLANK = Reply((), ok=True)
HALTED = Reply((), ok=False, halted=True)


def _error(*messages: str, code: int = -1) -> Reply:
    return Reply((*messages, f"Error {code}"), ok=False, error_code=code)


def _ignored(message: str) -> Reply:
    return Reply((f"Ignored: {message}", "Done"), ok=True)


USAGE = _error("Error: Invalid usage of the CLI command")


def encode_mmwave_error(code: int, subsystem: int = 0, level: int = 2) -> int:
    """MMWave_encodeError: ((code & 0xFFFF) << 16) | (subsystem << 2) | level, as a signed 32-bit value."""
    value = ((code & 0xFFFF) << 16) | ((subsystem & 0x3FFF) << 2) | (level & 0x3)
    return value - (1 << 32) if value >= 1 << 31 else value


# The demo's per-subframe settings: which are consumed by a start (dynamic) and which a stop clears (static).
_DYNAMIC_SLOT_FIELDS = ("gui", "cfar_range", "cfar_doppler", "fov_range", "fov_doppler", "multi_obj", "calib_dc",
                        "clutter", "aoa_fov", "ext_max_vel")
_STATIC_SLOT_FIELDS = ("adcbuf", "lvds", "bpm")
_FIELD_COMMAND = {
    "gui": "guiMonitor", "cfar_range": "cfarCfg (procDirection 0)", "cfar_doppler": "cfarCfg (procDirection 1)",
    "fov_range": "cfarFovCfg (procDirection 0)", "fov_doppler": "cfarFovCfg (procDirection 1)",
    "multi_obj": "multiObjBeamForming", "calib_dc": "calibDcRangeSig", "clutter": "clutterRemoval",
    "aoa_fov": "aoaFovCfg", "ext_max_vel": "extendedMaxVelocity", "adcbuf": "adcbufCfg", "lvds": "lvdsStreamCfg",
    "bpm": "bpmCfg", "comp_range_bias": "compRangeBiasAndRxChanPhase",
    "measure_range_bias": "measureRangeBiasAndRxChanPhase", "analog_monitor": "analogMonitor",
}
_COMMON_DYNAMIC = ("comp_range_bias", "measure_range_bias")
_COMMON_STATIC = ("analog_monitor",)


class FirmwareModel:
    """The out-of-box demo's CLI and sensor state, one line at a time; used by the validator and the emulator."""

    def __init__(
        self,
        firmware: Firmware = Firmware.XWR64XX_AOP,
        data_baud: int = DEFAULT_DATA_BAUD,
        *,
        die: tuple[int, int, int, int] = (3837693, 7, 19, 9),   # lot, wafer, die X, die Y (the SDK test log's)
    ) -> None:
        self.firmware = Firmware(firmware)
        self._commands = commands_for(self.firmware)
        self._data_baud = data_baud
        self._die = die
        self._state = SensorState.INIT
        self._halted = False
        self._findings: list[Finding] = []
        self._opened: tuple[ChannelCfg | None, AdcCfg | None, LowPower | None] | None = None
        self._running: RadarConfig | None = None
        self._last_run: RadarConfig | None = None
        self.attempted: RadarConfig | None = None   # the configuration the last sensorStart assembled
        self._line_no: int | None = None
        self._argc = 0
        self._flush()
        self._slots: list[dict[str, object]] = [{} for _ in range(SUBFRAME_SLOTS)]
        self._pending: list[set[str]] = [set() for _ in range(SUBFRAME_SLOTS)]
        self._common: dict[str, object] = {}
        self._common_pending: set[str] = set()
        self._cq_rx_sat: dict[int, CqRxSatMonitor] = {}
        self._cq_sig_img: dict[int, CqSigImgMonitor] = {}
        self._calib_data: CalibData | None = None

    # --- the contract ---------------------------------------------------------------------------------------------

    @property
    def state(self) -> SensorState:
        return self._state

    @property
    def data_baud(self) -> int:
        return self._data_baud

    @property
    def halted(self) -> bool:
        return self._halted

    @property
    def running(self) -> RadarConfig | None:
        """The configuration in force while STARTED (dynamic commands sent since are applied), else None."""
        return self._running if self._state is SensorState.STARTED else None

    @property
    def findings(self) -> list[Finding]:
        """Every finding so far (errors and warnings), each with the line number that caused it."""
        return list(self._findings)

    @property
    def version_platform(self) -> str:
        """The platform `version` prints: the AOP build overrides it with "xWR68xx_AOP"."""
        return "xWR68xx_AOP" if self.firmware is Firmware.XWR64XX_AOP else "xWR68xx"

    def banner(self) -> tuple[str, ...]:
        """The lines the firmware prints at boot, before its first prompt."""
        stars = "*" * 42
        return (stars, f"{self.firmware.platform} MMW Demo {SDK_VERSION}", stars)

    def execute(self, line: str, line_no: int | None = None) -> Reply:
        """Answer one CLI line as the firmware would; `line_no` is what findings cite."""
        self._line_no = line_no
        if self._halted:
            return HALTED
        line = line.split("\x00", 1)[0]               # the CLI works on C strings
        raw = line.encode("utf-8", "replace")
        if len(raw) > MAX_LINE_BYTES:
            self._note(None, f"the line is {len(raw)} bytes; the CLI reads at most {MAX_LINE_BYTES} and takes the "
                             f"rest as the next command")
            line = raw[:MAX_LINE_BYTES].decode("utf-8", "ignore")
        if line.startswith("%"):
            return SKIPPED
        tokens = tokenize(line)
        if not tokens:
            return BLANK
        name = tokens[0]
        if len(tokens) > MAX_TOKENS:
            self._note(name, f"{len(tokens)} tokens; the CLI keeps at most {MAX_TOKENS} (the command word included)")
            tokens = tokens[:MAX_TOKENS]
        spec = self._commands.get(name)
        if spec is None:
            self._unknown(name, tokens[1:])
            return Reply((f"'{name}' is not recognized as a CLI command",), ok=False)
        return self._run(spec, tokens[1:])

    # --- dispatch --------------------------------------------------------------------------------------------------

    def _run(self, spec: CommandSpec, args: list[str]) -> Reply:
        self._argc = len(args)
        if spec.not_after_start and self._state is SensorState.STARTED:
            self._note(spec.name, "this command is not allowed while the sensor runs: the firmware ignores it",
                       "warning")
            return _ignored("This command is not allowed after sensor has started")
        expected = spec.arg_count
        if spec.argc_checked and len(args) != expected:
            self._note(spec.name, f"takes {expected} argument{'s' if expected != 1 else ''} "
                                  f"({spec.usage()}), got {len(args)}: the firmware answers 'Error -1'")
            return USAGE
        if not spec.argc_checked and len(args) < expected - spec.optional_args:
            # configDataPort and calibData read argv without checking argc: the handler reads past the table.
            self._note(spec.name, f"takes {expected} arguments ({spec.usage()}), got {len(args)}; the firmware does "
                                  f"not check and reads past its arguments, which halts it")
            self._halted = True
            return HALTED
        if len(args) > expected:
            self._note(spec.name, f"{len(args) - expected} extra argument(s) ignored by the firmware "
                                  f"({spec.usage()})", "warning")
        for token, arg in zip(args, spec.args):
            problem = strict_problem(token, arg)
            if problem is not None:
                value = c_value(token, arg.kind)
                self._note(spec.name, f"{problem}; the firmware does not check and reads it as {value:g}"
                           if isinstance(value, float) else
                           f"{problem}; the firmware does not check and reads it as {value}")
        values = [c_value(t, a.kind) for t, a in zip(args, spec.args)]
        if spec.subframe_arg:
            subframe = (c_atoi(args[0]) + 128) % 256 - 128     # (int8_t) atoi(argv[1])
            if subframe >= SUBFRAME_SLOTS:
                self._note(spec.name, f"subFrameIdx {subframe} must be -1 (all) or 0..3")
                return _error("Error: Subframe number is invalid")
            if subframe < -1:
                self._note(spec.name, f"subFrameIdx {subframe} must be -1 (all) or 0..3; the firmware does not "
                                      f"check negative values and writes outside its subframe table")
                return DONE
            values[0] = subframe
        handler: Callable[[CommandSpec, list], Reply] = getattr(self, "_cmd_" + spec.name)
        return handler(spec, values)

    def _unknown(self, name: str, args: list[str]) -> None:
        other = COMMANDS.get(name)
        shown = name if len(name) <= 40 else name[:37] + "..."
        if name == "bpmCfg" and self.firmware is Firmware.XWR64XX_AOP:
            enabled = len(args) >= 2 and c_atoi(args[1]) != 0
            if not enabled:
                self._note(name, "the AOP image has no bpmCfg ('not recognized'); harmless here: it disables BPM, "
                                 "which the AOP image never uses", "warning")
                return
            self._note(name, "the AOP image has no bpmCfg and cannot run BPM-MIMO: this cfg is for the xwr68xx image")
            return
        if other is not None:
            self._note(name, f"{name} exists only in the {', '.join(sorted(f.value for f in other.firmwares))} image")
        else:
            self._note(shown, f"'{shown}' is not a command of the SDK 3.5 out-of-box demo "
                              f"(a cfg for other firmware, or a misspelling)")

    # --- the mmWave extension --------------------------------------------------------------------------------------

    def _flush(self) -> None:
        self._dfe_mode: int | None = None
        self._channel: ChannelCfg | None = None
        self._adc: AdcCfg | None = None
        self._low_power: LowPower | None = None
        self._profiles: list[Profile] = []
        self._chirps: list[Chirp] = []
        self._frame: FrameCfg | None = None
        self._adv_frame: AdvFrameCfg | None = None
        self._subframe_cfgs: list[SubFrameCfg | None] = [None] * SUBFRAME_SLOTS
        self._cont_mode: ContModeCfg | None = None
        self._bpm_advanced: list[BpmCfgAdvanced] = []

    def _cmd_help(self, spec: CommandSpec, values: list) -> Reply:
        lines = [f"{s.name}: {' '.join(f'<{a.name}>' for a in s.args) or 'No arguments'}"
                 for s in self._commands.values() if s.source.value == "demo"]
        lines += ["*" * 52, "mmWave Extension Help", "*" * 52]
        lines += [f"{s.name}: No help available" for s in self._commands.values() if s.source.value == "mmwave"]
        return Reply(tuple(lines), ok=True)

    def _cmd_version(self, spec: CommandSpec, values: list) -> Reply:
        lot, wafer, x, y = self._die
        device = "IWR68XX QM non-secure AOP" if self.firmware is Firmware.XWR64XX_AOP else "IWR68XX QM non-secure"
        body = tuple(text.format(device=device, lot=lot, wafer=wafer, x=x, y=y) for text in _VERSION_LINES)
        return Reply((f"Platform                : {self.version_platform}", *body, "Done"), ok=True)

    def _cmd_flushCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._state is SensorState.STARTED:
            self._note(spec.name, "flushCfg while the sensor runs clears the stored configuration, not the running one",
                       "warning")
        self._flush()
        return DONE

    def _cmd_dfeDataOutputMode(self, spec: CommandSpec, values: list) -> Reply:
        mode = values[0]
        if mode not in (1, 2, 3):
            self._note(spec.name, f"modeType {mode} must be 1 (frame), 2 (continuous) or 3 (advanced frame)")
            return _error("Error: Invalid mode.")
        self._dfe_mode = mode
        return DONE

    def _cmd_channelCfg(self, spec: CommandSpec, values: list) -> Reply:
        self._channel = ChannelCfg.from_values(values, self._line_no)
        return DONE

    def _cmd_adcCfg(self, spec: CommandSpec, values: list) -> Reply:
        self._adc = AdcCfg.from_values(values, self._line_no)
        return DONE

    def _cmd_lowPower(self, spec: CommandSpec, values: list) -> Reply:
        self._low_power = LowPower.from_values(values, self._line_no)
        return DONE

    def _chirp_mode_error(self, spec: CommandSpec, message: str) -> Reply:
        mode = "never set (or cleared by flushCfg)" if self._dfe_mode is None else str(self._dfe_mode)
        self._note(spec.name, f"not valid in dfeDataOutputMode {mode}")
        return _error(message)

    def _cmd_profileCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode not in (1, 3):
            return self._chirp_mode_error(
                spec, "Error: Configuration is valid only if the DFE Output Mode is Frame or Advanced Frame")
        if len(self._profiles) >= MAX_PROFILES:
            self._note(spec.name, f"a fifth profile: the firmware keeps at most {MAX_PROFILES} (send flushCfg first)")
            return _error()
        profile = Profile.from_values(values, self._line_no)
        if any(p.profile_id == profile.profile_id for p in self._profiles):
            self._note(spec.name, f"profile {profile.profile_id} is defined again; chirps and the RF use this "
                                  f"latest definition", "warning")
        self._profiles.append(profile)
        return DONE

    def _cmd_chirpCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode not in (1, 3):
            return self._chirp_mode_error(spec, "Error: Configuration is valid only if the DFE Output Mode is Chirp")
        chirp = Chirp.from_values(values, self._line_no)
        if not any(p.profile_id == chirp.profile_id for p in self._profiles):
            code = encode_mmwave_error(MMWAVE_ENOTFOUND)
            self._note(spec.name, f"profileId {chirp.profile_id} names no profileCfg sent before it; the mmWave "
                                  f"module answers MMWAVE_ENOTFOUND ('Error {code}')")
            return _error(code=code)
        self._chirps.append(chirp)
        return DONE

    def _cmd_frameCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode != 1:
            return self._chirp_mode_error(spec, "Error: Configuration is valid only if the DFE Output Mode is Chirp")
        self._frame = FrameCfg.from_values(values, self._line_no)
        return DONE

    def _cmd_advFrameCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode != 3:
            return self._chirp_mode_error(
                spec, "Error: Configuration is valid only if the DFE Output Mode is Advanced Frame")
        self._adv_frame = AdvFrameCfg.from_values(values, self._line_no)
        return DONE

    def _cmd_subFrameCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode != 3:
            return self._chirp_mode_error(
                spec, "Error: Configuration is valid only if the DFE Output Mode is Advanced Frame")
        number = values[0] & 0xFF                                  # (uint8_t) atoi
        count = self._adv_frame.num_subframes if self._adv_frame else 0
        if number > count:
            self._note(spec.name, f"subFrameNum {number} is beyond advFrameCfg's numOfSubFrames {count}")
            return _error("Error: Invalid subframe number.")
        if number >= SUBFRAME_SLOTS:
            self._note(spec.name, f"subFrameNum {number}: the firmware checks it only against numOfSubFrames and "
                                  f"writes past its four-entry table")
            return DONE
        if number == count:
            self._note(spec.name, f"subframe {number} is stored but never run: advFrameCfg has {count} subframes",
                       "warning")
        self._subframe_cfgs[number] = SubFrameCfg.from_values([number, *values[1:]], self._line_no)
        return DONE

    def _cmd_contModeCfg(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode != 2:
            return self._chirp_mode_error(
                spec, "Error: Configuration is valid only if the DFE Output Mode is Continuous")
        self._cont_mode = ContModeCfg.from_values(values, self._line_no)
        return DONE

    def _cmd_bpmCfgAdvanced(self, spec: CommandSpec, values: list) -> Reply:
        if self._dfe_mode not in (1, 3):
            return self._chirp_mode_error(
                spec, "Error: BPM Configuration is valid only if the DFE Output Mode is frame or advanced frame")
        self._bpm_advanced.append(BpmCfgAdvanced.from_values(values, self._line_no))
        return DONE

    # --- the demo's settings ---------------------------------------------------------------------------------------

    def _set_slot(self, spec: CommandSpec, field_name: str, subframe: int, record: object) -> Reply:
        """MmwDemo_CfgUpdate: store per subframe (-1 = all four) and mark pending; applied at once while running."""
        slots = range(SUBFRAME_SLOTS) if subframe == -1 else (subframe,)
        for i in slots:
            self._slots[i][field_name] = record
            if self._state is SensorState.STARTED:
                continue
            self._pending[i].add(field_name)
        if self._state is SensorState.STARTED and spec.dynamic and self._running is not None:
            demo = list(self._running.demo)
            for i in slots:
                if i < len(demo):
                    demo[i] = replace(demo[i], **{field_name: record})
            self._running = replace(self._running, demo=tuple(demo))
        return DONE

    def _cmd_guiMonitor(self, spec: CommandSpec, values: list) -> Reply:
        gui = GuiMonitor.from_values(values[1:], self._line_no)
        if gui.detected_objects not in (0, 1, 2):
            self._note(spec.name, f"detectedObjects {gui.detected_objects} must be 0 (off), 1 (points and side "
                                  f"info) or 2 (points only)", "warning")
        return self._set_slot(spec, "gui", values[0], gui)

    def _cmd_cfarCfg(self, spec: CommandSpec, values: list) -> Reply:
        threshold = values[7]
        if threshold > 100.0:
            self._note(spec.name, f"thresholdScale {threshold:g} dB exceeds 100 dB (a CFAR threshold from before "
                                  f"SDK 3.2 was linear; now it is in dB)")
            return _error("Error: Maximum value for CFAR thresholdScale is 100.0 dB.")
        direction = values[1]
        if direction not in (0, 1):
            self._note(spec.name, f"procDirection {direction} must be 0 (range) or 1 (Doppler); the firmware takes "
                                  f"it as Doppler")
        if values[2] not in (0, 1, 2):
            self._note(spec.name, f"averageMode {values[2]} must be 0 (CA), 1 (CAGO) or 2 (CASO)")
        ints = [v & 0xFF for v in values[2:7]]                    # the DPU's uint8_t fields
        cfar = CfarCfg.from_values([*ints, threshold, values[8] & 0xFF], self._line_no)
        return self._set_slot(spec, "cfar_range" if direction == 0 else "cfar_doppler", values[0], cfar)

    def _cmd_multiObjBeamForming(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_slot(spec, "multi_obj", values[0], MultiObjBeamForming.from_values(values[1:], self._line_no))

    def _cmd_calibDcRangeSig(self, spec: CommandSpec, values: list) -> Reply:
        cal = CalibDcRangeSig.from_values(values[1:], self._line_no)
        neg, pos = (cal.negative_bin + 0x8000) % 0x10000 - 0x8000, (cal.positive_bin + 0x8000) % 0x10000 - 0x8000
        num_avg = cal.num_avg & 0xFFFF
        if neg > 0:
            self._note(spec.name, f"negativeBinIdx {neg} must be <= 0")
            return _error("Error: Invalid negative bin index")
        if pos < 0:
            self._note(spec.name, f"positiveBinIdx {pos} must be >= 0")
            return _error("Error: Invalid positive bin index")
        if pos - neg + 1 > 32:
            self._note(spec.name, f"bins {neg}..{pos} span {pos - neg + 1}; the DC signature holds at most 32")
            return _error("Error: Number of bins exceeds the limit")
        if num_avg == 0 or num_avg & (num_avg - 1):
            self._note(spec.name, f"numAvgFrames {num_avg} must be a power of two")
            return _error("Error: Number of averaged chirps is not power of two")
        return self._set_slot(spec, "calib_dc", values[0], cal)

    def _cmd_clutterRemoval(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_slot(spec, "clutter", values[0], ClutterRemoval.from_values(values[1:], self._line_no))

    def _cmd_adcbufCfg(self, spec: CommandSpec, values: list) -> Reply:
        buf = AdcBufCfg.from_values(values[1:], self._line_no)
        if buf.chirp_threshold != 1:
            self._note(spec.name, f"ChirpThreshold {buf.chirp_threshold} must be 1: the HWA range stage takes one "
                                  f"chirp at a time")
            return _error("Error: chirpThreshold must be 1, multi-chirp is not allowed")
        return self._set_slot(spec, "adcbuf", values[0], buf)

    def _cmd_compRangeBiasAndRxChanPhase(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_common("comp_range_bias", CompRangeBias.from_values(values, self._line_no))

    def _cmd_measureRangeBiasAndRxChanPhase(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_common("measure_range_bias", MeasureRangeBias.from_values(values, self._line_no))

    def _set_common(self, name: str, record: object) -> Reply:
        self._common[name] = record
        if self._state is SensorState.STARTED:
            if self._running is not None and name in _COMMON_DYNAMIC:
                self._running = replace(self._running, **{name: record})
        else:
            self._common_pending.add(name)
        return DONE

    def _cmd_aoaFovCfg(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_slot(spec, "aoa_fov", values[0], AoaFov.from_values(values[1:], self._line_no))

    def _cmd_cfarFovCfg(self, spec: CommandSpec, values: list) -> Reply:
        direction = values[1]
        if direction not in (0, 1):
            self._note(spec.name, f"procDirection {direction} must be 0 (range, m) or 1 (Doppler, m/s); the firmware "
                                  f"takes it as Doppler")
        window = FovWindow.from_values(values[2:], self._line_no)
        return self._set_slot(spec, "fov_range" if direction == 0 else "fov_doppler", values[0], window)

    def _cmd_extendedMaxVelocity(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_slot(spec, "ext_max_vel", values[0], ExtendedMaxVelocity.from_values(values[1:], self._line_no))

    def _cmd_bpmCfg(self, spec: CommandSpec, values: list) -> Reply:
        return self._set_slot(spec, "bpm", values[0], BpmCfg.from_values(values[1:], self._line_no))

    def _cmd_lvdsStreamCfg(self, spec: CommandSpec, values: list) -> Reply:
        lvds = LvdsStreamCfg.from_values(values[1:], self._line_no)
        if lvds.enable_sw and lvds.data_fmt != 0 and not lvds.enable_header:
            self._note(spec.name, "software and hardware LVDS streaming together need the HSI header (enableHeader 1)")
            return _error("Error: header must be enabled when both h/w and s/w streaming are enabled")
        return self._set_slot(spec, "lvds", values[0], lvds)

    def _cmd_CQRxSatMonitor(self, spec: CommandSpec, values: list) -> Reply:
        monitor = CqRxSatMonitor.from_values(values, self._line_no)
        if not 0 <= monitor.profile & 0xFF < MAX_PROFILES:
            self._note(spec.name, f"profile {monitor.profile} must be 0..3")
            return _error()
        self._cq_rx_sat[monitor.profile] = monitor
        return DONE

    def _cmd_CQSigImgMonitor(self, spec: CommandSpec, values: list) -> Reply:
        monitor = CqSigImgMonitor.from_values(values, self._line_no)
        if not 0 <= monitor.profile & 0xFF < MAX_PROFILES:
            self._note(spec.name, f"profile {monitor.profile} must be 0..3")
            return _error()
        self._cq_sig_img[monitor.profile] = monitor
        return DONE

    def _cmd_analogMonitor(self, spec: CommandSpec, values: list) -> Reply:
        self._common["analog_monitor"] = AnalogMonitor.from_values(values, self._line_no)
        self._common_pending.add("analog_monitor")
        return DONE

    def _cmd_configDataPort(self, spec: CommandSpec, values: list) -> Reply:
        baud = values[0] & 0xFFFFFFFF                              # (uint32_t) atoi
        ack = values[1] != 0
        if baud > MAX_DATA_BAUD:
            shown = baud - (1 << 32) if baud >= 1 << 31 else baud
            self._note(spec.name, f"baudrate {shown} exceeds the firmware's {MAX_DATA_BAUD}: ignored", "warning")
            return _ignored(f"Invalid baud rate ({shown}) specified")
        lines: list[str] = []
        changed = None
        if baud != self._data_baud:
            if baud == 0:
                self._note(spec.name, "baudrate 0: the data UART cannot be opened")
                return _error("Error: Unable to open the Logging UART Instance")
            self._data_baud = changed = baud
            lines.append(f"Data port baud rate changed to {baud}")
        return Reply((*lines, "Done"), ok=True, data_baud=changed, ack_ping=ack)

    def _cmd_queryDemoStatus(self, spec: CommandSpec, values: list) -> Reply:
        return Reply((f"Sensor State: {int(self._state)}", f"Data port baud rate: {self._data_baud}", "Done"), ok=True)

    def _cmd_calibData(self, spec: CommandSpec, values: list) -> Reply:
        if values[0] == 1 and values[1] == 1:
            self._note(spec.name, "save and restore cannot both be enabled")
            return _error("Error: Save and Restore can be enabled only one at a time")
        self._calib_data = CalibData.from_values(values, self._line_no)
        if self._calib_data.restore_enable:
            self._note(spec.name, f"restores RF calibration from flash offset 0x{self._calib_data.flash_offset:x}: "
                                  f"a module without saved data there fails its start", "warning")
        return DONE

    def _cmd_sensorStop(self, spec: CommandSpec, values: list) -> Reply:
        if self._state is not SensorState.STARTED:
            return _ignored("Sensor is already stopped")
        for pending in self._pending:
            pending.difference_update(_STATIC_SLOT_FIELDS)
        self._common_pending.difference_update(_COMMON_STATIC)
        self._last_run = self._running
        self._running = None
        self._state = SensorState.STOPPED
        return DONE

    # --- sensorStart -----------------------------------------------------------------------------------------------

    def _num_subframes(self) -> int:
        if self._dfe_mode == 3 and self._adv_frame is not None:
            return max(0, min(self._adv_frame.num_subframes, SUBFRAME_SLOTS))
        return 1

    def _mandatory(self) -> tuple[str, ...]:
        static = _STATIC_SLOT_FIELDS if self.firmware is Firmware.XWR68XX else ("adcbuf", "lvds")
        return _DYNAMIC_SLOT_FIELDS + static

    def _missing(self, n: int) -> list[str]:
        """The mandatory commands not pending, e.g. ["guiMonitor (subframe 1)", "analogMonitor"]."""
        missing = []
        for name in self._mandatory():
            absent = [i for i in range(n) if name not in self._pending[i]]
            if absent:
                where = "" if n == 1 else f" (subframe {', '.join(map(str, absent))})"
                missing.append(_FIELD_COMMAND[name] + where)
        missing += [_FIELD_COMMAND[n_] for n_ in _COMMON_DYNAMIC + _COMMON_STATIC if n_ not in self._common_pending]
        return missing

    def _any_pending(self, n: int) -> bool:
        return any(self._pending[i] for i in range(n)) or bool(self._common_pending)

    def _assemble(self) -> RadarConfig:
        n = self._num_subframes()
        demo = tuple(DemoSubframe(**{k: v for k, v in self._slots[i].items()}) for i in range(n))
        return RadarConfig(
            firmware=self.firmware, dfe_mode=self._dfe_mode, channel=self._channel, adc=self._adc,
            low_power=self._low_power, profiles=tuple(self._profiles), chirps=tuple(self._chirps),
            frame=self._frame, adv_frame=self._adv_frame,
            subframe_cfgs=tuple(self._subframe_cfgs[:n]) if self._dfe_mode == 3 else (),
            demo=demo, comp_range_bias=self._common.get("comp_range_bias"),
            measure_range_bias=self._common.get("measure_range_bias"),
            analog_monitor=self._common.get("analog_monitor"),
            cq_rx_sat=tuple(self._cq_rx_sat[k] for k in sorted(self._cq_rx_sat)),
            cq_sig_img=tuple(self._cq_sig_img[k] for k in sorted(self._cq_sig_img)),
            calib_data=self._calib_data, cont_mode=self._cont_mode, bpm_advanced=tuple(self._bpm_advanced),
            data_baud=self._data_baud,
        )

    def _cmd_sensorStart(self, spec: CommandSpec, values: list) -> Reply:
        reconfigure = True
        if self._argc == 1:
            if values[0] != 0:
                self._note(spec.name, "sensorStart takes no argument (reconfigure) or 0 (restart as configured)")
                return _error("Error: Reconfig is not supported, only argument of 0 is",
                              "(do not reconfig, just re-start the sensor) valid")
            reconfigure = False
        n = self._num_subframes()
        complete = not self._missing(n)
        if self._state in (SensorState.INIT, SensorState.OPENED) and not complete:
            self._note(spec.name, "the first start needs the full configuration; missing: "
                                  + ", ".join(self._missing(n)))
            self._preview(self._assemble())
            return _error("Error: Full configuration must be provided before sensor can be started the first time")
        if self._state is SensorState.STARTED:
            self._note(spec.name, "the sensor is already running: nothing changes", "warning")
            return _ignored("Sensor is already started")
        if not reconfigure:
            if self._any_pending(n):
                if complete:
                    self._note(spec.name, "a full new configuration was sent: 'sensorStart 0' would not apply it; "
                                          "use 'sensorStart'")
                    return _error('Error: You have provided complete new configuration, issue "sensorStart" '
                                  '(without argument) if you want it to take effect')
                self._note(spec.name, "a partial configuration was sent since the stop; it cannot be undone: send "
                                      "the full configuration and 'sensorStart'")
                return self._partial_error()
        elif not complete:
            if not self._any_pending(n):
                self._note(spec.name, "no configuration since the stop: use 'sensorStart 0' or send the full "
                                      "configuration")
                return _error('Error: You have provided no configuration, issue "sensorStart 0" OR provide full '
                              'configuration and issue "sensorStart"')
            self._note(spec.name, "a partial configuration since the stop; missing: " + ", ".join(self._missing(n)))
            return self._partial_error()

        config = self._assemble() if reconfigure else self._last_run
        if reconfigure:
            self.attempted = config
        first_open = self._state is SensorState.INIT
        reply = self._start_checks(config, first_open, reconfigure)
        if reply is not None:
            if first_open and self._state is SensorState.OPENED:   # RF init ran and reported before the failure
                return replace(reply, lines=(INIT_CALIBRATION_LINE, *reply.lines))
            return reply
        self._state = SensorState.STARTED
        self._running = config
        for pending in self._pending:
            pending.difference_update(_DYNAMIC_SLOT_FIELDS)
        self._common_pending.difference_update(_COMMON_DYNAMIC)
        return Reply((INIT_CALIBRATION_LINE, "Done") if first_open else ("Done",), ok=True)

    def _preview(self, config: RadarConfig) -> None:
        """Note what the start-time rules would also say once the missing commands are sent (no state changes)."""
        self.attempted = config
        for stage in (rules.link_rules, rules.parser_rules, rules.datapath_rules, rules.warning_rules):
            for v in stage(config):
                self._note_violation(v)

    @staticmethod
    def _partial_error() -> Reply:
        return _error("Error: You have provided partial configuration between stop and this command and partial "
                      'configuration cannot be undone.Issue the full configuration and do "sensorStart" ')

    def _start_checks(self, config: RadarConfig, first_open: bool, reconfigure: bool) -> Reply | None:
        """Run the start stages; note every violation; return the firmware's reply if the start fails."""
        stages: list[list[Violation]] = []
        if first_open:
            stages.append(rules.open_rules(config))
        else:
            stages.append(self._open_cfg_changes(config))
        if reconfigure:
            link = rules.link_rules(config)
            parser = rules.parser_rules(config)
            profile_ids = sorted({s.profile.profile_id for s in config.subframes if s.profile is not None})
            parser += rules.monitor_rules(config, profile_ids) + rules.adcbuf_rules(config)
            stages += [link, parser, rules.datapath_rules(config), rules.warning_rules(config)]
        failure: Violation | None = None
        for stage in stages:
            for v in stage:
                self._note_violation(v)
                if failure is None and v.outcome is not Outcome.WARNING:
                    failure = v
        if first_open and not any(v.outcome is not Outcome.WARNING for v in stages[0]):
            self._opened = (config.channel, config.adc, config.low_power)
            self._state = SensorState.OPENED
        if failure is None:
            return None
        if failure.outcome is Outcome.ERROR:
            return _error()
        self._halted = True
        if failure.outcome is Outcome.EXCEPTION:
            return Reply((f"Exception: {failure.where}.",), ok=False, halted=True)
        return HALTED

    def _open_cfg_changes(self, config: RadarConfig) -> list[Violation]:
        """Later starts compare channelCfg, adcCfg and lowPower with the first start's; a difference asserts."""
        out = []
        if self._opened is None:
            return out
        names = ("channelCfg", "adcCfg", "lowPower")
        for name, before, now in zip(names, self._opened, (config.channel, config.adc, config.low_power)):
            if (before.values() if before else None) != (now.values() if now else None):
                shown = now.to_line() if now else f"no {name} (cleared by flushCfg)"
                was = before.to_line() if before else "none"
                out.append(Violation(
                    "open-config-changed", Outcome.EXCEPTION, name, now.line if now else None,
                    f"'{shown}' differs from the first start's '{was}'; these settings take effect only after a "
                    f"power cycle", where=_OPEN_CFG_ASSERT[self.firmware][name]))
        return out

    # --- findings --------------------------------------------------------------------------------------------------

    def _note(self, command: str | None, message: str, severity: str = "error") -> None:
        self._findings.append(Finding(self._line_no, command, message, severity))

    def _note_violation(self, v: Violation) -> None:
        at = "sensorStart" if self._line_no is None else f"sensorStart (line {self._line_no})"
        if v.outcome is Outcome.ERROR:
            message = f"{v.message}. The firmware checks this at {at} and answers 'Error -1'"
        elif v.outcome is Outcome.EXCEPTION:
            message = f"{v.message}. At {at} the firmware prints 'Exception: {v.where}.' and halts until reset"
        elif v.outcome is Outcome.HALT:
            message = f"{v.message}. At {at} the firmware halts without a reply until reset"
        else:
            message = v.message
        severity = "warning" if v.outcome is Outcome.WARNING else "error"
        if v.line is None:
            message = f"{v.command}: {message}"
            self._findings.append(Finding(self._line_no, "sensorStart", message, severity))
        else:
            self._findings.append(Finding(v.line, v.command, message, severity))


def run_lines(lines: Sequence[str], firmware: Firmware = Firmware.XWR64XX_AOP) -> FirmwareModel:
    """A fresh model that has executed `lines` (numbered from 1)."""
    model = FirmwareModel(firmware)
    for number, text in enumerate(lines, start=1):
        model.execute(text, number)
    return model
