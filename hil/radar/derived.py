"""Derived radar parameters of one (sub)frame, by the firmware's own formulas, and the data port's frame budget.

Formulas follow `demo/utils/mmwdemo_rfparser.c` of SDK 3.5 (c = 3e8 m/s as the firmware takes it):
sampled bandwidth B = S·Ns/Fs; range resolution c·Fs/(2·S·Ns); range-bin step c·Fs/(2·S·Nr); centre frequency
fc = f0 + adcStart·S + B/2; max unambiguous velocity λc/(4·Tloop) where Tloop is the time between two chirps of
the same TX (the sum of the chirp periods idle + rampEnd of one loop); velocity resolution λc/(2·Nloops·Tloop).
Max range is TI's cfg-header convention: 80 % of the complex sample rate as the usable beat frequency
(40 % for complex2x), capped by the 10 MHz IF bandwidth. Memory: radar cube Nr·Nd_chirps·Nva·4 B, detection matrix
Nr·Nd·2 B, azimuth heatmap Nr·Nva_azim·4 B when `guiMonitor` asks for it.

Angle resolutions use the virtual-array geometry of each board as TI's own tracking configurations give it
(`antGeometry0/1` of the people-counting cfgs, in λ/2 units): azimuth ≈ 2/N rad at boresight for N distinct
azimuth positions of the enabled virtual antennas (a uniform λ/2 array of N elements has a Rayleigh width of 2/N).

This module computes; it never decides what is allowed (that is `rules.py`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

from hil.radar.grammar import Firmware
from hil.radar.records import Chirp, GuiMonitor, Profile

SPEED_OF_LIGHT_MPS = 3.0e8            # MMWDEMO_RFPARSER_SPEED_OF_LIGHT_IN_METERS_PER_SEC
IF_BANDWIDTH_HZ = 10.0e6              # xWR6843 IF bandwidth
L3_RAM_BYTES = 786_432                # 768 KiB, all of it given to the demo
HWA_DOPPLER_BYTES = 16_384            # HWA memory for one range bin's Doppler input (Ntx·Nrx·Nchirps·4 B)
MAX_POINTS = 500                      # DPC_OBJDET_MAX_NUM_OBJECTS: the most points a frame can carry
UART_BITS_PER_BYTE = 10               # 8N1
FRAME_HEADER_BYTES = 40
TLV_HEADER_BYTES = 8
FRAME_ALIGN_BYTES = 32

# Virtual-antenna positions per TX, (azimuth, elevation) in λ/2 units, four RX each (TI antGeometry0/1).
_GEOMETRY: dict[Firmware, tuple[tuple[tuple[int, int], ...], ...]] = {
    Firmware.XWR64XX_AOP: (
        ((-1, -1), (-1, 0), (0, -1), (0, 0)),
        ((-3, -3), (-3, -2), (-2, -3), (-2, -2)),
        ((-1, -3), (-1, -2), (0, -3), (0, -2)),
    ),
    Firmware.XWR68XX: (
        ((0, -1), (-1, -1), (-2, -1), (-3, -1)),
        ((-2, 0), (-3, 0), (-4, 0), (-5, 0)),
        ((-4, -1), (-5, -1), (-6, -1), (-7, -1)),
    ),
}
_AZIMUTH_TX_68XX = (0, 2)   # on the ISK/ODS antenna TX1 is the elevation TX: TLV 4 carries TX0 and TX2 only


@dataclass(frozen=True)
class Derived:
    """What a (sub)frame configuration implies; None where the configuration is too incomplete to say."""

    range_resolution_m: float | None = None
    max_range_m: float | None = None
    max_velocity_mps: float | None = None
    velocity_resolution_mps: float | None = None
    chirps_per_frame: int | None = None
    tx_count: int | None = None
    virtual_antennas: int | None = None
    range_bins: int | None = None
    doppler_bins: int | None = None
    radar_cube_bytes: int | None = None
    l3_bytes: int | None = None
    frame_period_ms: float | None = None
    active_frame_time_ms: float | None = None
    duty_cycle: float | None = None
    # beyond the report's fields: what the emulator and the rules need
    range_bin_m: float | None = None
    num_rx: int | None = None
    azimuth_antennas: int | None = None      # virtual antennas in the azimuth heatmap TLV (4 on 68xx, 8 on AOP)
    azimuth_resolution_deg: float | None = None
    elevation_resolution_deg: float | None = None   # None: no elevation aperture
    doppler_chirps: int | None = None
    doppler_step_mps: float | None = None
    sampled_bandwidth_mhz: float | None = None
    centre_frequency_ghz: float | None = None
    wavelength_m: float | None = None
    chirp_loop_time_us: float | None = None  # one loop of chirps: the time between two chirps of the same TX
    detection_matrix_bytes: int | None = None
    heatmap_bytes: int | None = None
    hwa_doppler_bytes: int | None = None
    max_frame_bytes: int | None = None       # a frame's size on the data port with MAX_POINTS points
    max_wire_time_ms: float | None = None    # ... and its time on the wire at the data baud

    #: The fields of the `--json` report, in its order.
    REPORT_FIELDS = (
        "range_resolution_m", "max_range_m", "max_velocity_mps", "velocity_resolution_mps", "chirps_per_frame",
        "tx_count", "virtual_antennas", "range_bins", "doppler_bins", "radar_cube_bytes", "l3_bytes",
        "frame_period_ms", "active_frame_time_ms", "duty_cycle",
    )

    def report(self) -> dict[str, float | int | None]:
        """The report's fields, in order."""
        return {name: getattr(self, name) for name in self.REPORT_FIELDS}

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def with_frame(self, frame_period_ms: float | None, active_frame_time_ms: float | None) -> Derived:
        """The same values with the whole frame's timing (an advanced frame's subframes share one period)."""
        duty = active_frame_time_ms / frame_period_ms if active_frame_time_ms is not None and frame_period_ms else None
        return replace(self, frame_period_ms=frame_period_ms, active_frame_time_ms=active_frame_time_ms,
                       duty_cycle=duty)


