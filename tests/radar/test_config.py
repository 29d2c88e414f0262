"""The typed configuration: records, the per-subframe view, and model -> text -> model round trips."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from hil.radar.check import check_text
from hil.radar.config import DemoSubframe, RadarConfig
from hil.radar.derived import HWA_DOPPLER_BYTES, L3_RAM_BYTES
from hil.radar.firmware import SensorState, run_lines
from hil.radar.grammar import Firmware
from hil.radar.records import (
    AdcBufCfg,
    AdcCfg,
    AdvFrameCfg,
    AnalogMonitor,
    AoaFov,
    BpmCfg,
    CalibData,
    CalibDcRangeSig,
    CfarCfg,
    ChannelCfg,
    Chirp,
    ClutterRemoval,
    CompRangeBias,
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
from tests.radar.cfgtext import BASE


def test_line_numbers_are_not_part_of_equality():
    a = ChannelCfg(15, 7, 0, line=3)
    b = ChannelCfg(15, 7, 0, line=9)
    assert a == b and a.line == 3
    assert a.to_line() == "channelCfg 15 7 0"
    assert CfarCfg(2, 8, 4, 3, 0, 15.0, 1).to_line(-1, 0) == "cfarCfg -1 0 2 8 4 3 0 15 1"
    assert CalibData(0, 0, 0x1f0000).to_line() == "calibData 0 0 0x1f0000"


def test_running_configuration_view():
    config = run_lines(BASE).running
    sub = config.subframes[0]
    assert config.num_subframes == 1 and not config.advanced
    assert sub.profile.start_freq_ghz == 60.25 and sub.chirp_indices == (0, 1, 2)
    assert [c.tx_mask for c in sub.chirps] == [1, 2, 4] and sub.tx_mask == 7 and sub.rx_mask == 15
    assert sub.num_loops == 64 and sub.period_ms == 66.667
    assert sub.gui.detected_objects == 1 and sub.cfar_range.threshold_db == 15.0
    assert sub.range_window_m == (0.2, 8.0) and sub.doppler_window_mps == (-6.5, 6.5)
    assert sub.azimuth_window_deg == (-65.0, 65.0) and sub.elevation_window_deg == (-65.0, 65.0)
    assert sub.clutter_removal and not sub.extended_max_velocity
    assert sub.derived.range_bin_m > 0 and sub.derived.num_rx == 4


def test_later_definitions_win():
    p0 = Profile(0, 60.0, 7, 3, 24, 0, 0, 100, 1, 64, 10000, 0, 0, 158)
    p0b = Profile(0, 61.0, 7, 3, 24, 0, 0, 100, 1, 64, 10000, 0, 0, 158)
    config = RadarConfig(Firmware.XWR64XX_AOP, 1, ChannelCfg(15, 1), AdcCfg(2, 1), LowPower(), (p0, p0b),
                         (Chirp(0, 3, 0, tx_mask=1), Chirp(2, 2, 0, tx_mask=1, idle_time_var_us=1.0)),
                         FrameCfg(0, 3, 16, 0, 50.0), None, (), (DemoSubframe(),))
    assert config.profile(0) is p0b
    assert config.chirp_at(2).idle_time_var_us == 1.0 and config.chirp_at(3).idle_time_var_us == 0.0
    assert config.chirp_at(4) is None


def test_ring_cfg_round_trips():
    config = run_lines(BASE).running
    again = run_lines(config.to_text().splitlines())
    assert again.state is SensorState.STARTED and again.running == config


# --- generated valid configurations --------------------------------------------------------------------------------

def _q(x: float, step: float) -> float:
    return round(round(x / step) * step, 6)


@st.composite
def profiles(draw, profile_id: int) -> Profile:
    samples = draw(st.sampled_from([32, 64, 100, 128, 200, 256]))
    rate = draw(st.integers(2000, 12500))
    slope = _q(draw(st.floats(10.0, 120.0)), 0.5)
    adc_start = _q(draw(st.floats(3.0, 10.0)), 0.5)
    ramp_end = math.ceil(adc_start + samples / (rate / 1e3) + draw(st.floats(0.2, 5.0)))
    sweep = slope * ramp_end / 1e3
    if sweep > 3.9:
        slope = _q(3.9e3 / ramp_end, 0.5) - 0.5
        sweep = slope * ramp_end / 1e3
    start = _q(draw(st.floats(60.0, 64.0 - sweep)), 0.05)
    start = min(start, _q(64.0 - sweep - 0.05, 0.05))
    idle = _q(draw(st.floats(2.0, 200.0)), 0.5)
    gain = draw(st.sampled_from([30, 36, 40, 48, 158, 94]))
    return Profile(profile_id, max(start, 60.0), idle, adc_start, float(ramp_end), 0, 0, slope, 1.0, samples, rate,
                   0, 0, gain)


@st.composite
def demo_settings(draw, firmware: Firmware, heatmap: bool) -> DemoSubframe:
    lo = draw(st.integers(-90, 0))
    return DemoSubframe(
        gui=GuiMonitor(draw(st.sampled_from([1, 2])), draw(st.integers(0, 1)), draw(st.integers(0, 1)),
                       int(heatmap), draw(st.integers(0, 1)), draw(st.integers(0, 1))),
        cfar_range=CfarCfg(2, 8, 4, 3, 0, _q(draw(st.floats(5.0, 30.0)), 0.25), draw(st.integers(0, 1))),
        cfar_doppler=CfarCfg(0, 2, 1, 2, 1, _q(draw(st.floats(5.0, 30.0)), 0.25), draw(st.integers(0, 1))),
        multi_obj=MultiObjBeamForming(draw(st.integers(0, 1)), _q(draw(st.floats(0.1, 0.9)), 0.05)),
        calib_dc=CalibDcRangeSig(0, -5, 8, 256),
        clutter=ClutterRemoval(draw(st.integers(0, 1))),
        aoa_fov=AoaFov(lo, draw(st.integers(1, 90)), -90, 90),
        fov_range=FovWindow(0.25, _q(draw(st.floats(1.0, 50.0)), 0.25)),
        fov_doppler=FovWindow(-1.5, 1.5),
        ext_max_vel=ExtendedMaxVelocity(0),
        adcbuf=AdcBufCfg(0, 1, 1, 1),
        lvds=LvdsStreamCfg(0, 0, 0),
        bpm=BpmCfg(0, 0, 0) if firmware is Firmware.XWR68XX else None,
    )


def _fits(firmware: Firmware, profile: Profile, tx: int, loops: int, heatmap: bool) -> bool:
    nr = 1 << (profile.num_adc_samples - 1).bit_length()
    nd = max(1 << (loops - 1).bit_length(), 8 if firmware is Firmware.XWR64XX_AOP else 16)
    heat = nr * tx * 4 * 4 if heatmap else 0
    l3 = nr * loops * tx * 4 * 4 + nr * nd * 2 + heat
    return l3 <= L3_RAM_BYTES and tx * 4 * loops * 4 <= HWA_DOPPLER_BYTES and 2 * 12 < nr


@st.composite
def configurations(draw) -> RadarConfig:
    firmware = draw(st.sampled_from(Firmware))
    advanced = draw(st.booleans())
    n_sub = draw(st.integers(1, 3)) if advanced else 1
    tx = draw(st.integers(1, 3))
    tx_masks = [1, 2, 4][:tx]
    profiles_, chirps, subframe_cfgs, demo, heatmaps = [], [], [], [], []
    index = 0
    for i in range(n_sub):
        profile = draw(profiles(i))
        loops = draw(st.integers(1, 63)) * 4 if firmware is Firmware.XWR68XX else draw(st.integers(2, 255))
        heatmap = draw(st.booleans())
        if not _fits(firmware, profile, tx, loops, heatmap):
            loops, heatmap = 4 if firmware is Firmware.XWR68XX else 2, False
        if not _fits(firmware, profile, tx, loops, heatmap):
            profile = Profile(i, 60.0, 7.0, 3.0, 15.0, 0, 0, 100.0, 1.0, 64, 10000, 0, 0, 158)
        profiles_.append(profile)
        first = index
        for mask in tx_masks:
            chirps.append(Chirp(index, index, i, tx_mask=mask))
            index += 1
        chirp_us = (profile.idle_time_us + profile.ramp_end_time_us) * tx * loops
        period = _q(chirp_us / 1e3 + 0.5 + draw(st.floats(0.0, 100.0)), 0.25)
        subframe_cfgs.append(SubFrameCfg(i, 0, first, tx, loops, period, 0, 1, 1, period))
        demo.append(draw(demo_settings(firmware, heatmap)))
        heatmaps.append(heatmap)
    if advanced:
        frame, adv = None, AdvFrameCfg(n_sub, 0, 0, 1, 0.0)
    else:
        s = subframe_cfgs[0]
        frame = FrameCfg(0, tx - 1, s.num_loops, draw(st.integers(0, 100)), s.subframe_period_ms, 1, 0.0)
        adv, subframe_cfgs = None, []
    # identical settings are written once with subFrameIdx -1; only where each subframe fits the first's heatmap
    # choice (shared, the first's heatmap made a subframe sized without one overflow L3: a finding of this test)
    if draw(st.booleans()) and n_sub > 1 and len(set(heatmaps)) == 1:
        demo = [demo[0]] * n_sub
    baud = draw(st.sampled_from([921600, 115200, 1250000, 3125000]))
    return RadarConfig(
        firmware=firmware, dfe_mode=3 if advanced else 1, channel=ChannelCfg(15, sum(tx_masks), 0),
        adc=AdcCfg(2, 1), low_power=LowPower(0, 0), profiles=tuple(profiles_), chirps=tuple(chirps), frame=frame,
        adv_frame=adv, subframe_cfgs=tuple(subframe_cfgs), demo=tuple(demo),
        comp_range_bias=CompRangeBias(0.0, tuple(draw(st.sampled_from([1.0, -1.0, 0.0, 0.5])) for _ in range(24))),
        measure_range_bias=MeasureRangeBias(0, 1.5, 0.2), analog_monitor=AnalogMonitor(0, 0),
        cq_rx_sat=(CqRxSatMonitor(0, 3, 4, 63, 0),), cq_sig_img=(CqSigImgMonitor(0, 127, 4),),
        calib_data=CalibData(0, 0, 0), data_baud=baud,
    )


@settings(max_examples=120)
@given(configurations())
def test_generated_configurations_round_trip_and_are_accepted(config):
    text = config.to_text()
    model = run_lines(text.splitlines(), config.firmware)
    assert model.state is SensorState.STARTED, [f for f in model.findings if f.severity == "error"]
    assert model.running == config
    assert model.running.to_text() == text
    result = check_text(text, firmware=config.firmware)
    assert result.accepted, result.errors
    assert result.derived["chirps_per_frame"] == config.derived.chirps_per_frame
