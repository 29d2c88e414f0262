"""The demo's processing chain, set per subframe (`demo/xwr64xx/mmw/mmw_cli.c`): what the data path sends
(`guiMonitor`), how it detects (`cfarCfg`, `cfarFovCfg`, `aoaFovCfg`, `multiObjBeamForming`, `clutterRemoval`,
`calibDcRangeSig`, `extendedMaxVelocity`), and how samples reach and leave it (`adcbufCfg`, `lvdsStreamCfg`,
`bpmCfg` on the 68xx image).

Every command here takes a subFrameIdx (-1 = all four) that `FirmwareModel.execute` has already checked. The
setting is stored per subframe and marked pending; while the sensor runs, a dynamic command also changes the
running configuration at once (`spec.dynamic`), as the demo applies it at the next frame boundary.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from hil.radar.config import DemoSubframe
from hil.radar.firmware_state import DONE, FirmwareState, Reply, SensorState, error
from hil.radar.grammar import CommandSpec
from hil.radar.records import (
    SUBFRAME_SLOTS,
    AdcBufCfg,
    AoaFov,
    BpmCfg,
    CalibDcRangeSig,
    CfarCfg,
    ClutterRemoval,
    ExtendedMaxVelocity,
    FovWindow,
    GuiMonitor,
    LvdsStreamCfg,
    MultiObjBeamForming,
    Number,
)


def _set_slot(fw: FirmwareState, spec: CommandSpec, subframe: Number, field_name: str,
              update: Callable[[DemoSubframe], DemoSubframe]) -> Reply:
    """MmwDemo_CfgUpdate: `update` the subframe's settings (-1 = all four) and mark `field_name` pending."""
    index = int(subframe)                           # an int already: the subFrameIdx checked by execute
    slots = range(SUBFRAME_SLOTS) if index == -1 else (index,)
    started = fw.sensor is SensorState.STARTED
    for i in slots:
        fw.demo.slots[i] = update(fw.demo.slots[i])
        if not started:                             # a running sensor has taken it already
            fw.demo.pending[i].add(field_name)
    if started and spec.dynamic and fw.running is not None:
        demo = tuple(update(s) if i in slots else s for i, s in enumerate(fw.running.demo))
        fw.running = replace(fw.running, demo=demo)
    return DONE