def next_pow2(n: int) -> int:
    return 1 if n <= 1 else 1 << (n - 1).bit_length()


def popcount(mask: int) -> int:
    return bin(mask & 0xFFFFFFFF).count("1")


def tx_bits(mask: int) -> tuple[int, ...]:
    """The TX antennas (0..2) a txEnable mask switches on."""
    return tuple(i for i in range(3) if mask >> i & 1)


def usable_beat_fraction(adc_output_fmt: int) -> float:
    """The part of the sample rate usable as beat frequency: 0.8 (complex1x, TI's convention), else 0.4."""
    return 0.8 if adc_output_fmt == 1 else 0.4


def frame_bytes(
    gui: GuiMonitor | None,
    points: int,
    range_bins: int | None,
    doppler_bins: int | None,
    azimuth_antennas: int | None,
) -> int | None:
    """Bytes of one data-port frame carrying `points` points and the TLVs `gui` selects, padding included."""
    if gui is None:
        return None
    size = FRAME_HEADER_BYTES
    if gui.detected_objects in (1, 2):
        size += TLV_HEADER_BYTES + 16 * points
        if gui.detected_objects == 1 and points > 0:
            size += TLV_HEADER_BYTES + 4 * points
    if gui.log_mag_range or gui.noise_profile or gui.range_azimuth_heatmap or gui.range_doppler_heatmap:
        if range_bins is None:
            return None
        if gui.log_mag_range:
            size += TLV_HEADER_BYTES + 2 * range_bins
        if gui.noise_profile:
            size += TLV_HEADER_BYTES + 2 * range_bins
        if gui.range_azimuth_heatmap:
            if azimuth_antennas is None:
                return None
            size += TLV_HEADER_BYTES + 4 * range_bins * azimuth_antennas
        if gui.range_doppler_heatmap:
            if doppler_bins is None:
                return None
            size += TLV_HEADER_BYTES + 2 * range_bins * doppler_bins
    if gui.stats_info:
        size += TLV_HEADER_BYTES + 24 + TLV_HEADER_BYTES + 28   # stats, and temperature which always goes with it
    return size + (-size) % FRAME_ALIGN_BYTES


