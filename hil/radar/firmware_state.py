"""The firmware model's plain data: what the firmware prints for one CLI line (`Reply`) and what it keeps between
lines (`FirmwareState`).

The state is what the out-of-box demo keeps in RAM: the mmWave extension's store (`MmwaveStore`, cleared by
`flushCfg`), the demo's settings per subframe and common to all with their "pending" flags (`DemoStore`), the
sensor state, the data-port baud, the configuration in force while the sensor runs, and the findings so far. The
command handlers (`firmware_sensor`, `firmware_frontend`, `firmware_chain`, `firmware_monitoring`) read and write
it; `firmware.FirmwareModel` owns one and dispatches each line to them. This module holds values and never judges
them.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from hil.radar.config import DemoSubframe, RadarConfig
from hil.radar.grammar import CommandSpec, Firmware
from hil.radar.records import (
    SUBFRAME_SLOTS,
    AdcCfg,
    AdvFrameCfg,
    AnalogMonitor,
    BpmCfgAdvanced,
    CalibData,
    ChannelCfg,
    Chirp,
    CompRangeBias,
    ContModeCfg,
    CqRxSatMonitor,
    CqSigImgMonitor,
    FrameCfg,
    LowPower,
    MeasureRangeBias,
    Number,
    Profile,
    SubFrameCfg,
)
from hil.radar.rules import Finding

Severity = Literal["error", "warning"]


class SensorState(enum.IntEnum):
    """What `queryDemoStatus` prints as "Sensor State: N"."""

    INIT = 0
    OPENED = 1
    STARTED = 2
    STOPPED = 3


@dataclass(frozen=True)
class Reply:
    """What the firmware prints after echoing one command line, in order, without line ends."""

    lines: tuple[str, ...]
    ok: bool                          # the handler returned 0 (Done / Ignored + Done / Skipped / a blank line)
    error_code: int | None = None     # the N of "Error N"
    halted: bool = False              # the firmware stopped; an EXCEPTION halt ends in "Exception: <file>, line N."
    data_baud: int | None = None      # configDataPort changed the data port to this baud
    ack_ping: bool = False            # configDataPort asked for 16 x 0xFF on the data port


DONE = Reply(("Done",), ok=True)
SKIPPED = Reply(("Skipped",), ok=True)
BLANK = Reply((), ok=True)
HALTED = Reply((), ok=False, halted=True)


def error(*messages: str, code: int = -1) -> Reply:
    """The handler's messages, then "Error <code>"."""
    return Reply((*messages, f"Error {code}"), ok=False, error_code=code)


def ignored(message: str) -> Reply:
    """A refusal the firmware counts as success: "Ignored: ..." then "Done"."""
    return Reply((f"Ignored: {message}", "Done"), ok=True)


USAGE = error("Error: Invalid usage of the CLI command")


@dataclass
class MmwaveStore:
    """What the mmWave extension of the CLI stores as the lines arrive; `flushCfg` replaces it with an empty one."""

    dfe_mode: int | None = None                  # dfeDataOutputMode: 1 frame, 2 continuous, 3 advanced frame
    channel: ChannelCfg | None = None
    adc: AdcCfg | None = None
    low_power: LowPower | None = None
    profiles: list[Profile] = field(default_factory=list)          # in arrival order, redefinitions included
    chirps: list[Chirp] = field(default_factory=list)
    frame: FrameCfg | None = None
    adv_frame: AdvFrameCfg | None = None
    subframe_cfgs: list[SubFrameCfg | None] = field(default_factory=lambda: [None] * SUBFRAME_SLOTS)
    cont_mode: ContModeCfg | None = None
    bpm_advanced: list[BpmCfgAdvanced] = field(default_factory=list)


@dataclass
class DemoStore:
    """The demo's own settings (MmwDemo_CfgUpdate): per subframe and common, each pending until a start takes it.

    `pending` names `DemoSubframe` fields; `common_pending` names the common fields below. `flushCfg` does not
    touch it: the mmWave extension's flush clears only its own store.
    """

    slots: list[DemoSubframe] = field(default_factory=lambda: [DemoSubframe()] * SUBFRAME_SLOTS)
    pending: list[set[str]] = field(default_factory=lambda: [set() for _ in range(SUBFRAME_SLOTS)])
    comp_range_bias: CompRangeBias | None = None
    measure_range_bias: MeasureRangeBias | None = None
    analog_monitor: AnalogMonitor | None = None
    common_pending: set[str] = field(default_factory=set)
    cq_rx_sat: dict[int, CqRxSatMonitor] = field(default_factory=dict)     # by profile; never pending
    cq_sig_img: dict[int, CqSigImgMonitor] = field(default_factory=dict)
    calib_data: CalibData | None = None


#: channelCfg, adcCfg and lowPower as the first start opened the RF with them (later starts must not change them).
OpenedCfg = tuple[ChannelCfg | None, AdcCfg | None, LowPower | None]


@dataclass
class FirmwareState:
    """Everything the firmware keeps between CLI lines, plus the findings the model has noted about them."""

    firmware: Firmware
    data_baud: int
    die: tuple[int, int, int, int]               # lot, wafer, die X, die Y: what `version` prints
    sensor: SensorState = SensorState.INIT
    halted: bool = False                         # the firmware stopped answering until reset
    findings: list[Finding] = field(default_factory=list)
    line_no: int | None = None                   # the line being executed: what findings cite
    argc: int = 0                                # its argument count ("sensorStart" and "sensorStart 0" differ)
    mmwave: MmwaveStore = field(default_factory=MmwaveStore)
    demo: DemoStore = field(default_factory=DemoStore)
    opened: OpenedCfg | None = None              # set when the first start gets past MMWave_open
    running: RadarConfig | None = None           # the configuration in force; None unless STARTED
    last_run: RadarConfig | None = None          # the one the last stop ended: what "sensorStart 0" runs again
    attempted: RadarConfig | None = None         # the configuration the last sensorStart assembled

    def note(self, command: str | None, message: str, severity: Severity = "error") -> None:
        """Keep a finding about the line being executed."""
        self.findings.append(Finding(self.line_no, command, message, severity))


#: A command's handler: the state, the command, its argument values as the firmware converted them (one per
#: argument given, at most one per declared argument; a subFrameIdx already checked and narrowed to int8).
Handler = Callable[[FirmwareState, CommandSpec, list[Number]], Reply]
