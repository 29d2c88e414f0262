"""The command table of the mmWave SDK 3.5 out-of-box demo CLI and its argument grammar.

A CLI line is split into tokens on spaces, CR and LF (tabs are part of a token), at most 40 of them, from at most
255 bytes. The first token names the command; the rest are its arguments, which the firmware converts with C's
`atoi`/`atof` (`sscanf("0x%x")` for calibData's flash offset) without checking them. This module knows the table
(which commands exist in which image, how many arguments each takes and of what type) and both readings of a
token: the lenient C conversion the firmware performs and the strict grammar the validator demands. It knows
nothing of what a command does: that is `firmware.py`.

Sources: `utils/cli/src/cli_mmwave.c` (extension commands), `demo/xwr64xx/mmw/mmw_cli.c` (AOP image) and
`demo/xwr68xx/mmw/mss/mmw_cli.c` (68xx image) of mmWave SDK 3.5.0.4.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass

MAX_TOKENS = 40          # CLI_MAX_ARGS: argv holds at most this many tokens, the command word included
MAX_LINE_BYTES = 255     # the CLI reads at most this many bytes into its command buffer
TOKEN_SEPARATORS = " \r\n"


class Firmware(enum.StrEnum):
    """The two SDK 3.5 out-of-box images the suite models."""

    XWR64XX_AOP = "xwr64xx-aop"   # IWR6843AOPEVM image (xwr64xxAOP_mmw_demo.bin): HWA only, banner xWR64xx, no bpmCfg
    XWR68XX = "xwr68xx"           # ISK/ODS image (xwr68xx_mmw_demo.bin): HWA + DSP, bpmCfg mandatory

    @property
    def platform(self) -> str:
        """The platform name as the banner prints it ("xWR64xx MMW Demo 03.05.00.04")."""
        return "xWR64xx" if self is Firmware.XWR64XX_AOP else "xWR68xx"

    @property
    def is_aop(self) -> bool:
        return self is Firmware.XWR64XX_AOP


class ArgKind(enum.Enum):
    INT = "integer"      # atoi
    FLOAT = "number"     # atof
    HEX = "0x-hex"       # sscanf(arg, "0x%x")


@dataclass(frozen=True)
class Arg:
    name: str
    kind: ArgKind = ArgKind.INT
    unit: str = ""


class Source(enum.Enum):
    BUILTIN = "cli"      # help
    MMWAVE = "mmwave"    # the mmWave extension of the CLI utility
    DEMO = "demo"        # the demo's own table


@dataclass(frozen=True)
class CommandSpec:
    """One CLI command: its arguments and how the firmware treats it."""

    name: str
    args: tuple[Arg, ...]
    source: Source
    firmwares: frozenset[Firmware] = frozenset(Firmware)
    argc_checked: bool = True     # the handler refuses a wrong count with "Error: Invalid usage of the CLI command"
    optional_args: int = 0        # trailing arguments that may be left out (sensorStart's doReconfig)
    subframe_arg: bool = False    # argument 1 is subFrameIdx, checked by MmwDemo_CLIGetSubframe (-1 = all, < 4)
    not_after_start: bool = False  # "Ignored: This command is not allowed after sensor has started"
    dynamic: bool = False         # applied at the next frame boundary while the sensor runs

    @property
    def arg_count(self) -> int:
        return len(self.args)

    def usage(self) -> str:
        return " ".join([self.name, *(f"<{a.name}>" for a in self.args)])


def _args(*specs: str | tuple[str, ArgKind] | tuple[str, ArgKind, str]) -> tuple[Arg, ...]:
    out = []
    for spec in specs:
        if isinstance(spec, str):
            out.append(Arg(spec))
        else:
            out.append(Arg(*spec))
    return tuple(out)


F = ArgKind.FLOAT
_68XX = frozenset({Firmware.XWR68XX})

_TABLE: tuple[CommandSpec, ...] = (
    CommandSpec("help", (), Source.BUILTIN, argc_checked=False),
    # The mmWave extension (utils/cli/src/cli_mmwave.c).
    CommandSpec("version", (), Source.MMWAVE, argc_checked=False),
    CommandSpec("flushCfg", (), Source.MMWAVE, argc_checked=False),
    CommandSpec("dfeDataOutputMode", _args("modeType"), Source.MMWAVE),
    CommandSpec("channelCfg", _args("rxChannelEn", "txChannelEn", "cascading"), Source.MMWAVE),
    CommandSpec("adcCfg", _args("numADCBits", "adcOutputFmt"), Source.MMWAVE),
    CommandSpec(
        "profileCfg",
        _args(
            "profileId", ("startFreq", F, "GHz"), ("idleTime", F, "us"), ("adcStartTime", F, "us"),
            ("rampEndTime", F, "us"), "txOutPower", "txPhaseShifter", ("freqSlopeConst", F, "MHz/us"),
            ("txStartTime", F, "us"), "numAdcSamples", ("digOutSampleRate", ArgKind.INT, "ksps"),
            "hpfCornerFreq1", "hpfCornerFreq2", "rxGain",
        ),
        Source.MMWAVE,
    ),
    CommandSpec(
        "chirpCfg",
        _args(
            "startIdx", "endIdx", "profileId", ("startFreqVar", F, "Hz"), ("freqSlopeVar", F, "kHz/us"),
            ("idleTimeVar", F, "us"), ("adcStartTimeVar", F, "us"), "txEnable",
        ),
        Source.MMWAVE,
    ),
    CommandSpec(
        "frameCfg",
        _args(
            "chirpStartIdx", "chirpEndIdx", "numLoops", "numFrames", ("framePeriodicity", F, "ms"),
            "triggerSelect", ("frameTriggerDelay", F, "ms"),
        ),
        Source.MMWAVE,
    ),
    CommandSpec(
        "advFrameCfg",
        _args("numOfSubFrames", "forceProfile", "numFrames", "triggerSelect", ("frameTrigDelay", F, "ms")),
        Source.MMWAVE,
    ),
    CommandSpec(
        "subFrameCfg",
        _args(
            "subFrameNum", "forceProfileIdx", "chirpStartIdx", "numOfChirps", "numLoops",
            ("burstPeriodicity", F, "ms"), "chirpStartIdxOffset", "numOfBurst", "numOfBurstLoops",
            ("subFramePeriodicity", F, "ms"),
        ),
        Source.MMWAVE,
    ),
    CommandSpec("lowPower", _args("reserved", "lpAdcMode"), Source.MMWAVE),
    CommandSpec(
        "contModeCfg",
        _args(
            ("startFreq", F, "GHz"), "txOutPower", "txPhaseShifter", ("digOutSampleRate", ArgKind.INT, "ksps"),
            "hpfCornerFreq1", "hpfCornerFreq2", "rxGain", "reserved", "numSamples",
        ),
        Source.MMWAVE,
    ),
    CommandSpec("bpmCfgAdvanced", _args("chirpStartIdx", "chirpEndIdx", "constBpmVal"), Source.MMWAVE),
    # The demo's table (demo/xwr64xx/mmw/mmw_cli.c, demo/xwr68xx/mmw/mss/mmw_cli.c).
    CommandSpec("sensorStart", _args("doReconfig"), Source.DEMO, argc_checked=False, optional_args=1),
    CommandSpec("sensorStop", (), Source.DEMO, argc_checked=False),
    CommandSpec(
        "guiMonitor",
        _args("subFrameIdx", "detectedObjects", "logMagRange", "noiseProfile", "rangeAzimuthHeatMap",
              "rangeDopplerHeatMap", "statsInfo"),
        Source.DEMO, subframe_arg=True, dynamic=True,
    ),
    CommandSpec(
        "cfarCfg",
        _args("subFrameIdx", "procDirection", "averageMode", "winLen", "guardLen", "noiseDiv", "cyclicMode",
              ("thresholdScale", F, "dB"), "peakGroupingEn"),
        Source.DEMO, subframe_arg=True, dynamic=True,
    ),
    CommandSpec(
        "multiObjBeamForming", _args("subFrameIdx", "enabled", ("threshold", F)),
        Source.DEMO, subframe_arg=True, dynamic=True,
    ),
    CommandSpec(
        "calibDcRangeSig",
        _args("subFrameIdx", "enabled", "negativeBinIdx", "positiveBinIdx", "numAvgFrames"),
        Source.DEMO, subframe_arg=True, dynamic=True,
    ),
    CommandSpec("clutterRemoval", _args("subFrameIdx", "enabled"), Source.DEMO, subframe_arg=True, dynamic=True),
    CommandSpec(
        "adcbufCfg",
        _args("subFrameIdx", "adcOutputFmt", "SampleSwap", "ChanInterleave", "ChirpThreshold"),
        Source.DEMO, subframe_arg=True, not_after_start=True,
    ),
    CommandSpec(
        "compRangeBiasAndRxChanPhase",
        (Arg("rangeBias", F, "m"),)
        + tuple(Arg(f"{part}{tx}{rx}", F) for tx in range(3) for rx in range(4) for part in ("Re", "Im")),
        Source.DEMO, dynamic=True,
    ),
    CommandSpec(
        "measureRangeBiasAndRxChanPhase",
        _args("enabled", ("targetDistance", F, "m"), ("searchWin", F, "m")),
        Source.DEMO, dynamic=True,
    ),
    CommandSpec(
        "aoaFovCfg",
        _args("subFrameIdx", ("minAzimuthDeg", ArgKind.INT, "deg"), ("maxAzimuthDeg", ArgKind.INT, "deg"),
              ("minElevationDeg", ArgKind.INT, "deg"), ("maxElevationDeg", ArgKind.INT, "deg")),
        Source.DEMO, subframe_arg=True, dynamic=True,
    ),
    CommandSpec(
        "cfarFovCfg", _args("subFrameIdx", "procDirection", ("min", F), ("max", F)),
        Source.DEMO, subframe_arg=True, dynamic=True,
    ),
    CommandSpec("extendedMaxVelocity", _args("subFrameIdx", "enabled"), Source.DEMO, subframe_arg=True, dynamic=True),
    CommandSpec(
        "bpmCfg", _args("subFrameIdx", "enabled", "chirp0Idx", "chirp1Idx"),
        Source.DEMO, firmwares=_68XX, subframe_arg=True, not_after_start=True,
    ),
    CommandSpec(
        "CQRxSatMonitor", _args("profile", "satMonSel", "priSliceDuration", "numSlices", "rxChanMask"),
        Source.DEMO, not_after_start=True,
    ),
    CommandSpec("CQSigImgMonitor", _args("profile", "numSlices", "numSamplePerSlice"), Source.DEMO,
                not_after_start=True),
    CommandSpec("analogMonitor", _args("rxSaturation", "sigImgBand"), Source.DEMO, not_after_start=True),
    CommandSpec(
        "lvdsStreamCfg", _args("subFrameIdx", "enableHeader", "dataFmt", "enableSW"),
        Source.DEMO, subframe_arg=True, not_after_start=True,
    ),
    CommandSpec("configDataPort", _args("baudrate", "ackPing"), Source.DEMO, argc_checked=False,
                not_after_start=True),
    CommandSpec("queryDemoStatus", (), Source.DEMO, argc_checked=False),
    CommandSpec(
        "calibData", _args("saveEnable", "restoreEnable", ("flashOffset", ArgKind.HEX)),
        Source.DEMO, argc_checked=False, not_after_start=True,
    ),
)

COMMANDS: dict[str, CommandSpec] = {spec.name: spec for spec in _TABLE}


def commands_for(firmware: Firmware) -> dict[str, CommandSpec]:
    """The commands an image knows, by name."""
    return {name: spec for name, spec in COMMANDS.items() if firmware in spec.firmwares}


def tokenize(line: str) -> list[str]:
    """Split a CLI line the way the firmware does: on spaces, CR and LF; empty tokens vanish."""
    return [tok for tok in re.split(r"[ \r\n]+", line) if tok]


# --- the firmware's lenient reading of a token (C library semantics) ------------------------------------------

_C_INT = re.compile(r"[ \t\n\v\f\r]*([+-]?\d+)")
_C_FLOAT = re.compile(
    r"[ \t\n\v\f\r]*([+-]?(?:0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?\d+)?"
    r"|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan))",
    re.IGNORECASE,
)


def c_atoi(token: str) -> int:
    """What C's `atoi` returns for `token` on the R4F: leading digits, 0 when there are none, wrapped to int32."""
    m = _C_INT.match(token)
    if not m:
        return 0
    value = int(m.group(1)) & 0xFFFFFFFF
    return value - (1 << 32) if value >= 1 << 31 else value