def wire_time_ms(size_bytes: int, baud: int) -> float:
    """Time a UART at `baud` (8N1) needs for `size_bytes`."""
    return size_bytes * UART_BITS_PER_BYTE / baud * 1e3


def _angle_resolution_deg(positions: Sequence[int]) -> float | None:
    n = len(set(positions))
    return math.degrees(2.0 / n) if n > 1 else None


def derive(
    firmware: Firmware,
    *,
    profile: Profile | None,
    chirps: Sequence[Chirp | None],
    num_loops: int | None,
    num_bursts: int = 1,
    rx_mask: int | None,
    adc_output_fmt: int | None,
    gui: GuiMonitor | None,
    bpm_enabled: bool,
    period_ms: float | None,
    data_baud: int,
) -> Derived:
    """The derived parameters of one (sub)frame: `chirps` is one loop (None where a chirp index is undefined)."""
    num_rx = popcount(rx_mask & 0xF) if rx_mask is not None else None
    loop = _defined_loop(chirps)
    tx_count = len(loop) if loop is not None else None
    chirps_per_frame = len(loop) * num_loops * num_bursts if loop is not None and num_loops is not None else None
    doppler_chirps = num_loops * num_bursts if loop is not None and num_loops is not None else None
    antennas = _virtual_array(firmware, loop, rx_mask)
    ranging = _range_figures(profile, adc_output_fmt, antennas.virtual)
    timing = _loop_timing(profile, loop, num_loops, num_bursts, ranging.wavelength_m, doppler_chirps)
    active_ms = timing.active_frame_time_ms
    duty_cycle = active_ms / period_ms if active_ms is not None and period_ms else None
    doppler_bins, doppler_step_mps = _doppler_bins(firmware, doppler_chirps, timing.chirp_loop_time_us,
                                                   ranging.wavelength_m)
    memory = _memory(gui, ranging.range_bins, doppler_bins, doppler_chirps, antennas, tx_count, num_rx)
    max_frame_bytes = frame_bytes(gui, MAX_POINTS, ranging.range_bins, doppler_bins, antennas.azimuth)
    max_wire_time_ms = wire_time_ms(max_frame_bytes, data_baud) if max_frame_bytes is not None else None
    return Derived(
        range_resolution_m=ranging.range_resolution_m, max_range_m=ranging.max_range_m,
        max_velocity_mps=timing.max_velocity_mps, velocity_resolution_mps=timing.velocity_resolution_mps,
        chirps_per_frame=chirps_per_frame, tx_count=tx_count, virtual_antennas=antennas.virtual,
        range_bins=ranging.range_bins, doppler_bins=doppler_bins, radar_cube_bytes=memory.radar_cube_bytes,
        l3_bytes=memory.l3_bytes, frame_period_ms=period_ms, active_frame_time_ms=active_ms, duty_cycle=duty_cycle,
        range_bin_m=ranging.range_bin_m, num_rx=num_rx, azimuth_antennas=antennas.azimuth,
        azimuth_resolution_deg=antennas.azimuth_resolution_deg,
        elevation_resolution_deg=antennas.elevation_resolution_deg, doppler_chirps=doppler_chirps,
        doppler_step_mps=doppler_step_mps, sampled_bandwidth_mhz=ranging.sampled_bandwidth_mhz,
        centre_frequency_ghz=ranging.centre_frequency_ghz, wavelength_m=ranging.wavelength_m,
        chirp_loop_time_us=timing.chirp_loop_time_us, detection_matrix_bytes=memory.detection_matrix_bytes,
        heatmap_bytes=memory.heatmap_bytes, hwa_doppler_bytes=memory.hwa_doppler_bytes,
        max_frame_bytes=max_frame_bytes, max_wire_time_ms=max_wire_time_ms,
    )


class _Antennas(NamedTuple):
    """The enabled virtual array (None where the loop or the RX mask is undefined)."""

    virtual: int | None = None
    azimuth: int | None = None                      # in the azimuth heatmap TLV
    azimuth_resolution_deg: float | None = None
    elevation_resolution_deg: float | None = None