def gui_monitor(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    gui = GuiMonitor.from_values(values[1:], fw.line_no)
    if gui.detected_objects not in (0, 1, 2):
        fw.note(spec.name, f"detectedObjects {gui.detected_objects} must be 0 (off), 1 (points and side info) or "
                           f"2 (points only)", "warning")
    return _set_slot(fw, spec, values[0], "gui", lambda s: replace(s, gui=gui))


def cfar_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    threshold = values[7]
    if threshold > 100.0:
        fw.note(spec.name, f"thresholdScale {threshold:g} dB exceeds 100 dB (a CFAR threshold from before SDK 3.2 "
                           f"was linear; now it is in dB)")
        return error("Error: Maximum value for CFAR thresholdScale is 100.0 dB.")
    direction = values[1]
    if direction not in (0, 1):
        fw.note(spec.name, f"procDirection {direction} must be 0 (range) or 1 (Doppler); the firmware takes it as "
                           f"Doppler")
    if values[2] not in (0, 1, 2):
        fw.note(spec.name, f"averageMode {values[2]} must be 0 (CA), 1 (CAGO) or 2 (CASO)")
    ints = [int(v) & 0xFF for v in values[2:7]]                   # the DPU's uint8_t fields
    cfar = CfarCfg.from_values([*ints, threshold, int(values[8]) & 0xFF], fw.line_no)
    if direction == 0:
        return _set_slot(fw, spec, values[0], "cfar_range", lambda s: replace(s, cfar_range=cfar))
    return _set_slot(fw, spec, values[0], "cfar_doppler", lambda s: replace(s, cfar_doppler=cfar))


def multi_obj_beam_forming(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    multi_obj = MultiObjBeamForming.from_values(values[1:], fw.line_no)
    return _set_slot(fw, spec, values[0], "multi_obj", lambda s: replace(s, multi_obj=multi_obj))


def calib_dc_range_sig(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    cal = CalibDcRangeSig.from_values(values[1:], fw.line_no)
    neg, pos = (cal.negative_bin + 0x8000) % 0x10000 - 0x8000, (cal.positive_bin + 0x8000) % 0x10000 - 0x8000
    num_avg = cal.num_avg & 0xFFFF
    if neg > 0:
        fw.note(spec.name, f"negativeBinIdx {neg} must be <= 0")
        return error("Error: Invalid negative bin index")
    if pos < 0:
        fw.note(spec.name, f"positiveBinIdx {pos} must be >= 0")
        return error("Error: Invalid positive bin index")
    if pos - neg + 1 > 32:
        fw.note(spec.name, f"bins {neg}..{pos} span {pos - neg + 1}; the DC signature holds at most 32")
        return error("Error: Number of bins exceeds the limit")
    if num_avg == 0 or num_avg & (num_avg - 1):
        fw.note(spec.name, f"numAvgFrames {num_avg} must be a power of two")
        return error("Error: Number of averaged chirps is not power of two")
    return _set_slot(fw, spec, values[0], "calib_dc", lambda s: replace(s, calib_dc=cal))


def clutter_removal(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    clutter = ClutterRemoval.from_values(values[1:], fw.line_no)
    return _set_slot(fw, spec, values[0], "clutter", lambda s: replace(s, clutter=clutter))


def adcbuf_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    buf = AdcBufCfg.from_values(values[1:], fw.line_no)
    if buf.chirp_threshold != 1:
        fw.note(spec.name, f"ChirpThreshold {buf.chirp_threshold} must be 1: the HWA range stage takes one chirp "
                           f"at a time")
        return error("Error: chirpThreshold must be 1, multi-chirp is not allowed")
    return _set_slot(fw, spec, values[0], "adcbuf", lambda s: replace(s, adcbuf=buf))


def aoa_fov_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    aoa_fov = AoaFov.from_values(values[1:], fw.line_no)
    return _set_slot(fw, spec, values[0], "aoa_fov", lambda s: replace(s, aoa_fov=aoa_fov))


def cfar_fov_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    direction = values[1]
    if direction not in (0, 1):
        fw.note(spec.name, f"procDirection {direction} must be 0 (range, m) or 1 (Doppler, m/s); the firmware "
                           f"takes it as Doppler")
    window = FovWindow.from_values(values[2:], fw.line_no)
    if direction == 0:
        return _set_slot(fw, spec, values[0], "fov_range", lambda s: replace(s, fov_range=window))
    return _set_slot(fw, spec, values[0], "fov_doppler", lambda s: replace(s, fov_doppler=window))


def extended_max_velocity(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    ext_max_vel = ExtendedMaxVelocity.from_values(values[1:], fw.line_no)
    return _set_slot(fw, spec, values[0], "ext_max_vel", lambda s: replace(s, ext_max_vel=ext_max_vel))


def bpm_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    bpm = BpmCfg.from_values(values[1:], fw.line_no)
    return _set_slot(fw, spec, values[0], "bpm", lambda s: replace(s, bpm=bpm))


def lvds_stream_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    lvds = LvdsStreamCfg.from_values(values[1:], fw.line_no)
    if lvds.enable_sw and lvds.data_fmt != 0 and not lvds.enable_header:
        fw.note(spec.name, "software and hardware LVDS streaming together need the HSI header (enableHeader 1)")
        return error("Error: header must be enabled when both h/w and s/w streaming are enabled")
    return _set_slot(fw, spec, values[0], "lvds", lambda s: replace(s, lvds=lvds))
