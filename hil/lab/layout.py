"""Which TCP port of a bench host serves which device of its rig: one block of ports from a base.

Slot k's CLI is `base + 2k`, its data port `base + 2k + 1`; after the slots come the sequencer (`hidtcp`), the port
list (`portlist`) and, on an emulated rig only, the emulation's control. `hil lab serve` listens on these and
`hil lab export` writes them into the exporter configuration, so both read them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_BASE_PORT = 20500


@dataclass(frozen=True)
class Layout:
    base: int
    slots: int

    def __post_init__(self) -> None:
        if not 1024 <= self.base <= 65535 - self.size:
            raise ValueError(f"base port {self.base}: must be in 1024..{65535 - self.size}")

    @property
    def size(self) -> int:
        return 2 * self.slots + 3

    def cli(self, slot: int) -> int:
        return self.base + 2 * slot

    def data(self, slot: int) -> int:
        return self.base + 2 * slot + 1

    @property
    def sequencer(self) -> int:
        return self.base + 2 * self.slots

    @property
    def portlist(self) -> int:
        return self.base + 2 * self.slots + 1

    @property
    def emulation(self) -> int:
        return self.base + 2 * self.slots + 2