class _RangeFigures(NamedTuple):
    """What the profile's ramp and sampling give (None where the profile cannot say)."""

    sampled_bandwidth_mhz: float | None = None
    range_resolution_m: float | None = None
    range_bins: int | None = None
    range_bin_m: float | None = None
    centre_frequency_ghz: float | None = None
    wavelength_m: float | None = None
    max_range_m: float | None = None


class _LoopTiming(NamedTuple):
    """What one loop of chirps takes and gives (None where the profile or the loop is undefined)."""

    chirp_loop_time_us: float | None = None
    active_frame_time_ms: float | None = None
    max_velocity_mps: float | None = None
    velocity_resolution_mps: float | None = None


class _Memory(NamedTuple):
    """The demo's buffers, in bytes (None where a dimension is undefined)."""

    radar_cube_bytes: int | None = None
    detection_matrix_bytes: int | None = None
    heatmap_bytes: int | None = None
    l3_bytes: int | None = None
    hwa_doppler_bytes: int | None = None


def _defined_loop(chirps: Sequence[Chirp | None]) -> list[Chirp] | None:
    """The loop's chirps; None when it has none or a chirp index is undefined."""
    slots = list(chirps)
    loop = [c for c in slots if c is not None]
    return loop if bool(slots) and len(loop) == len(slots) else None


def _virtual_array(firmware: Firmware, loop: Sequence[Chirp] | None, rx_mask: int | None) -> _Antennas:
    """The virtual antennas the loop's TX and the enabled RX form, and what the board's array makes of them."""
    if loop is None or rx_mask is None:
        return _Antennas()
    virtual = len(loop) * popcount(rx_mask & 0xF)
    azimuth, azimuth_resolution_deg, elevation_resolution_deg = _antenna_values(firmware, loop, rx_mask, virtual)
    return _Antennas(virtual, azimuth, azimuth_resolution_deg, elevation_resolution_deg)


def _range_figures(profile: Profile | None, adc_output_fmt: int | None, virtual_antennas: int | None) -> _RangeFigures:
    """Sampled bandwidth, range resolution and bins, centre frequency and wavelength, max range of a profile."""
    if profile is None or not (profile.dig_out_sample_rate_ksps > 0 and profile.freq_slope_mhz_us > 0):
        return _RangeFigures()
    fs_hz = profile.dig_out_sample_rate_ksps * 1e3
    slope_hz_s = profile.freq_slope_mhz_us * 1e12
    ns = profile.num_adc_samples
    fraction = usable_beat_fraction(adc_output_fmt if adc_output_fmt is not None else 1)
    beat_hz = min(fraction * fs_hz, IF_BANDWIDTH_HZ)
    max_range_m = beat_hz * SPEED_OF_LIGHT_MPS / (2 * slope_hz_s)
    if not ns > 0:
        return _RangeFigures(max_range_m=max_range_m)
    bandwidth_hz = slope_hz_s * ns / fs_hz
    range_bins = next_pow2(ns)
    if virtual_antennas == 12 and range_bins == 1024:
        range_bins = 1022   # the demo's work-around for rangeProc with 12 virtual antennas
    fc_hz = profile.start_freq_ghz * 1e9 + profile.adc_start_time_us * 1e-6 * slope_hz_s + bandwidth_hz / 2
    centre_frequency_ghz, wavelength_m = (fc_hz / 1e9, SPEED_OF_LIGHT_MPS / fc_hz) if fc_hz > 0 else (None, None)
    return _RangeFigures(
        sampled_bandwidth_mhz=bandwidth_hz / 1e6,
        range_resolution_m=SPEED_OF_LIGHT_MPS * fs_hz / (2 * slope_hz_s * ns),
        range_bins=range_bins,
        range_bin_m=SPEED_OF_LIGHT_MPS * fs_hz / (2 * slope_hz_s * range_bins),
        centre_frequency_ghz=centre_frequency_ghz, wavelength_m=wavelength_m, max_range_m=max_range_m,
    )


