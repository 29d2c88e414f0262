"""The RF front end as the mmWave extension of the CLI stores it (`utils/cli/src/cli_mmwave.c`): the data output
mode, channels, ADC, low power, profiles, chirps, the frame (legacy, advanced with its subframes, or continuous),
BPM chirp ranges, and `flushCfg`, which empties that store.

Each handler checks only what the extension checks as the line arrives (the DFE mode the command needs, at most
four profiles, a chirp's profile sent before it); everything else waits for `sensorStart` (`rules.py`).
"""

from __future__ import annotations

from hil.radar.firmware_state import DONE, FirmwareState, MmwaveStore, Reply, SensorState, error
from hil.radar.grammar import CommandSpec
from hil.radar.records import (
    SUBFRAME_SLOTS,
    AdcCfg,
    AdvFrameCfg,
    BpmCfgAdvanced,
    ChannelCfg,
    Chirp,
    ContModeCfg,
    FrameCfg,
    LowPower,
    Number,
    Profile,
    SubFrameCfg,
)

MAX_PROFILES = 4                     # MMWAVE_MAX_PROFILE
MMWAVE_ENOTFOUND = -3124             # MMWAVE_ERRNO_BASE (-3100) - 24


def encode_mmwave_error(code: int, subsystem: int = 0, level: int = 2) -> int:
    """MMWave_encodeError: ((code & 0xFFFF) << 16) | (subsystem << 2) | level, as a signed 32-bit value."""
    value = ((code & 0xFFFF) << 16) | ((subsystem & 0x3FFF) << 2) | (level & 0x3)
    return value - (1 << 32) if value >= 1 << 31 else value


def flush_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.sensor is SensorState.STARTED:
        fw.note(spec.name, "flushCfg while the sensor runs clears the stored configuration, not the running one",
                "warning")
    fw.mmwave = MmwaveStore()
    return DONE


def dfe_data_output_mode(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    mode = int(values[0])
    if mode not in (1, 2, 3):
        fw.note(spec.name, f"modeType {mode} must be 1 (frame), 2 (continuous) or 3 (advanced frame)")
        return error("Error: Invalid mode.")
    fw.mmwave.dfe_mode = mode
    return DONE


def channel_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    fw.mmwave.channel = ChannelCfg.from_values(values, fw.line_no)
    return DONE


def adc_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    fw.mmwave.adc = AdcCfg.from_values(values, fw.line_no)
    return DONE


def low_power(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    fw.mmwave.low_power = LowPower.from_values(values, fw.line_no)
    return DONE


def _mode_error(fw: FirmwareState, spec: CommandSpec, message: str) -> Reply:
    """The refusal of a command the current dfeDataOutputMode does not take."""
    mode = "never set (or cleared by flushCfg)" if fw.mmwave.dfe_mode is None else str(fw.mmwave.dfe_mode)
    fw.note(spec.name, f"not valid in dfeDataOutputMode {mode}")
    return error(message)


def profile_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    store = fw.mmwave
    if store.dfe_mode not in (1, 3):
        return _mode_error(
            fw, spec, "Error: Configuration is valid only if the DFE Output Mode is Frame or Advanced Frame")
    if len(store.profiles) >= MAX_PROFILES:
        fw.note(spec.name, f"a fifth profile: the firmware keeps at most {MAX_PROFILES} (send flushCfg first)")
        return error()
    profile = Profile.from_values(values, fw.line_no)
    if any(p.profile_id == profile.profile_id for p in store.profiles):
        fw.note(spec.name, f"profile {profile.profile_id} is defined again; chirps and the RF use this latest "
                           f"definition", "warning")
    store.profiles.append(profile)
    return DONE


def chirp_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.mmwave.dfe_mode not in (1, 3):
        return _mode_error(fw, spec, "Error: Configuration is valid only if the DFE Output Mode is Chirp")
    chirp = Chirp.from_values(values, fw.line_no)
    if not any(p.profile_id == chirp.profile_id for p in fw.mmwave.profiles):
        code = encode_mmwave_error(MMWAVE_ENOTFOUND)
        fw.note(spec.name, f"profileId {chirp.profile_id} names no profileCfg sent before it; the mmWave module "
                           f"answers MMWAVE_ENOTFOUND ('Error {code}')")
        return error(code=code)
    fw.mmwave.chirps.append(chirp)
    return DONE


def frame_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.mmwave.dfe_mode != 1:
        return _mode_error(fw, spec, "Error: Configuration is valid only if the DFE Output Mode is Chirp")
    fw.mmwave.frame = FrameCfg.from_values(values, fw.line_no)
    return DONE


def adv_frame_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.mmwave.dfe_mode != 3:
        return _mode_error(fw, spec, "Error: Configuration is valid only if the DFE Output Mode is Advanced Frame")
    fw.mmwave.adv_frame = AdvFrameCfg.from_values(values, fw.line_no)
    return DONE


def sub_frame_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    store = fw.mmwave
    if store.dfe_mode != 3:
        return _mode_error(fw, spec, "Error: Configuration is valid only if the DFE Output Mode is Advanced Frame")
    number = int(values[0]) & 0xFF                                 # (uint8_t) atoi
    count = store.adv_frame.num_subframes if store.adv_frame else 0
    if number > count:
        fw.note(spec.name, f"subFrameNum {number} is beyond advFrameCfg's numOfSubFrames {count}")
        return error("Error: Invalid subframe number.")
    if number >= SUBFRAME_SLOTS:
        fw.note(spec.name, f"subFrameNum {number}: the firmware checks it only against numOfSubFrames and writes "
                           f"past its four-entry table")
        return DONE
    if number == count:
        fw.note(spec.name, f"subframe {number} is stored but never run: advFrameCfg has {count} subframes",
                "warning")
    store.subframe_cfgs[number] = SubFrameCfg.from_values([number, *values[1:]], fw.line_no)
    return DONE


def cont_mode_cfg(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.mmwave.dfe_mode != 2:
        return _mode_error(fw, spec, "Error: Configuration is valid only if the DFE Output Mode is Continuous")
    fw.mmwave.cont_mode = ContModeCfg.from_values(values, fw.line_no)
    return DONE


def bpm_cfg_advanced(fw: FirmwareState, spec: CommandSpec, values: list[Number]) -> Reply:
    if fw.mmwave.dfe_mode not in (1, 3):
        return _mode_error(
            fw, spec, "Error: BPM Configuration is valid only if the DFE Output Mode is frame or advanced frame")
    fw.mmwave.bpm_advanced.append(BpmCfgAdvanced.from_values(values, fw.line_no))
    return DONE
