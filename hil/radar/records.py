"""The cfg's commands as typed records: one frozen record per CLI command, its arguments in the command's order
and in the units the CLI takes (GHz, µs, MHz/µs, ksps, ms, m, m/s, degrees). Each remembers the cfg line it came
from (`line`, not part of equality, so a configuration read back from its own `to_text()` compares equal) and
writes itself back as cfg text. `hil.radar.config` assembles them into what the sensor runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import ClassVar

from hil.radar.grammar import format_number

DEFAULT_DATA_BAUD = 921_600
SUBFRAME_SLOTS = 4          # RL_MAX_SUBFRAMES: the demo keeps four per-subframe configurations

Number = int | float


@dataclass(frozen=True)
class Record:
    """A command's arguments as typed fields (in argument order) plus the line that set them."""

    COMMAND: ClassVar[str] = ""
    line: int | None = field(default=None, compare=False, kw_only=True)

    def values(self) -> tuple[Number, ...]:
        return tuple(getattr(self, f.name) for f in fields(self) if f.name != "line")

    @classmethod
    def from_values(cls, values: Sequence[Number], line: int | None = None):
        names = [f.name for f in fields(cls) if f.name != "line"]
        return cls(**dict(zip(names, values, strict=True)), line=line)

    def to_line(self, *prefix: Number) -> str:
        return " ".join([self.COMMAND, *(format_number(v) for v in (*prefix, *self.values()))])


# --- mmWave extension commands ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ChannelCfg(Record):
    COMMAND = "channelCfg"
    rx_mask: int
    tx_mask: int
    cascading: int = 0


@dataclass(frozen=True)
class AdcCfg(Record):
    COMMAND = "adcCfg"
    num_adc_bits: int          # 0 = 12, 1 = 14, 2 = 16 bit
    adc_output_fmt: int        # 0 = real, 1 = complex1x, 2 = complex2x


@dataclass(frozen=True)
class LowPower(Record):
    COMMAND = "lowPower"
    reserved: int = 0
    lp_adc_mode: int = 0


@dataclass(frozen=True)
class Profile(Record):
    COMMAND = "profileCfg"
    profile_id: int
    start_freq_ghz: float
    idle_time_us: float
    adc_start_time_us: float
    ramp_end_time_us: float
    tx_out_power_backoff: int    # one byte per TX, each a back-off code in dB
    tx_phase_shifter: int
    freq_slope_mhz_us: float
    tx_start_time_us: float
    num_adc_samples: int
    dig_out_sample_rate_ksps: int
    hpf_corner1: int
    hpf_corner2: int
    rx_gain: int                 # bits 5:0 VGA gain in dB (even), bits 7:6 RF gain target

    @property
    def sweep_end_ghz(self) -> float:
        """The RF frequency at the end of the ramp."""
        return self.start_freq_ghz + self.freq_slope_mhz_us * self.ramp_end_time_us / 1e3

    @property
    def adc_sampling_time_us(self) -> float:
        return self.num_adc_samples / (self.dig_out_sample_rate_ksps / 1e3) if self.dig_out_sample_rate_ksps else 0.0


@dataclass(frozen=True)
class Chirp(Record):
    COMMAND = "chirpCfg"
    start_idx: int
    end_idx: int
    profile_id: int
    start_freq_var_hz: float = 0.0
    freq_slope_var_khz_us: float = 0.0
    idle_time_var_us: float = 0.0
    adc_start_time_var_us: float = 0.0
    tx_mask: int = 1


@dataclass(frozen=True)
class FrameCfg(Record):
    COMMAND = "frameCfg"
    chirp_start_idx: int
    chirp_end_idx: int
    num_loops: int
    num_frames: int              # 0 = run until sensorStop
    frame_period_ms: float
    trigger_select: int = 1      # 1 = software, 2 = hardware (SYNC_IN)
    trigger_delay_ms: float = 0.0


@dataclass(frozen=True)
class AdvFrameCfg(Record):
    COMMAND = "advFrameCfg"
    num_subframes: int
    force_profile: int
    num_frames: int
    trigger_select: int
    trigger_delay_ms: float


@dataclass(frozen=True)
class SubFrameCfg(Record):
    COMMAND = "subFrameCfg"
    subframe: int
    force_profile_idx: int
    chirp_start_idx: int
    num_chirps: int
    num_loops: int
    burst_period_ms: float
    chirp_start_idx_offset: int
    num_bursts: int
    num_burst_loops: int
    subframe_period_ms: float


