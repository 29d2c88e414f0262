"""The typed configuration of an out-of-box demo: one record per CLI command, and `RadarConfig`, the whole of it.

Each record holds a command's arguments in the command's order, in the units the CLI takes (GHz, µs, MHz/µs, ksps,
ms, m, m/s, degrees), and remembers the cfg line it came from (`line`, not part of equality, so a configuration
read back from its own `to_text()` compares equal). `RadarConfig` is what the sensor runs after `sensorStart`;
`RadarConfig.subframes` is the per-(sub)frame view the emulator reads: the profile, the chirps of one loop, the
masks, the `guiMonitor` flags, the CFAR and field-of-view windows, and `derived` (see `derived.py`).

This module holds values and writes them back as cfg text; it does not judge them (`rules.py`) and does not know
the CLI's state machine (`firmware.py`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

from hil.radar.derived import Derived, derive
from hil.radar.grammar import Firmware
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


@dataclass(frozen=True)
class DemoSubframe:
    """The demo's per-subframe settings (`guiMonitor`, `cfarCfg`, ... with a subFrameIdx argument)."""

    gui: GuiMonitor | None = None
    cfar_range: CfarCfg | None = None
    cfar_doppler: CfarCfg | None = None
    multi_obj: MultiObjBeamForming | None = None
    calib_dc: CalibDcRangeSig | None = None
    clutter: ClutterRemoval | None = None
    aoa_fov: AoaFov | None = None
    fov_range: FovWindow | None = None
    fov_doppler: FovWindow | None = None
    ext_max_vel: ExtendedMaxVelocity | None = None
    adcbuf: AdcBufCfg | None = None
    lvds: LvdsStreamCfg | None = None
    bpm: BpmCfg | None = None    # 68xx image only


#: The per-subframe commands in the order `to_text` writes them, with the DemoSubframe field(s) they fill.
SUBFRAME_COMMANDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("adcbufCfg", ("adcbuf",)),
    ("guiMonitor", ("gui",)),
    ("cfarCfg", ("cfar_range", "cfar_doppler")),
    ("multiObjBeamForming", ("multi_obj",)),
    ("calibDcRangeSig", ("calib_dc",)),
    ("clutterRemoval", ("clutter",)),
    ("aoaFovCfg", ("aoa_fov",)),
    ("cfarFovCfg", ("fov_range", "fov_doppler")),
    ("extendedMaxVelocity", ("ext_max_vel",)),
    ("bpmCfg", ("bpm",)),
    ("lvdsStreamCfg", ("lvds",)),
)
_DIRECTION_FIELDS = {"cfar_range": 0, "cfar_doppler": 1, "fov_range": 0, "fov_doppler": 1}


@dataclass(frozen=True)
class Subframe:
    """One subframe as the sensor runs it (a legacy frame is subframe 0)."""

    index: int
    profile: Profile | None          # the one profile its chirps use (None if they name none or several)
    chirp_indices: tuple[int, ...]   # the chirp indices of one loop
    chirps: tuple[Chirp | None, ...]  # the chirpCfg in force for each index (None: undefined)
    num_loops: int | None
    num_bursts: int
    period_ms: float | None
    rx_mask: int | None
    tx_mask: int                     # every TX some chirp of the loop enables
    settings: DemoSubframe
    firmware: Firmware
    adc_output_fmt: int | None
    data_baud: int

    @property
    def gui(self) -> GuiMonitor | None:
        return self.settings.gui

    @property
    def cfar_range(self) -> CfarCfg | None:
        return self.settings.cfar_range

    @property
    def cfar_doppler(self) -> CfarCfg | None:
        return self.settings.cfar_doppler

    @property
    def range_window_m(self) -> tuple[float, float] | None:
        w = self.settings.fov_range
        return (w.min, w.max) if w else None

    @property
    def doppler_window_mps(self) -> tuple[float, float] | None:
        w = self.settings.fov_doppler
        return (w.min, w.max) if w else None

    @property
    def azimuth_window_deg(self) -> tuple[float, float] | None:
        a = self.settings.aoa_fov
        return (float(a.min_azimuth_deg), float(a.max_azimuth_deg)) if a else None

    @property
    def elevation_window_deg(self) -> tuple[float, float] | None:
        a = self.settings.aoa_fov
        return (float(a.min_elevation_deg), float(a.max_elevation_deg)) if a else None

    @property
    def clutter_removal(self) -> bool:
        return bool(self.settings.clutter and self.settings.clutter.enabled)

    @property
    def extended_max_velocity(self) -> bool:
        return bool(self.settings.ext_max_vel and self.settings.ext_max_vel.enabled)

    @property
    def bpm_enabled(self) -> bool:
        return bool(self.settings.bpm and self.settings.bpm.enabled)

    @cached_property
    def derived(self) -> Derived:
        return derive(
            self.firmware, profile=self.profile, chirps=self.chirps, num_loops=self.num_loops,
            num_bursts=self.num_bursts, rx_mask=self.rx_mask, adc_output_fmt=self.adc_output_fmt,
            gui=self.gui, bpm_enabled=self.bpm_enabled, period_ms=self.period_ms, data_baud=self.data_baud,
        )