def _loop_timing(
    profile: Profile | None,
    loop: Sequence[Chirp] | None,
    num_loops: int | None,
    num_bursts: int,
    wavelength_m: float | None,
    doppler_chirps: int | None,
) -> _LoopTiming:
    """The time between two chirps of the same TX, the active frame time, and the velocities they allow."""
    if profile is None or loop is None:
        return _LoopTiming()
    loop_us: float = sum(profile.idle_time_us + c.idle_time_var_us + profile.ramp_end_time_us for c in loop)
    active_frame_time_ms = loop_us * num_loops * num_bursts / 1e3 if num_loops is not None else None
    max_velocity_mps: float | None = None
    velocity_resolution_mps: float | None = None
    if wavelength_m is not None and loop_us > 0:
        max_velocity_mps = wavelength_m / (4 * loop_us * 1e-6)
        if doppler_chirps:
            velocity_resolution_mps = wavelength_m / (2 * doppler_chirps * loop_us * 1e-6)
    return _LoopTiming(loop_us, active_frame_time_ms, max_velocity_mps, velocity_resolution_mps)


def _doppler_bins(
    firmware: Firmware, doppler_chirps: int | None, chirp_loop_time_us: float | None, wavelength_m: float | None,
) -> tuple[int | None, float | None]:
    """The Doppler FFT's size (at least the demo's floor) and the velocity step of one of its bins."""
    if not doppler_chirps:
        return None, None
    floor, padded = (8, 4) if firmware is Firmware.XWR64XX_AOP else (16, 8)
    doppler_bins = floor if doppler_chirps <= padded else next_pow2(doppler_chirps)
    if chirp_loop_time_us and wavelength_m:
        return doppler_bins, wavelength_m / (2 * doppler_bins * chirp_loop_time_us * 1e-6)
    return doppler_bins, None


def _memory(
    gui: GuiMonitor | None,
    nr: int | None,
    nd: int | None,
    doppler_chirps: int | None,
    antennas: _Antennas,
    tx_count: int | None,
    num_rx: int | None,
) -> _Memory:
    """The radar cube, detection matrix and azimuth heatmap in L3, and the HWA's Doppler input."""
    nva, naz = antennas.virtual, antennas.azimuth
    radar_cube_bytes = nr * doppler_chirps * nva * 4 if nr is not None and doppler_chirps and nva else None
    detection_matrix_bytes = nr * nd * 2 if nr is not None and nd is not None else None
    heatmap_bytes: int | None = None
    if gui is not None and nr is not None and naz is not None:
        heatmap_bytes = nr * naz * 4 if gui.range_azimuth_heatmap else 0
    l3_bytes: int | None = None
    if radar_cube_bytes is not None and detection_matrix_bytes is not None and heatmap_bytes is not None:
        l3_bytes = radar_cube_bytes + detection_matrix_bytes + heatmap_bytes
    hwa_doppler_bytes = (tx_count * num_rx * doppler_chirps * 4
                         if tx_count is not None and num_rx is not None and doppler_chirps else None)
    return _Memory(radar_cube_bytes, detection_matrix_bytes, heatmap_bytes, l3_bytes, hwa_doppler_bytes)


def _antenna_values(
    firmware: Firmware, loop: Sequence[Chirp], rx_mask: int, virtual_antennas: int,
) -> tuple[int, float | None, float | None]:
    """Azimuth heatmap antennas and the azimuth and elevation resolutions from the board's virtual array."""
    geometry = _GEOMETRY[firmware]
    if firmware is Firmware.XWR64XX_AOP:
        azimuth_antennas = virtual_antennas
    else:
        azimuth_slots = sum(1 for c in loop if any(t in _AZIMUTH_TX_68XX for t in tx_bits(c.tx_mask)))
        azimuth_antennas = azimuth_slots * popcount(rx_mask & 0xF)
    rx_on = [r for r in range(4) if rx_mask >> r & 1]
    positions = [geometry[t][r] for c in loop for t in tx_bits(c.tx_mask) for r in rx_on]
    if not positions:
        return azimuth_antennas, None, None
    return (azimuth_antennas, _angle_resolution_deg([p[0] for p in positions]),
            _angle_resolution_deg([p[1] for p in positions]))