@dataclass(frozen=True)
class ContModeCfg(Record):
    COMMAND = "contModeCfg"
    start_freq_ghz: float
    tx_out_power_backoff: int
    tx_phase_shifter: int
    dig_out_sample_rate_ksps: int
    hpf_corner1: int
    hpf_corner2: int
    rx_gain: int
    reserved: int
    num_samples: int


@dataclass(frozen=True)
class BpmCfgAdvanced(Record):
    COMMAND = "bpmCfgAdvanced"
    chirp_start_idx: int
    chirp_end_idx: int
    const_bpm_val: int


# --- demo commands kept per subframe (the subFrameIdx argument is the slot, not a field) -------------------------

@dataclass(frozen=True)
class GuiMonitor(Record):
    COMMAND = "guiMonitor"
    detected_objects: int        # 0 off, 1 points + side info, 2 points only
    log_mag_range: int
    noise_profile: int
    range_azimuth_heatmap: int
    range_doppler_heatmap: int
    stats_info: int


@dataclass(frozen=True)
class CfarCfg(Record):
    COMMAND = "cfarCfg"
    average_mode: int            # 0 CA, 1 CAGO, 2 CASO
    win_len: int
    guard_len: int
    noise_div_shift: int
    cyclic_mode: int
    threshold_db: float
    peak_grouping: int


@dataclass(frozen=True)
class MultiObjBeamForming(Record):
    COMMAND = "multiObjBeamForming"
    enabled: int
    threshold: float


@dataclass(frozen=True)
class CalibDcRangeSig(Record):
    COMMAND = "calibDcRangeSig"
    enabled: int
    negative_bin: int
    positive_bin: int
    num_avg: int


@dataclass(frozen=True)
class ClutterRemoval(Record):
    COMMAND = "clutterRemoval"
    enabled: int


@dataclass(frozen=True)
class AdcBufCfg(Record):
    COMMAND = "adcbufCfg"
    adc_output_fmt: int          # 0 = complex (the only value the demo takes)
    sample_swap: int
    chan_interleave: int
    chirp_threshold: int


@dataclass(frozen=True)
class AoaFov(Record):
    COMMAND = "aoaFovCfg"
    min_azimuth_deg: int
    max_azimuth_deg: int
    min_elevation_deg: int
    max_elevation_deg: int


@dataclass(frozen=True)
class FovWindow(Record):
    COMMAND = "cfarFovCfg"
    min: float                   # metres for range, m/s for Doppler
    max: float


@dataclass(frozen=True)
class ExtendedMaxVelocity(Record):
    COMMAND = "extendedMaxVelocity"
    enabled: int


@dataclass(frozen=True)
class BpmCfg(Record):
    COMMAND = "bpmCfg"
    enabled: int
    chirp0_idx: int
    chirp1_idx: int


@dataclass(frozen=True)
class LvdsStreamCfg(Record):
    COMMAND = "lvdsStreamCfg"
    enable_header: int
    data_fmt: int
    enable_sw: int


# --- demo commands kept once ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CompRangeBias(Record):
    COMMAND = "compRangeBiasAndRxChanPhase"
    range_bias_m: float
    phases: tuple[float, ...]    # Re, Im for each TX×RX pair (3×4), as the CLI lists them

    def values(self) -> tuple[Number, ...]:
        return (self.range_bias_m, *self.phases)

    @classmethod
    def from_values(cls, values: Sequence[Number], line: int | None = None) -> CompRangeBias:
        return cls(float(values[0]), tuple(float(v) for v in values[1:]), line=line)


@dataclass(frozen=True)
class MeasureRangeBias(Record):
    COMMAND = "measureRangeBiasAndRxChanPhase"
    enabled: int
    target_distance_m: float
    search_win_m: float


@dataclass(frozen=True)
class CqRxSatMonitor(Record):
    COMMAND = "CQRxSatMonitor"
    profile: int
    sat_mon_sel: int
    pri_slice_duration: int
    num_slices: int
    rx_chan_mask: int


@dataclass(frozen=True)
class CqSigImgMonitor(Record):
    COMMAND = "CQSigImgMonitor"
    profile: int
    num_slices: int
    num_samples_per_slice: int


@dataclass(frozen=True)
class AnalogMonitor(Record):
    COMMAND = "analogMonitor"
    rx_saturation: int
    sig_img_band: int


@dataclass(frozen=True)
class CalibData(Record):
    COMMAND = "calibData"
    save_enable: int
    restore_enable: int
    flash_offset: int

    def to_line(self, *prefix: Number) -> str:
        return f"{self.COMMAND} {self.save_enable} {self.restore_enable} 0x{self.flash_offset:x}"
