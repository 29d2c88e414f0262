"""Faults an emulated module can be told to show, by name, with documented parameters.

| fault             | parameters                                   | what the host sees                                    |
| ----------------- | -------------------------------------------- | ----------------------------------------------------- |
| `stall`           | `seconds` (float > 0)                        | both ports go silent; frames due meanwhile are lost  |
|                   |                                              | (frame numbers skip), CLI replies wait               |
| `drop_bytes`      | `count` (int) or `rate` (0..1)               | the next `count` data bytes are lost, or each byte   |
|                   |                                              | with probability `rate` until `rate=0`               |
| `garbage`         | `bytes` (int > 0)                            | a burst of random bytes on the data port before the  |
|                   |                                              | next frame                                           |
| `truncate`        | `frames` (int, 1), `keep_fraction` (0.5)     | the next frames stop short after that fraction       |
| `disconnect`      | -                                            | both ptys close (a USB unplug); power-cycle to return|
| `halt`            | `file` ("mss_main.c"), `line` (int)          | `Exception: <file>, line N.` on the CLI, then        |
|                   |                                              | silence on both ports until power-cycled             |
| `slow_cli`        | `seconds` (float >= 0)                       | every CLI reply waits that long (0 clears it)        |
| `dead`            | `power_ons` (int, 1; null: until cleared)    | the next power-on(s) enumerate but never print a     |
|                   |                                              | banner or answer                                     |
| `hang_after_boot` | `power_ons` (int, 1; null: until cleared)    | the next power-on(s) print the banner, then never    |
|                   |                                              | answer                                               |

`clear()` lifts every lasting fault above. `FaultState` holds what was injected and is consulted by the ports, one
method per fault; `disconnect` and `halt` act on the module at once and are `RadarEmulator`'s. Both go in the
module's registry (`hil.faults`): unknown names and bad parameters raise `InputError`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hil.errors import InputError
from hil.radar.frames import MAGIC

FAULTS = ("stall", "drop_bytes", "garbage", "truncate", "disconnect", "halt", "slow_cli", "dead", "hang_after_boot")


def _checked(key: str, value: object, lo: float, hi: float = math.inf, *, integer: bool = False) -> float:
    """A fault parameter checked to be a number (an integer if `integer`) in lo..hi."""
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int))
            or not lo <= value <= hi):
        kind = "an integer" if integer else "a number"
        raise InputError(f"fault parameter {key}={value!r} must be {kind} in {lo:g}..{hi:g}")
    return float(value)


def _count(power_ons: int | None) -> int | None:
    """How many power-ons a boot fault lasts: a positive count, or None for every one until cleared."""
    return None if power_ons is None else int(_checked("power_ons", power_ons, 1, 1 << 20, integer=True))


@dataclass
class FaultState:
    """The faults injected into one module; the CLI and data ports consult it. Thread-safe."""

    stall_until: float = 0.0           # monotonic: nothing leaves either port before this
    drop_count: int = 0                # data bytes still to be lost
    drop_rate: float = 0.0             # probability that each data byte is lost
    garbage_bytes: int = 0             # size of the burst to send before the next frame
    truncate_frames: int = 0           # frames still to be cut short
    keep_fraction: float = 0.5         # how much of a truncated frame is sent
    slow_cli_s: float = 0.0            # delay before every CLI reply
    dead_power_ons: int | None = 0     # power-ons still to stay silent (None: every one)
    hang_power_ons: int | None = 0     # power-ons still to hang after the banner (None: every one)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def stall(self, seconds: float) -> None:
        until = time.monotonic() + _checked("seconds", seconds, 0.0, 3600.0)
        with self._lock:
            self.stall_until = max(self.stall_until, until)

    def drop_bytes(self, count: int | None = None, rate: float | None = None) -> None:
        if (count is None) == (rate is None):
            raise InputError("fault 'drop_bytes' needs exactly one of count or rate")
        with self._lock:
            if count is not None:
                self.drop_count += int(_checked("count", count, 0, 1 << 30, integer=True))
            else:
                self.drop_rate = _checked("rate", rate, 0.0, 1.0)

    def garbage(self, bytes: int = 64) -> None:
        n = int(_checked("bytes", bytes, 1, 1 << 20, integer=True))
        with self._lock:
            self.garbage_bytes += n

    def truncate(self, frames: int = 1, keep_fraction: float = 0.5) -> None:
        n = int(_checked("frames", frames, 1, 1 << 20, integer=True))
        keep = _checked("keep_fraction", keep_fraction, 0.0, 0.999)
        with self._lock:
            self.truncate_frames += n
            self.keep_fraction = keep

    def slow_cli(self, seconds: float) -> None:
        self.slow_cli_s = _checked("seconds", seconds, 0.0, 3600.0)

    def dead(self, power_ons: int | None = 1) -> None:
        self.dead_power_ons = _count(power_ons)

    def hang_after_boot(self, power_ons: int | None = 1) -> None:
        self.hang_power_ons = _count(power_ons)

    def clear(self) -> None:
        with self._lock:
            self.stall_until = 0.0
            self.drop_count, self.drop_rate, self.garbage_bytes, self.truncate_frames = 0, 0.0, 0, 0
            self.slow_cli_s = 0.0
            self.dead_power_ons = self.hang_power_ons = 0

    def handlers(self) -> dict[str, Callable[..., None]]:
        """The faults the ports carry out, by name (the module adds `disconnect` and `halt`)."""
        return {"stall": self.stall, "drop_bytes": self.drop_bytes, "garbage": self.garbage,
                "truncate": self.truncate, "slow_cli": self.slow_cli, "dead": self.dead,
                "hang_after_boot": self.hang_after_boot}

    def stalled(self, now: float | None = None) -> bool:
        return (time.monotonic() if now is None else now) < self.stall_until

    def next_boot(self) -> tuple[bool, bool]:
        """(dead, hangs) for a power-on that is happening now; uses up one of each armed count."""
        with self._lock:
            dead = self.dead_power_ons is None or self.dead_power_ons > 0
            if dead and self.dead_power_ons:
                self.dead_power_ons -= 1
            hangs = not dead and (self.hang_power_ons is None or self.hang_power_ons > 0)
            if hangs and self.hang_power_ons:
                self.hang_power_ons -= 1
            return dead, hangs

    def mangle(self, frame: bytes, rng: np.random.Generator) -> bytes:
        """What of `frame` reaches the wire: a garbage burst first, then the frame truncated and thinned."""
        with self._lock:
            burst = b""
            if self.garbage_bytes:
                burst = _garbage(self.garbage_bytes, rng)
                self.garbage_bytes = 0
            if self.truncate_frames:
                self.truncate_frames -= 1
                frame = frame[:int(len(frame) * self.keep_fraction)]
            data = burst + frame
            if self.drop_count:
                n = min(self.drop_count, len(data))
                self.drop_count -= n
                data = data[n:]
            if self.drop_rate > 0 and data:
                keep = rng.random(len(data)) >= self.drop_rate
                data = np.frombuffer(data, np.uint8)[keep].tobytes()
            return data


def _garbage(n: int, rng: np.random.Generator) -> bytes:
    """`n` random bytes that never happen to hold the frame magic word (a burst, not a frame)."""
    data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    return data.replace(MAGIC, b"\x00" * len(MAGIC))
