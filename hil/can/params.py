"""Timing, identifiers and the COB-ID rules of the safety channel, with the defaults and why they are what they are.

The defaults answer to the reaction-time budget (the stop path's p99 <= 10 ms from the intrusion frame to the stop
at the robot; a radar frame every 66.7 ms):

- A STOP is sent **at once** on the change, not at the next cycle, so the stop path is host + two frames on the wire
  (2 x ~0.25 ms at 500 kbit/s) + the module's output response time (5 ms, a semiconductor output); the refresh time
  does not enter it.
- The refresh time and the SCT bound the reaction to a *silent* failure (dead host, cut cable, bus-off): the module
  takes its safe state at most SCT after the last valid SRDO. SCT 50 ms is less than one radar frame period, so a
  dead channel costs the cell less than one frame of reaction time; a refresh of 20 ms leaves two lost cycles (and
  10 ms of host jitter) inside the SCT before the module trips (refresh < SCT, as the reference advises).
- SRVT 20 ms: the host writes the two frames of a pair back to back (~0.5 ms on the wire), but python-can's slcan
  backend writes them in two calls, and a Python host hands the GIL around between them (5 ms switch interval); at
  10 ms a host under load split pairs past the SRVT (bench/bench_can.py counts such trips). 20 ms is the vendor's
  figure, equal to the refresh and below the SCT as the reference asks.
- Bus load at the defaults: two pairs every 20 ms (host and module SRDO) plus a heartbeat every 100 ms is about
  210 frames/s, ~5 % of a 500 kbit/s bus (bench/bench_can.py prints the measured figure).

⚠ Refresh 20 ms / SRVT / SCT 50 ms follow one vendor's recommendation, not the standard's text; the module's
response time is a datasheet figure on the bench. All of them are configurable in the rig's `[can]` section.
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.errors import ConfigurationError

SRDO_COB_MIN = 0x101
SRDO_COB_MAX = 0x180
GFC_COB_ID = 0x001
BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)


def srdo_cob_ids(number: int) -> tuple[int, int]:
    """The default COB-ID pair of SRDO `number` (1..64): 0x101 + 2(n-1) and 0x102 + 2(n-1)."""
    if not 1 <= number <= 64:
        raise ValueError(f"SRDO number must be 1..64, got {number}")
    return SRDO_COB_MIN + 2 * (number - 1), SRDO_COB_MIN + 1 + 2 * (number - 1)


def check_cob_pair(cob1: int, cob2: int, what: str) -> None:
    """The reference's COB-ID rules: both in 0x101-0x180, the first odd, the second the even one right after it."""
    if not (SRDO_COB_MIN <= cob1 <= SRDO_COB_MAX and SRDO_COB_MIN <= cob2 <= SRDO_COB_MAX):
        raise ConfigurationError(f"{what}: SRDO COB-IDs must be in 0x101-0x180, got 0x{cob1:03X}/0x{cob2:03X}")
    if cob1 % 2 != 1 or cob2 != cob1 + 1:
        raise ConfigurationError(f"{what}: an SRDO's COB-IDs are an odd id and the even one after it, "
                                 f"got 0x{cob1:03X}/0x{cob2:03X}")


@dataclass(frozen=True)
class ChannelParams:
    """What the host and the module must agree on; the module's object dictionary holds the same values."""

    module_node_id: int = 0x10          # the safety I/O module's CANopen node id
    host_address: int = 0x01            # the host's safety address, carried in every demand (masquerade check)
    demand_cob_ids: tuple[int, int] = srdo_cob_ids(1)    # host -> module: 0x101 / 0x102
    status_cob_ids: tuple[int, int] = srdo_cob_ids(2)    # module -> host: 0x103 / 0x104
    refresh_ms: int = 20                # the host's SRDO refresh time
    sct_ms: int = 50                    # the module's safeguard cycle time for the demand SRDO
    srvt_ms: int = 20                   # most time between the two frames of one SRDO
    status_refresh_ms: int = 20         # the module's own SRDO refresh time
    status_sct_ms: int = 50             # how long the host waits for the module's SRDO before it calls it lost
    heartbeat_ms: int = 100             # the module's producer heartbeat (0x1017)
    response_ms: float = 5.0            # the module's output response time: telegram (or timeout) to outputs off
    bitrate: int = 500_000

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        if not 1 <= self.module_node_id <= 127:
            raise ConfigurationError(f"module node id must be 1..127, got {self.module_node_id}")
        if not 0 <= self.host_address <= 255:
            raise ConfigurationError(f"host safety address must be 0..255, got {self.host_address}")
        check_cob_pair(*self.demand_cob_ids, "demand SRDO")
        check_cob_pair(*self.status_cob_ids, "status SRDO")
        if set(self.demand_cob_ids) & set(self.status_cob_ids):
            raise ConfigurationError("the demand and status SRDOs must use distinct COB-ID pairs")
        for name in ("refresh_ms", "sct_ms", "status_refresh_ms", "status_sct_ms"):
            value = getattr(self, name)
            if not 1 <= value <= 65535:
                raise ConfigurationError(f"{name} must be 1..65535 ms, got {value}")
        if not 1 <= self.srvt_ms <= 255:
            raise ConfigurationError(f"srvt_ms must be 1..255 ms (an u8 in 0x13xx sub 3), got {self.srvt_ms}")
        if not self.refresh_ms < self.sct_ms:
            raise ConfigurationError(f"refresh_ms ({self.refresh_ms}) must be less than sct_ms ({self.sct_ms}): "
                                     "otherwise a healthy stream trips the module")
        if not self.srvt_ms < self.sct_ms:
            raise ConfigurationError(f"srvt_ms ({self.srvt_ms}) must be less than sct_ms ({self.sct_ms})")
        if not self.status_refresh_ms < self.status_sct_ms:
            raise ConfigurationError(f"status_refresh_ms ({self.status_refresh_ms}) must be less than "
                                     f"status_sct_ms ({self.status_sct_ms})")
        if not 0 <= self.heartbeat_ms <= 65535:
            raise ConfigurationError(f"heartbeat_ms must be 0..65535, got {self.heartbeat_ms}")
        if not 0.0 <= self.response_ms <= 1000.0:
            raise ConfigurationError(f"response_ms must be 0..1000 ms, got {self.response_ms}")
        if self.bitrate not in BITRATES:
            raise ConfigurationError(f"bitrate must be one of {BITRATES}, got {self.bitrate}")

    @property
    def stop_deadline_s(self) -> float:
        """The longest a silent failure may take to bring the module's outputs low: SCT plus the response time."""
        return (self.sct_ms + self.response_ms) / 1000.0
