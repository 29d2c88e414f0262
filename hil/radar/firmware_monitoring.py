"""Calibration and monitoring, common to all subframes (`demo/xwr64xx/mmw/mmw_cli.c`): the range-bias and RX
channel phase compensation and its measurement, the RF monitors (`CQRxSatMonitor`, `CQSigImgMonitor`,
`analogMonitor`) and where RF calibration data is saved to or restored from flash (`calibData`).

The two range-bias commands are dynamic: while the sensor runs they change the running configuration at once.
The others are refused while it runs (`spec.not_after_start`, checked by `FirmwareModel.execute`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from hil.radar.config import RadarConfig
from hil.radar.firmware_frontend import MAX_PROFILES
from hil.radar.firmware_state import DONE, FirmwareState, Reply, SensorState, error
from hil.radar.grammar import CommandSpec
from hil.radar.records import (
    AnalogMonitor,
    CalibData,
    CompRangeBias,
    CqRxSatMonitor,
    CqSigImgMonitor,
    MeasureRangeBias,
    Number,
)


def _apply_dynamic(fw: FirmwareState, name: str, update: Callable[[RadarConfig], RadarConfig]) -> Reply:
    """A dynamic common setting, already stored: `update` the running configuration, or mark `name` pending."""
    if fw.sensor is SensorState.STARTED:
        if fw.running is not None:
            fw.running = update(fw.running)
    else:
        fw.demo.common_pending.add(name)
    return DONE


def comp_range_bias_and_rx_chan_phase(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    bias = CompRangeBias.from_values(values, fw.line_no)
    fw.demo.comp_range_bias = bias
    return _apply_dynamic(fw, "comp_range_bias", lambda c: replace(c, comp_range_bias=bias))


def measure_range_bias_and_rx_chan_phase(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    measure = MeasureRangeBias.from_values(values, fw.line_no)
    fw.demo.measure_range_bias = measure
    return _apply_dynamic(fw, "measure_range_bias", lambda c: replace(c, measure_range_bias=measure))


def cq_rx_sat_monitor(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    monitor = CqRxSatMonitor.from_values(values, fw.line_no)
    if not 0 <= monitor.profile & 0xFF < MAX_PROFILES:
        fw.note(spec.name, f"profile {monitor.profile} must be 0..3")
        return error()
    fw.demo.cq_rx_sat[monitor.profile] = monitor
    return DONE


def cq_sig_img_monitor(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    monitor = CqSigImgMonitor.from_values(values, fw.line_no)
    if not 0 <= monitor.profile & 0xFF < MAX_PROFILES:
        fw.note(spec.name, f"profile {monitor.profile} must be 0..3")
        return error()
    fw.demo.cq_sig_img[monitor.profile] = monitor
    return DONE


def analog_monitor(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    fw.demo.analog_monitor = AnalogMonitor.from_values(values, fw.line_no)
    fw.demo.common_pending.add("analog_monitor")
    return DONE


def calib_data(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if values[0] == 1 and values[1] == 1:
        fw.note(spec.name, "save and restore cannot both be enabled")
        return error("Error: Save and Restore can be enabled only one at a time")
    calib = CalibData.from_values(values, fw.line_no)
    fw.demo.calib_data = calib
    if calib.restore_enable:
        fw.note(spec.name, f"restores RF calibration from flash offset 0x{calib.flash_offset:x}: a module without "
                           f"saved data there fails its start", "warning")
    return DONE
