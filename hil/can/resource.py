"""The rig description's `[can]` section: which python-can bus carries the safety channel, and what is at its end.

```toml
[can]
interface = "slcan"            # python-can's interface name: socketcan, slcan, pcan, kvaser, gs_usb, virtual, ...
channel = "/dev/serial/by-id/usb-CANable_..."   # can0 for socketcan; "emulated" on an emulated rig
bitrate = 500000
node_id = 16                   # the safety I/O module
vendor_id = 0x00000E55         # expected identity (0x1018); revision and serial are optional
product_code = 0x00005102
# signatures = [0xC682, 0x15AC]   # 0x13FF sub 1/2 the module must hold (default: computed from the timing below)
# refresh_ms = 20  sct_ms = 50  srvt_ms = 10  response_ms = 5.0  heartbeat_ms = 100
# sleep_after_open_s = 2.0     # slcan: python-can's wait after opening the port
```
Only `interface` and `channel` are required. The values are checked here (`InputError` naming the file and key)
and by `ChannelParams` (the timing rules).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.can.params import BITRATES, ChannelParams
from hil.errors import ConfigurationError
from hil.tomlfile import TomlTable

INTERFACES = ("socketcan", "slcan", "pcan", "kvaser", "gs_usb", "ixxat", "vector", "seeedstudio", "serial",
              "virtual", "udp_multicast", "canalystii", "systec", "usb2can", "nican", "cantact", "neovi")
EMULATED_CHANNEL = "emulated"
DEFAULT_VENDOR_ID = 0x00000E55
DEFAULT_PRODUCT_CODE = 0x00005102


@dataclass(frozen=True)
class CanResource:
    interface: str
    channel: str
    params: ChannelParams = field(default_factory=ChannelParams)
    vendor_id: int = DEFAULT_VENDOR_ID
    product_code: int = DEFAULT_PRODUCT_CODE
    revision: int | None = None
    serial: int | None = None
    signatures: tuple[int, int] | None = None
    sleep_after_open_s: float = 2.0

    @property
    def emulated(self) -> bool:
        return self.channel == EMULATED_CHANNEL

    def describe(self) -> str:
        return f"CAN {self.interface}:{self.channel}"


def parse_can(t: TomlTable, emulated_rig: bool) -> CanResource:
    interface = t.get("interface", str, check=lambda v: v in INTERFACES, rule=f"one of {', '.join(INTERFACES)}")
    channel = t.get("channel", str, check=lambda v: bool(v) and "\x00" not in v, rule="a channel or port path")
    if emulated_rig and not (channel == EMULATED_CHANNEL or interface == "virtual"):
        raise t.error("channel", f'must be "{EMULATED_CHANNEL}" on an emulated rig (the suite never opens a real '
                                 f"adapter there), got {channel!r}")
    d = ChannelParams()
    u32 = (lambda v: 0 <= v <= 0xFFFFFFFF, "an u32")
    ms = (lambda v: 1 <= v <= 65535, "1..65535 ms")
    bitrate = t.get("bitrate", int, d.bitrate, check=lambda v: v in BITRATES, rule=f"one of {BITRATES}")
    node_id = t.get("node_id", int, d.module_node_id, check=lambda v: 1 <= v <= 127, rule="1..127")
    host_address = t.get("host_address", int, d.host_address, check=lambda v: 0 <= v <= 255, rule="0..255")
    refresh_ms = t.get("refresh_ms", int, d.refresh_ms, *ms)
    sct_ms = t.get("sct_ms", int, d.sct_ms, *ms)
    srvt_ms = t.get("srvt_ms", int, d.srvt_ms, check=lambda v: 1 <= v <= 255, rule="1..255 ms")
    status_refresh_ms = t.get("status_refresh_ms", int, d.status_refresh_ms, *ms)
    status_sct_ms = t.get("status_sct_ms", int, d.status_sct_ms, *ms)
    heartbeat_ms = t.get("heartbeat_ms", int, d.heartbeat_ms, check=lambda v: 0 <= v <= 65535, rule="0..65535")
    response_ms = t.get("response_ms", float, d.response_ms, check=lambda v: 0 <= v <= 1000, rule="0..1000 ms")
    vendor = t.get("vendor_id", int, DEFAULT_VENDOR_ID, *u32)
    product = t.get("product_code", int, DEFAULT_PRODUCT_CODE, *u32)
    revision = t.get("revision", int, None, *u32)
    serial = t.get("serial", int, None, *u32)
    signatures = t.get("signatures", list, None, check=lambda v: len(v) == 2 and all(
        isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 0xFFFF for x in v), rule="two u16 values")
    sleep = t.get("sleep_after_open_s", float, 0.0 if emulated_rig else 2.0, check=lambda v: 0 <= v <= 10,
                  rule="0..10 s")
    try:
        params = ChannelParams(
            module_node_id=node_id, host_address=host_address, refresh_ms=refresh_ms, sct_ms=sct_ms,
            srvt_ms=srvt_ms, status_refresh_ms=status_refresh_ms, status_sct_ms=status_sct_ms,
            heartbeat_ms=heartbeat_ms, response_ms=response_ms, bitrate=bitrate,
        )
    except ConfigurationError as err:
        raise t.error("timing", str(err)) from None
    t.finish()
    return CanResource(interface, channel, params, vendor, product, revision, serial,
                       tuple(signatures) if signatures else None, sleep)
