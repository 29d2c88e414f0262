"""The rules the firmware applies when `sensorStart` hands a configuration to the RF front end and the data path.

The out-of-box demo stores `profileCfg`, `chirpCfg`, `frameCfg` and the demo settings as they arrive and judges
them only at `sensorStart`, in this order (each stage stops the start at its first failure):

1. `MMWave_open` (first start only): channel, ADC and low-power settings  -> prints `Error -1`
2. `MMWave_config` (mmWaveLink / RadarSS range checks): profiles, chirps, frame  -> `Error -1`
3. the demo's RF parser and ADC-buffer set-up (`mmwdemo_rfparser.c`, `main.c`)  -> `Error -1`, or an assert
4. the data-path chain's configuration (DPC/DPU: memory, CFAR windows)  -> the firmware halts without a reply

Each `Violation` names the cfg line whose values break the rule (not the `sensorStart` line), so a user knows what
to change. Warnings are configurations the firmware accepts but that cannot do what they say. Numbers come from
`control/mmwavelink/include/rl_sensor.h`, `demo/utils/mmwdemo_rfparser.c`, the DPU sources and the SDK 3.5 release
notes (docs/guides/validating-cfgs.md#the-rules; the sources in docs/guides/validating-cfgs.md#from-python).

`Finding` (one reported problem: line, command, message) lives here so the firmware model and the checker share it.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal

from hil.radar.config import MAX_CHIRP_INDEX, RadarConfig, Subframe
from hil.radar.derived import HWA_DOPPLER_BYTES, L3_RAM_BYTES, popcount, tx_bits
from hil.radar.grammar import Firmware
from hil.radar.records import Chirp, Record

FREQ_LIMIT_LOW_GHZ = 60.0        # MmwDemo_openSensor: freqLimitLow = 600 (0.1 GHz units)
FREQ_LIMIT_HIGH_GHZ = 64.0       # freqLimitHigh = 640
MAX_SLOPE_MHZ_US = 250.0
MAX_IDLE_TIME_US = 5242.87       # 2^19 - 1 in 10 ns units
MAX_ADC_START_US = 40.95         # 4095 in 10 ns units
MAX_RAMP_END_US = 500.0
MAX_TX_BACKOFF_DB = 26
MIN_SAMPLE_RATE_KSPS = 2000
MAX_SAMPLE_RATE_KSPS = 25000
MAX_COMPLEX1X_KSPS = 12500
MIN_FRAME_PERIOD_MS = 0.3
MAX_FRAME_PERIOD_MS = 1342.177   # 2^28 - 1 in 5 ns units
MIN_BLANK_TIME_MS = 0.3          # inter-frame blank time RadarSS needs (typical)
MAX_LOOPS = 255
MAX_CHIRPS_PER_LOOP = 32
ADC_PING_BYTES = 16384           # half of the 32 KiB ADC buffer: one chirp of all enabled RX, complex 16-bit
MIN_ADC_SAMPLES = 2
EPS = 1e-9


@dataclass(frozen=True)
class Finding:
    """One problem in a cfg: the line that causes it, its command, and what the firmware does about it."""

    line: int | None
    command: str | None
    message: str
    severity: Literal["error", "warning"] = "error"


class Outcome(enum.Enum):
    ERROR = "error"          # the start fails with `Error -1`; the firmware keeps answering
    EXCEPTION = "exception"  # MmwDemo_debugAssert: prints `Exception: <file>, line N.` and halts
    HALT = "halt"            # an assert that only logs to the debug console: no reply, the firmware halts
    WARNING = "warning"      # accepted, but it will not do what it says


@dataclass(frozen=True)
class Violation:
    rule: str                # a short name, as docs/guides/validating-cfgs.md#the-rules lists it
    outcome: Outcome
    command: str | None
    line: int | None
    message: str
    where: str | None = None  # "<file>, line N" for an EXCEPTION


def _v(rule: str, outcome: Outcome, record: Record | None, command: str, message: str,
       where: str | None = None) -> Violation:
    return Violation(rule, outcome, command, record.line if record is not None else None, message, where)


E, X, H, W = Outcome.ERROR, Outcome.EXCEPTION, Outcome.HALT, Outcome.WARNING


# --- 1. MMWave_open -------------------------------------------------------------------------------------------------

def open_rules(cfg: RadarConfig) -> list[Violation]:
    out: list[Violation] = []
    ch = cfg.channel
    if ch is None:
        out.append(_v("channel-missing", E, None, "channelCfg",
                      "no channelCfg since the last flushCfg: mmWaveLink refuses an empty RX/TX mask"))
    else:
        if not 1 <= ch.rx_mask <= 0xF:
            out.append(_v("channel-rx", E, ch, "channelCfg", f"rxChannelEn {ch.rx_mask} must be a mask of RX0-RX3 (1..15)"))
        if not 1 <= ch.tx_mask <= 0x7:
            out.append(_v("channel-tx", E, ch, "channelCfg", f"txChannelEn {ch.tx_mask} must be a mask of TX0-TX2 (1..7)"))
        if ch.cascading != 0:
            out.append(_v("channel-cascading", E, ch, "channelCfg", f"cascading {ch.cascading} must be 0 (single chip)"))
    adc = cfg.adc
    if adc is None:
        out.append(_v("adc-missing", E, None, "adcCfg", "no adcCfg since the last flushCfg"))
    elif not (0 <= adc.num_adc_bits <= 2 and 0 <= adc.adc_output_fmt <= 2):
        out.append(_v("adc-range", E, adc, "adcCfg",
                      f"numADCBits {adc.num_adc_bits} must be 0..2 and adcOutputFmt {adc.adc_output_fmt} 0..2"))
    lp = cfg.low_power
    if lp is not None and lp.lp_adc_mode not in (0, 1):
        out.append(_v("low-power", E, lp, "lowPower", f"lpAdcMode {lp.lp_adc_mode} must be 0 (regular) or 1 (low power)"))
    return out


# --- 2. MMWave_config: mmWaveLink / RadarSS -----------------------------------------------------------------------

def link_rules(cfg: RadarConfig) -> list[Violation]:
    out: list[Violation] = []
    if cfg.dfe_mode not in (1, 2, 3):
        out.append(_v("dfe-mode-missing", E, None, "dfeDataOutputMode",
                      "no dfeDataOutputMode since the last flushCfg: the mmWave control module has no mode to configure"))
        return out
    if cfg.dfe_mode == 2:
        return out   # continuous mode: refused by the demo (parser rules)
    if not cfg.profiles:
        out.append(_v("profile-missing", E, None, "profileCfg", "no profileCfg since the last flushCfg"))
    for p in cfg.profiles:
        out += _profile_rules(cfg, p)
    tx_enabled = cfg.channel.tx_mask if cfg.channel else 0
    for c in cfg.chirps:
        if not 0 <= c.start_idx <= c.end_idx <= MAX_CHIRP_INDEX:
            out.append(_v("chirp-index", E, c, "chirpCfg",
                          f"chirp indices {c.start_idx}..{c.end_idx} must satisfy 0 <= startIdx <= endIdx <= {MAX_CHIRP_INDEX}"))
        if c.tx_mask == 0 or c.tx_mask & ~tx_enabled:
            out.append(_v("chirp-tx", E, c, "chirpCfg",
                          f"txEnable {c.tx_mask} switches on a TX that channelCfg's txChannelEn {tx_enabled} leaves off"
                          if c.tx_mask else "txEnable 0 transmits nothing"))
    if cfg.advanced:
        out += _advanced_frame_rules(cfg)
    else:
        out += _frame_rules(cfg)
    return out


def _profile_rules(cfg: RadarConfig, p) -> list[Violation]:
    out = []
    cmd = "profileCfg"
    if not 0 <= p.profile_id <= 3:
        out.append(_v("profile-id", E, p, cmd, f"profileId {p.profile_id} must be 0..3"))
    chirp_vars = [c for c in cfg.chirps if c.profile_id == p.profile_id]
    low = p.start_freq_ghz + min([0.0, *(c.start_freq_var_hz / 1e9 for c in chirp_vars)])
    slope_max = p.freq_slope_mhz_us + max([0.0, *(c.freq_slope_var_khz_us / 1e3 for c in chirp_vars)])
    high = p.start_freq_ghz + max([0.0, *(c.start_freq_var_hz / 1e9 for c in chirp_vars)]) \
        + slope_max * p.ramp_end_time_us / 1e3
    if low < FREQ_LIMIT_LOW_GHZ - EPS or high > FREQ_LIMIT_HIGH_GHZ + 1e-6:
        out.append(_v("sweep-band", E, p, cmd,
                      f"the chirp sweeps {low:.3f}-{high:.3f} GHz; the demo calibrates the RF for "
                      f"{FREQ_LIMIT_LOW_GHZ:.1f}-{FREQ_LIMIT_HIGH_GHZ:.1f} GHz (startFreq + slope x rampEndTime must stay inside)"))
    if abs(p.freq_slope_mhz_us) > MAX_SLOPE_MHZ_US:
        out.append(_v("slope", E, p, cmd, f"freqSlopeConst {p.freq_slope_mhz_us:g} MHz/us exceeds the {MAX_SLOPE_MHZ_US:g} MHz/us limit"))
    if not 0 <= p.idle_time_us <= MAX_IDLE_TIME_US:
        out.append(_v("idle-time", E, p, cmd, f"idleTime {p.idle_time_us:g} us must be 0..{MAX_IDLE_TIME_US} us"))
    if not 0 <= p.adc_start_time_us <= MAX_ADC_START_US:
        out.append(_v("adc-start-time", E, p, cmd, f"adcStartTime {p.adc_start_time_us:g} us must be 0..{MAX_ADC_START_US} us"))
    if not 0 < p.ramp_end_time_us <= MAX_RAMP_END_US:
        out.append(_v("ramp-end-range", E, p, cmd, f"rampEndTime {p.ramp_end_time_us:g} us must be in (0, {MAX_RAMP_END_US:g}] us"))
    if p.dig_out_sample_rate_ksps > 0:
        needed = p.adc_start_time_us + p.adc_sampling_time_us
        if p.ramp_end_time_us + EPS < needed:
            out.append(_v("ramp-end", E, p, cmd,
                          f"rampEndTime {p.ramp_end_time_us:g} us ends before sampling does: adcStartTime "
                          f"{p.adc_start_time_us:g} + numAdcSamples/digOutSampleRate {p.adc_sampling_time_us:.2f} = "
                          f"{needed:.2f} us (mmWaveLink error 41)"))
    if not MIN_SAMPLE_RATE_KSPS <= p.dig_out_sample_rate_ksps <= MAX_SAMPLE_RATE_KSPS:
        out.append(_v("sample-rate", E, p, cmd,
                      f"digOutSampleRate {p.dig_out_sample_rate_ksps} ksps must be {MIN_SAMPLE_RATE_KSPS}..{MAX_SAMPLE_RATE_KSPS} ksps"))
    elif cfg.adc is not None and cfg.adc.adc_output_fmt == 1 and p.dig_out_sample_rate_ksps > MAX_COMPLEX1X_KSPS:
        out.append(_v("sample-rate", E, p, cmd,
                      f"digOutSampleRate {p.dig_out_sample_rate_ksps} ksps exceeds {MAX_COMPLEX1X_KSPS} ksps, the limit for "
                      f"complex1x sampling (its 10 MHz IF bandwidth is 80 % of 12.5 Msps)"))
    backoff = p.tx_out_power_backoff
    if not 0 <= backoff < 1 << 24 or any((backoff >> (8 * i)) & 0xFF > MAX_TX_BACKOFF_DB for i in range(3)):
        out.append(_v("tx-backoff", E, p, cmd,
                      f"txOutPower {backoff} must hold a 0..{MAX_TX_BACKOFF_DB} dB back-off per TX (one byte each)"))
    if not (0 <= p.hpf_corner1 <= 3 and 0 <= p.hpf_corner2 <= 3):
        out.append(_v("hpf", E, p, cmd, f"hpfCornerFreq1 {p.hpf_corner1} and hpfCornerFreq2 {p.hpf_corner2} must be codes 0..3"))
    vga, rf = p.rx_gain & 0x3F, (p.rx_gain >> 6) & 0x3
    if not 0 <= p.rx_gain <= 0xFF or vga % 2 or not 30 <= vga <= 48 or rf == 3:
        out.append(_v("rx-gain", E, p, cmd,
                      f"rxGain {p.rx_gain}: bits 5:0 must be an even VGA gain of 30..48 dB and bits 7:6 an RF gain "
                      f"target 0..2 (30/33/36 dB); e.g. 158 = 36 dB RF + 30 dB VGA"))
    if p.num_adc_samples < MIN_ADC_SAMPLES:
        out.append(_v("adc-samples", E, p, cmd, f"numAdcSamples {p.num_adc_samples} is below the minimum of {MIN_ADC_SAMPLES}"))
    return out


def _missing_chirps(cfg: RadarConfig, indices) -> list[int]:
    return [k for k in indices if cfg.chirp_at(k) is None]


def _frame_rules(cfg: RadarConfig) -> list[Violation]:
    out = []
    f = cfg.frame
    if f is None:
        return [_v("frame-missing", E, None, "frameCfg", "no frameCfg since the last flushCfg")]
    cmd = "frameCfg"
    if not 0 <= f.chirp_start_idx <= f.chirp_end_idx <= MAX_CHIRP_INDEX:
        out.append(_v("frame-chirps", E, f, cmd,
                      f"chirpStartIdx {f.chirp_start_idx} .. chirpEndIdx {f.chirp_end_idx} must satisfy "
                      f"0 <= start <= end <= {MAX_CHIRP_INDEX}"))
    else:
        missing = _missing_chirps(cfg, range(f.chirp_start_idx, f.chirp_end_idx + 1))
        if missing:
            out.append(_v("frame-chirps", E, f, cmd, f"the frame uses chirp {_ranges(missing)}, which no chirpCfg defines"))
    if not 1 <= f.num_loops <= MAX_LOOPS:
        out.append(_v("num-loops", E, f, cmd, f"numLoops {f.num_loops} must be 1..{MAX_LOOPS}"))
    if not 0 <= f.num_frames <= 65535:
        out.append(_v("num-frames", E, f, cmd, f"numFrames {f.num_frames} must be 0 (until sensorStop) .. 65535"))
    if f.trigger_select not in (1, 2):
        out.append(_v("trigger", E, f, cmd, f"triggerSelect {f.trigger_select} must be 1 (software) or 2 (hardware)"))
    out += _period_rules(f, cmd, f.frame_period_ms, cfg.subframes[0] if cfg.subframes else None)
    return out


def _period_rules(record: Record, cmd: str, period_ms: float, sub: Subframe | None) -> list[Violation]:
    out = []
    if not MIN_FRAME_PERIOD_MS <= period_ms <= MAX_FRAME_PERIOD_MS:
        out.append(_v("frame-period", E, record, cmd,
                      f"periodicity {period_ms:g} ms must be {MIN_FRAME_PERIOD_MS}..{MAX_FRAME_PERIOD_MS} ms"))
        return out
    active = sub.derived.active_frame_time_ms if sub is not None else None
    if active is not None:
        if active > period_ms + EPS:
            out.append(_v("frame-time", E, record, cmd,
                          f"the chirps take {active:.3f} ms, longer than the {period_ms:g} ms period "
                          f"(mmWaveLink error 80: frame ON time > periodicity)"))
        elif period_ms - active < MIN_BLANK_TIME_MS:
            out.append(_v("blank-time", W, record, cmd,
                          f"only {period_ms - active:.3f} ms between the last chirp and the next frame; RadarSS "
                          f"typically needs {MIN_BLANK_TIME_MS} ms of inter-frame blank time"))
    return out


def _advanced_frame_rules(cfg: RadarConfig) -> list[Violation]:
    out = []
    a = cfg.adv_frame
    if a is None:
        return [_v("adv-frame-missing", E, None, "advFrameCfg", "advanced frame mode but no advFrameCfg since the last flushCfg")]
    if not 1 <= a.num_subframes <= 4:
        out.append(_v("subframes", E, a, "advFrameCfg", f"numOfSubFrames {a.num_subframes} must be 1..4"))
        return out
    if a.trigger_select not in (1, 2):
        out.append(_v("trigger", E, a, "advFrameCfg", f"triggerSelect {a.trigger_select} must be 1 (software) or 2 (hardware)"))
    for sub in cfg.subframes:
        sf = cfg.subframe_cfgs[sub.index] if sub.index < len(cfg.subframe_cfgs) else None
        if sf is None:
            out.append(_v("subframe-missing", E, a, "advFrameCfg",
                          f"numOfSubFrames is {a.num_subframes} but subframe {sub.index} has no subFrameCfg"))
            continue
        cmd = "subFrameCfg"
        if sf.num_chirps < 1 or not 0 <= sf.chirp_start_idx <= sf.chirp_start_idx + sf.num_chirps - 1 <= MAX_CHIRP_INDEX:
            out.append(_v("frame-chirps", E, sf, cmd,
                          f"subframe {sub.index}: chirps {sf.chirp_start_idx} + {sf.num_chirps} must stay in 0..{MAX_CHIRP_INDEX}"))
        else:
            missing = _missing_chirps(cfg, sub.chirp_indices)
            if missing:
                out.append(_v("frame-chirps", E, sf, cmd,
                              f"subframe {sub.index} uses chirp {_ranges(missing)}, which no chirpCfg defines"))
        if not 1 <= sf.num_loops <= MAX_LOOPS:
            out.append(_v("num-loops", E, sf, cmd, f"subframe {sub.index}: numLoops {sf.num_loops} must be 1..{MAX_LOOPS}"))
        if sf.num_bursts < 1 or sf.num_burst_loops < 1:
            out.append(_v("bursts", E, sf, cmd, f"subframe {sub.index}: numOfBurst and numOfBurstLoops must be at least 1"))
        out += _period_rules(sf, cmd, sf.subframe_period_ms, sub)
    total = cfg.frame_period_ms
    if total is not None and total > MAX_FRAME_PERIOD_MS:
        out.append(_v("frame-period", E, a, "advFrameCfg", f"the subframes add up to {total:g} ms, above {MAX_FRAME_PERIOD_MS} ms"))
    return out


# --- 3. the demo's RF parser and ADC buffer ------------------------------------------------------------------------

def parser_rules(cfg: RadarConfig) -> list[Violation]:
    out: list[Violation] = []
    if cfg.dfe_mode == 2:
        return [_v("continuous-mode", E, None, "dfeDataOutputMode",
                   "dfeDataOutputMode 2 (continuous): the out-of-box demo only runs frames (1) or advanced frames (3)")]
    adc = cfg.adc
    if adc is not None:
        if adc.num_adc_bits != 2:
            out.append(_v("adc-bits", E, adc, "adcCfg", f"numADCBits {adc.num_adc_bits}: the demo only takes 2 (16-bit)"))
        if adc.adc_output_fmt not in (1, 2):
            out.append(_v("adc-format", E, adc, "adcCfg",
                          f"adcOutputFmt {adc.adc_output_fmt}: the demo only takes complex samples (1 = complex1x, 2 = complex2x)"))
    ch = cfg.channel
    if cfg.firmware is Firmware.XWR64XX_AOP and ch is not None and ch.rx_mask != 0xF:
        out.append(_v("aop-rx", E, ch, "channelCfg",
                      f"rxChannelEn {ch.rx_mask}: the AOP image's 2D angle DPU needs all four RX (15)"))
    if cfg.advanced:
        for sf in cfg.subframe_cfgs[: cfg.num_subframes]:
            if sf is not None and sf.num_bursts != 1:
                out.append(_v("bursts", E, sf, "subFrameCfg",
                              f"subframe {sf.subframe}: numOfBurst {sf.num_bursts}: the demo takes one burst per subframe"))
    for sub in cfg.subframes:
        out += _subframe_parser_rules(cfg, sub)
    return out


def _subframe_parser_rules(cfg: RadarConfig, sub: Subframe) -> list[Violation]:
    out: list[Violation] = []
    chirps = [c for c in sub.chirps if c is not None]
    if not chirps:
        return out
    label = f"subframe {sub.index}: " if cfg.advanced else ""
    profiles = {c.profile_id for c in chirps}
    if len(profiles) > 1:
        odd = next(c for c in chirps if c.profile_id != chirps[0].profile_id)
        out.append(_v("one-profile", E, odd, "chirpCfg",
                      f"{label}chirps of one frame name profiles {sorted(profiles)}; the demo runs one profile per (sub)frame"))
    p = sub.profile
    if p is not None and p.freq_slope_mhz_us <= 0:
        out.append(_v("slope-sign", E, p, "profileCfg",
                      f"freqSlopeConst {p.freq_slope_mhz_us:g}: the demo's range processing needs a positive slope"))
    if len(sub.chirp_indices) > MAX_CHIRPS_PER_LOOP:
        out.append(_v("unique-chirps", E, _frame_record(cfg, sub), _frame_command(cfg),
                      f"{label}{len(sub.chirp_indices)} chirps per loop; the demo takes at most {MAX_CHIRPS_PER_LOOP}"))
    bpm = sub.bpm_enabled and cfg.firmware is Firmware.XWR68XX
    seen: dict[int, Chirp] = {}
    for c in chirps:
        if popcount(c.tx_mask) > 1 and not bpm:
            if cfg.firmware is Firmware.XWR64XX_AOP:
                message = (f"{label}chirp {c.start_idx} enables TX {list(tx_bits(c.tx_mask))} at once; the AOP image "
                           f"needs exactly one TX per chirp (it has no BPM)")
            else:
                message = (f"{label}chirp {c.start_idx} enables TX {list(tx_bits(c.tx_mask))} at once; "
                           f"several TX in one chirp need BPM (bpmCfg enabled)")
            out.append(_v("one-tx-per-chirp", E, c, "chirpCfg", message))
        elif not bpm and c.tx_mask in seen and seen[c.tx_mask] is not c:
            out.append(_v("tdm-order", E, c, "chirpCfg",
                          f"{label}chirp {c.start_idx} repeats TX {list(tx_bits(c.tx_mask))} within one loop; "
                          f"TDM-MIMO needs a different TX in each chirp of a loop"))
        seen.setdefault(c.tx_mask, c)
    if bpm:
        out += _bpm_rules(sub, label)
    if p is not None and cfg.channel is not None:
        rx = popcount(cfg.channel.rx_mask & 0xF)
        per_chirp = p.num_adc_samples * rx * 4
        if per_chirp > ADC_PING_BYTES:
            out.append(_v("adc-buffer", E, p, "profileCfg",
                          f"numAdcSamples {p.num_adc_samples} x {rx} RX x 4 B = {per_chirp} B does not fit the "
                          f"{ADC_PING_BYTES} B ADC buffer half (at most {ADC_PING_BYTES // (4 * max(rx, 1))} samples with {rx} RX)"))
    return out


def _bpm_rules(sub: Subframe, label: str) -> list[Violation]:
    bpm = sub.settings.bpm
    if bpm is None:                 # BPM off: nothing to check
        return []
    if len(sub.chirp_indices) != 2:
        return [_v("bpm", E, bpm, "bpmCfg", f"{label}BPM needs exactly two chirps per loop, the frame has {len(sub.chirp_indices)}")]
    if sorted((bpm.chirp0_idx, bpm.chirp1_idx)) != sorted(sub.chirp_indices):
        return [_v("bpm", E, bpm, "bpmCfg",
                   f"{label}BPM chirps {bpm.chirp0_idx}, {bpm.chirp1_idx} are not the frame's chirps {list(sub.chirp_indices)}")]
    masks = {c.tx_mask for c in sub.chirps if c is not None}
    if len(masks) != 1 or popcount(masks.pop()) != 2:
        return [_v("bpm", E, bpm, "bpmCfg", f"{label}BPM needs both chirps to enable the same two TX")]
    return []


def _frame_record(cfg: RadarConfig, sub: Subframe) -> Record | None:
    if cfg.advanced:
        return cfg.subframe_cfgs[sub.index] if sub.index < len(cfg.subframe_cfgs) else None
    return cfg.frame


def _frame_command(cfg: RadarConfig) -> str:
    return "subFrameCfg" if cfg.advanced else "frameCfg"


def monitor_rules(cfg: RadarConfig, profile_ids: list[int]) -> list[Violation]:
    """The analog monitors enabled globally need a CQ configuration for the profile in use (else an assert)."""
    out: list[Violation] = []
    mon = cfg.analog_monitor
    if mon is None:
        return out
    sat = {m.profile for m in cfg.cq_rx_sat}
    img = {m.profile for m in cfg.cq_sig_img}
    for pid in profile_ids:
        if mon.rx_saturation and pid not in sat:
            out.append(_v("cq-monitor", X, mon, "analogMonitor",
                          f"rxSaturation monitoring is on but no CQRxSatMonitor configures profile {pid}",
                          where="main.c, line 1467"))
        if mon.sig_img_band and pid not in img:
            out.append(_v("cq-monitor", X, mon, "analogMonitor",
                          f"sigImgBand monitoring is on but no CQSigImgMonitor configures profile {pid}",
                          where="main.c, line 1490"))
    return out


def adcbuf_rules(cfg: RadarConfig) -> list[Violation]:
    out = []
    for sub in cfg.subframes:
        buf = sub.settings.adcbuf
        if buf is not None and buf.adc_output_fmt != 0:
            out.append(_v("adcbuf-format", H, buf, "adcbufCfg",
                          f"adcOutputFmt {buf.adc_output_fmt}: the ADC buffer must be set to complex (0); the demo "
                          f"asserts while configuring it"))
    return out


# --- 4. the data-path chain (DPC / DPU configuration) -------------------------------------------------------------

def datapath_rules(cfg: RadarConfig) -> list[Violation]:
    out: list[Violation] = []
    for sub in cfg.subframes:
        d = sub.derived
        label = f"subframe {sub.index}: " if cfg.advanced else ""
        frame_rec, frame_cmd = _frame_record(cfg, sub), _frame_command(cfg)
        if d.l3_bytes is not None and d.l3_bytes > L3_RAM_BYTES:
            heat = f" + azimuth heatmap {d.heatmap_bytes} B" if d.heatmap_bytes else ""
            out.append(_v("l3-memory", H, sub.profile if (d.range_bins or 0) > 512 else frame_rec,
                          "profileCfg" if (d.range_bins or 0) > 512 else frame_cmd,
                          f"{label}radar cube {d.radar_cube_bytes} B + detection matrix {d.detection_matrix_bytes} B"
                          f"{heat} = {d.l3_bytes} B exceed the {L3_RAM_BYTES} B of L3 RAM "
                          f"(Nr {d.range_bins} x {d.doppler_chirps} Doppler chirps x {d.virtual_antennas} antennas)"))
        if cfg.firmware is Firmware.XWR64XX_AOP:
            if d.hwa_doppler_bytes is not None and d.hwa_doppler_bytes > HWA_DOPPLER_BYTES:
                out.append(_v("hwa-doppler-memory", H, frame_rec, frame_cmd,
                              f"{label}the HWA Doppler stage needs TX {d.tx_count} x RX {d.num_rx} x "
                              f"{d.doppler_chirps} chirps x 4 B = {d.hwa_doppler_bytes} B of its {HWA_DOPPLER_BYTES} B memory"))
            if d.range_bins is not None and d.range_bins % 2:
                out.append(_v("range-bins-even", H, sub.profile, "profileCfg", f"{label}the HWA needs an even number of range bins"))
        elif d.doppler_chirps is not None and d.doppler_chirps % 4:
            out.append(_v("doppler-chirps", H, frame_rec, frame_cmd,
                          f"{label}{d.doppler_chirps} Doppler chirps per TX; the 68xx DSP Doppler stage needs a multiple of 4"))
        for direction, cfar, bins, name in (("range", sub.cfar_range, d.range_bins, "range bins"),
                                             ("Doppler", sub.cfar_doppler, d.doppler_bins, "Doppler bins")):
            if cfar is not None and bins is not None and 2 * (cfar.guard_len + cfar.win_len) >= bins:
                out.append(_v("cfar-window", H, cfar, "cfarCfg",
                              f"{label}{direction} CFAR window 2 x (guard {cfar.guard_len} + win {cfar.win_len}) = "
                              f"{2 * (cfar.guard_len + cfar.win_len)} cells needs more than the {bins} {name}"))
        cal = sub.settings.calib_dc
        if cal is not None and cal.enabled and d.range_bins is not None and \
                (-cal.negative_bin >= d.range_bins or cal.positive_bin >= d.range_bins):
            out.append(_v("calib-dc-bins", H, cal, "calibDcRangeSig",
                          f"{label}DC calibration bins {cal.negative_bin}..{cal.positive_bin} fall outside the {d.range_bins} range bins"))
        if d.tx_count == 1 and d.num_rx == 4 and d.range_bins == 1024:
            out.append(_v("known-issue-1363", H, sub.profile, "profileCfg",
                          f"{label}1 TX, 4 RX and 1024 range bins crash the HWA range processing (SDK 3.5 known issue MMWSDK-1363)"))
    return out


# --- warnings: accepted, but not doing what they say --------------------------------------------------------------

def warning_rules(cfg: RadarConfig) -> list[Violation]:
    out: list[Violation] = []
    for sub in cfg.subframes:
        d = sub.derived
        label = f"subframe {sub.index}: " if cfg.advanced else ""
        fov = sub.settings.fov_range
        if fov is not None:
            if fov.min >= fov.max:
                out.append(_v("fov-empty", W, fov, "cfarFovCfg", f"{label}range window {fov.min:g}..{fov.max:g} m lets no point through"))
            elif d.max_range_m is not None and fov.max > d.max_range_m * 1.0001:
                out.append(_v("if-bandwidth", W, fov, "cfarFovCfg",
                              f"{label}range window ends at {fov.max:g} m but beat frequencies beyond {d.max_range_m:.2f} m "
                              f"fall outside the usable IF bandwidth: nothing is detected there"))
        dop = sub.settings.fov_doppler
        if dop is not None and dop.min >= dop.max:
            out.append(_v("fov-empty", W, dop, "cfarFovCfg", f"{label}Doppler window {dop.min:g}..{dop.max:g} m/s lets no point through"))
        aoa = sub.settings.aoa_fov
        if aoa is not None and (aoa.min_azimuth_deg >= aoa.max_azimuth_deg or aoa.min_elevation_deg >= aoa.max_elevation_deg):
            out.append(_v("fov-empty", W, aoa, "aoaFovCfg", f"{label}angle window lets no point through (min >= max)"))
        for direction, cfar in (("range", sub.cfar_range), ("Doppler", sub.cfar_doppler)):
            if cfar is None or cfar.win_len <= 0:
                continue
            averaged = 2 * cfar.win_len if cfar.average_mode == 0 else cfar.win_len
            if 1 << cfar.noise_div_shift != averaged:
                out.append(_v("cfar-noise-shift", W, cfar, "cfarCfg",
                              f"{label}{direction} CFAR averages {averaged} cells (averageMode {cfar.average_mode}, winLen "
                              f"{cfar.win_len}) but noiseDiv {cfar.noise_div_shift} divides by {1 << cfar.noise_div_shift}: "
                              f"the threshold is off by {20 * math.log10(averaged / (1 << cfar.noise_div_shift)):+.1f} dB"))
        mob = sub.settings.multi_obj
        if mob is not None and mob.enabled and not 0.0 <= mob.threshold <= 1.0:
            out.append(_v("multi-obj-threshold", W, mob, "multiObjBeamForming",
                          f"{label}threshold {mob.threshold:g} should be a fraction 0..1 of the strongest peak"))
        period = cfg.frame_period_ms
        if d.max_wire_time_ms is not None and period and d.max_wire_time_ms > period:
            out.append(_v("wire-time", W, sub.gui, "guiMonitor",
                          f"{label}a frame with the firmware's maximum of 500 points and these TLVs is "
                          f"{d.max_frame_bytes} B: {d.max_wire_time_ms:.1f} ms at {cfg.data_baud} baud, longer than the "
                          f"{period:g} ms frame period, so a busy scene overruns the data port"))
    comp = cfg.comp_range_bias
    if comp is not None and any(abs(v) > 1.0 for v in comp.phases):
        out.append(_v("phase-saturation", W, comp, "compRangeBiasAndRxChanPhase",
                      "phase compensation values beyond +-1 saturate in Q15"))
    return out


def _ranges(indices: list[int]) -> str:
    """[0, 1, 2, 5] -> "0-2, 5"."""
    parts: list[str] = []
    start: int | None = None
    prev = 0                        # read only once `start` is set
    for k in indices:
        if start is None:
            start = prev = k
        elif k == prev + 1:
            prev = k
        else:
            parts.append(f"{start}-{prev}" if prev != start else f"{start}")
            start = prev = k
    if start is not None:
        parts.append(f"{start}-{prev}" if prev != start else f"{start}")
    return ", ".join(parts)