def c_atof(token: str) -> float:
    """What C's `atof` returns for `token`: the longest leading number (hex floats, inf and nan included), else 0."""
    m = _C_FLOAT.match(token)
    if not m:
        return 0.0
    text = m.group(1)
    body = text.lstrip("+-")
    if body[:2].lower() == "0x":
        magnitude = float.fromhex(body if "p" in body.lower() else body + "p0")
        return -magnitude if text.startswith("-") else magnitude
    return float(text)


def c_hex(token: str) -> int:
    """What `sscanf(token, "0x%x", &v)` stores: the hex digits after a literal "0x", else 0 (v left as zeroed)."""
    m = re.match(r"0x[ \t]*([0-9a-fA-F]+)", token)
    return int(m.group(1), 16) & 0xFFFFFFFF if m else 0


def c_value(token: str, kind: ArgKind) -> int | float:
    """The value the firmware takes from `token` for an argument of `kind`."""
    if kind is ArgKind.INT:
        return c_atoi(token)
    if kind is ArgKind.HEX:
        return c_hex(token)
    return c_atof(token)


# --- the validator's strict grammar ------------------------------------------------------------------------------

_STRICT_INT = re.compile(r"[+-]?\d+")
_STRICT_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_STRICT_HEX = re.compile(r"0x[0-9a-fA-F]+|0")   # TI's own cfgs write "calibData 0 0 0": sscanf leaves 0


def strict_problem(token: str, arg: Arg) -> str | None:
    """Why `token` is not a well-formed `arg` (None when it is): the firmware would silently misread it."""
    if arg.kind is ArgKind.INT:
        if _STRICT_INT.fullmatch(token):
            value = int(token)
            if -(1 << 31) <= value < (1 << 31):
                return None
            return f"{arg.name} {token!r} does not fit a 32-bit integer"
        return f"{arg.name} {token!r} is not an integer"
    if arg.kind is ArgKind.HEX:
        return None if _STRICT_HEX.fullmatch(token) else f"{arg.name} {token!r} is not a 0x-prefixed hex number"
    if _STRICT_FLOAT.fullmatch(token) and math.isfinite(float(token)):
        return None
    return f"{arg.name} {token!r} is not a finite decimal number"


def format_number(value: int | float) -> str:
    """A number as a cfg line writes it: integers plainly, floats without trailing zeros (repr-exact)."""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        return repr(value)          # "inf", "-inf", "nan": what atof reads back
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(value)