MAX_CHIRP_INDEX = 511


def _chirp_range(first: int, last: int) -> tuple[int, ...]:
    """The chirp indices of one loop; empty when the indices are outside 0..511 (a rule refuses those)."""
    if not 0 <= first <= last <= MAX_CHIRP_INDEX:
        return ()
    return tuple(range(first, last + 1))


@dataclass(frozen=True)
class RadarConfig:
    """Everything the CLI stored for one run of the sensor, as `sensorStart` hands it to the RF and data path."""

    firmware: Firmware
    dfe_mode: int | None
    channel: ChannelCfg | None
    adc: AdcCfg | None
    low_power: LowPower | None
    profiles: tuple[Profile, ...]
    chirps: tuple[Chirp, ...]
    frame: FrameCfg | None
    adv_frame: AdvFrameCfg | None
    subframe_cfgs: tuple[SubFrameCfg | None, ...]
    demo: tuple[DemoSubframe, ...]
    comp_range_bias: CompRangeBias | None = None
    measure_range_bias: MeasureRangeBias | None = None
    analog_monitor: AnalogMonitor | None = None
    cq_rx_sat: tuple[CqRxSatMonitor, ...] = ()
    cq_sig_img: tuple[CqSigImgMonitor, ...] = ()
    calib_data: CalibData | None = None
    cont_mode: ContModeCfg | None = None
    bpm_advanced: tuple[BpmCfgAdvanced, ...] = ()
    data_baud: int = DEFAULT_DATA_BAUD

    @property
    def advanced(self) -> bool:
        return self.dfe_mode == 3

    @property
    def num_subframes(self) -> int:
        """How many subframes the data path runs (MmwDemo_RFParser_getNumSubFrames)."""
        if self.advanced and self.adv_frame is not None:
            return max(0, min(self.adv_frame.num_subframes, SUBFRAME_SLOTS))
        return 1

    def profile(self, profile_id: int) -> Profile | None:
        """The profile a chirp naming `profile_id` uses: the latest definition (the mmWave list adds at its head)."""
        for p in reversed(self.profiles):
            if p.profile_id == profile_id:
                return p
        return None

    def chirp_at(self, index: int) -> Chirp | None:
        """The chirpCfg in force for chirp `index`: the last one that covers it."""
        for c in reversed(self.chirps):
            if c.start_idx <= index <= c.end_idx:
                return c
        return None

    @cached_property
    def subframes(self) -> tuple[Subframe, ...]:
        out = []
        for i in range(self.num_subframes):
            indices: tuple[int, ...]
            loops: int | None
            period: float | None
            if self.advanced:
                sf = self.subframe_cfgs[i] if i < len(self.subframe_cfgs) else None
                if sf is None:
                    indices, loops, bursts, period = (), None, 1, None
                else:
                    indices = _chirp_range(sf.chirp_start_idx, sf.chirp_start_idx + sf.num_chirps - 1)
                    loops, bursts = sf.num_loops, max(sf.num_bursts, 1) * max(sf.num_burst_loops, 1)
                    period = sf.subframe_period_ms
            elif self.frame is not None:
                f = self.frame
                indices = _chirp_range(f.chirp_start_idx, f.chirp_end_idx)
                loops, bursts, period = f.num_loops, 1, f.frame_period_ms
            else:
                indices, loops, bursts, period = (), None, 1, None
            chirps = tuple(self.chirp_at(k) for k in indices)
            profile_ids = {c.profile_id for c in chirps if c is not None}
            if len(profile_ids) == 1:
                profile = self.profile(profile_ids.pop())
            else:   # no chirps chosen yet (no frame): a lone profile still tells range figures
                profile = self.profiles[0] if not profile_ids and len(self.profiles) == 1 else None
            tx_mask = 0
            for c in chirps:
                if c is not None:
                    tx_mask |= c.tx_mask
            settings = self.demo[i] if i < len(self.demo) else DemoSubframe()
            out.append(Subframe(
                index=i, profile=profile, chirp_indices=indices, chirps=chirps, num_loops=loops, num_bursts=bursts,
                period_ms=period, rx_mask=self.channel.rx_mask if self.channel else None, tx_mask=tx_mask,
                settings=settings, firmware=self.firmware,
                adc_output_fmt=self.adc.adc_output_fmt if self.adc else None, data_baud=self.data_baud,
            ))
        return tuple(out)

    @property
    def frame_period_ms(self) -> float | None:
        """The frame period: frameCfg's, or the sum of an advanced frame's subframe periods."""
        if not self.advanced:
            return self.frame.frame_period_ms if self.frame else None
        periods = [s.period_ms for s in self.subframes]
        known = [p for p in periods if p is not None]
        return sum(known) if periods and len(known) == len(periods) else None

    @property
    def active_frame_time_ms(self) -> float | None:
        times = [s.derived.active_frame_time_ms for s in self.subframes]
        known = [t for t in times if t is not None]
        return sum(known) if times and len(known) == len(times) else None

    @cached_property
    def derived(self) -> Derived:
        """The report's derived values: subframe 0's, with the whole frame's timing and the largest L3 use."""
        if not self.subframes:
            return Derived(frame_period_ms=self.frame_period_ms)
        first = self.subframes[0].derived
        if len(self.subframes) == 1:
            return first
        l3 = [s.derived.l3_bytes for s in self.subframes]
        known = [b for b in l3 if b is not None]
        first = replace(first, l3_bytes=max(known) if len(known) == len(l3) else None)
        return first.with_frame(self.frame_period_ms, self.active_frame_time_ms)

    # --- writing it back -----------------------------------------------------------------------------------------

    def to_text(self) -> str:
        """The cfg text that configures a freshly booted (or stopped) sensor to exactly this configuration."""
        lines = ["sensorStop", "flushCfg"]
        if self.dfe_mode is not None:
            lines.append(f"dfeDataOutputMode {self.dfe_mode}")
        for record in (self.channel, self.adc):
            if record is not None:
                lines.append(record.to_line())
        lines += self._subframe_lines("adcbufCfg")
        if self.low_power is not None:
            lines.append(self.low_power.to_line())
        lines += [p.to_line() for p in self.profiles]
        lines += [c.to_line() for c in self.chirps]
        lines += [b.to_line() for b in self.bpm_advanced]
        if self.frame is not None:
            lines.append(self.frame.to_line())
        if self.adv_frame is not None:
            lines.append(self.adv_frame.to_line())
        lines += [s.to_line() for s in self.subframe_cfgs if s is not None]
        if self.cont_mode is not None:
            lines.append(self.cont_mode.to_line())
        for command, _ in SUBFRAME_COMMANDS:
            if command not in ("adcbufCfg", "lvdsStreamCfg"):
                lines += self._subframe_lines(command)
        for bias in (self.comp_range_bias, self.measure_range_bias):
            if bias is not None:
                lines.append(bias.to_line())
        lines += [m.to_line() for m in self.cq_rx_sat]
        lines += [m.to_line() for m in self.cq_sig_img]
        if self.analog_monitor is not None:
            lines.append(self.analog_monitor.to_line())
        lines += self._subframe_lines("lvdsStreamCfg")
        if self.data_baud != DEFAULT_DATA_BAUD:
            lines.append(f"configDataPort {self.data_baud} 1")
        if self.calib_data is not None:
            lines.append(self.calib_data.to_line())
        lines.append("sensorStart")
        return "\n".join(lines) + "\n"

    def _subframe_lines(self, command: str) -> list[str]:
        names = dict(SUBFRAME_COMMANDS)[command]
        out = []
        for name in names:
            records = [getattr(d, name) for d in self.demo]
            if not records or all(r is None for r in records):
                continue
            prefix = (_DIRECTION_FIELDS[name],) if name in _DIRECTION_FIELDS else ()
            if all(r == records[0] for r in records) and records[0] is not None:
                out.append(records[0].to_line(-1, *prefix))
            else:
                out += [r.to_line(i, *prefix) for i, r in enumerate(records) if r is not None]
        return out
