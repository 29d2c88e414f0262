"""What one emulated UR controller is started with: its address and ports, series, log and initial state.

Plain data, read by the controller that is built from it and by `process.py`, which passes it to an emulator process
as command-line options.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.logfiles import UNLIMITED, LogLimits
from hil.robot.emulator.arm import HOME_Q, UNLOCK_AFTER_S
from hil.robot.emulator.safety_io import SafetyInputConfig


@dataclass(frozen=True)
class EmulatorConfig:
    host: str = "127.0.0.1"
    series: str = "e"
    rtde_port: int = 30004
    dashboard_port: int = 29999
    script_port: int = 30003
    secondary_port: int = 30002
    log_path: str | None = None
    log_limits: LogLimits = UNLIMITED     # when the log rotates (the rig's [logging])
    log_decimation: int = 1                 # a `state` line every N controller periods
    remote_control: bool = True
    serial_number: str = "20195500001"
    q: tuple[float, ...] = HOME_Q
    unlock_after_s: float = UNLOCK_AFTER_S  # UR's rule is 5 s; shorter only to keep tests of other things quick
    safety_inputs: SafetyInputConfig = SafetyInputConfig()   # Safeguard Stop / Reset / Reduced Mode inputs
