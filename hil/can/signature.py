"""The safety configuration signature (0x13FF) of one SRDO: a CRC-16-CCITT over its communication and mapping
parameters, and the mapping entries of the channel's two SRDOs.

Bytes covered, in order (little-endian, as CANopen stores them): 0x13xx sub 1 direction (u8), sub 2 refresh
time / SCT (u16), sub 3 SRVT (u8), sub 4 transmission type (u8), sub 5 COB-ID 1 (u32), sub 6 COB-ID 2 (u32); then
0x13xx+0x80 sub 0 the number of mapping entries (u8) and every entry (u32). CRC: polynomial 0x1021, initial value
0x0000, no reflection, no final XOR. ⚠ That is this suite's reading of the reference; a real module's configuration
tool computes its own, which is why the rig names the signature it expects rather than the suite recomputing it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from hil.can.params import ChannelParams
from hil.can.srdo import DEMAND_LENGTH, STATUS_LENGTH

DIRECTION_TX = 1
DIRECTION_RX = 2
TRANSMISSION_TYPE = 254
DEMAND_OBJECT = (0x2100, 0x2101)      # (normal, inverted) records the demand SRDO maps
STATUS_OBJECT = (0x2110, 0x2111)


def crc16_ccitt(data: bytes, crc: int = 0x0000) -> int:
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


@dataclass(frozen=True)
class SrdoConfig:
    """One SRDO's communication (0x1301+) and mapping (0x1381+) parameters."""

    direction: int
    time_ms: int          # refresh time (tx) or SCT (rx)
    srvt_ms: int
    transmission_type: int
    cob_ids: tuple[int, int]
    mapping: tuple[int, ...]

    def signature(self) -> int:
        data = struct.pack("<BHBBII", self.direction, self.time_ms, self.srvt_ms, self.transmission_type,
                           *self.cob_ids)
        data += struct.pack("<B", len(self.mapping)) + b"".join(struct.pack("<I", m) for m in self.mapping)
        return crc16_ccitt(data)


def mapping(objects: tuple[int, int], length: int) -> tuple[int, ...]:
    """Mapping entries in pairs (plain, inverted): index << 16 | sub << 8 | 8 bits, for subs 1..length."""
    entries = []
    for sub in range(1, length + 1):
        entries += [objects[0] << 16 | sub << 8 | 8, objects[1] << 16 | sub << 8 | 8]
    return tuple(entries)


def module_srdos(params: ChannelParams) -> tuple[SrdoConfig, SrdoConfig]:
    """The module's SRDO 1 (it consumes the demand) and SRDO 2 (it produces its status) for `params`."""
    demand = SrdoConfig(DIRECTION_RX, params.sct_ms, params.srvt_ms, TRANSMISSION_TYPE, params.demand_cob_ids,
                        mapping(DEMAND_OBJECT, DEMAND_LENGTH))
    status = SrdoConfig(DIRECTION_TX, params.status_refresh_ms, params.srvt_ms, TRANSMISSION_TYPE,
                        params.status_cob_ids, mapping(STATUS_OBJECT, STATUS_LENGTH))
    return demand, status


def expected_signatures(params: ChannelParams) -> tuple[int, int]:
    demand, status = module_srdos(params)
    return demand.signature(), status.signature()
