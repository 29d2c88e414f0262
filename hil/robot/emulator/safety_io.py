"""The emulated controller's safety inputs: Safeguard Stop (dual channel), Safeguard Reset and Reduced Mode.

All are "safe when low", as UR's safety I/O is. Behaviour, stepped every controller period under the controller's
lock (`step`):

- **Safeguard Stop** (SI0/SI1): either channel low stops the arm, Stop Category 2: it brakes along the path under
  the monitored ramp of `hil.robot.stopping`, power stays on, the running program is *paused* (runtime state
  PAUSED); `safety_mode` / `safety_status` 5 SAFEGUARD_STOP and bit 4 of `safety_status_bits`, which the dashboard's
  `safetymode` / `safetystatus` report too. Both channels high again: the arm leaves Safeguard Stop at once
  (`reset = "automatic"`) or on a rising edge of the Safeguard Reset input (`reset = "input"`, UR's default on
  CI0/CI1; it counts only with both channels high), once the arm is at standstill; the program resumes where it
  paused, its interrupted motion continued from standstill.
- **Channel discrepancy**: the two channels disagreeing for longer than `discrepancy_s` is a fault (safety mode 9
  FAULT, the program stopped); only the dashboard's `restart safety` clears it. ⚠ 1 s here: take UR's figure from
  its manual on the bench.
- **Reduced Mode** (a CI pair): either channel low switches to the reduced limits (safety mode 2 REDUCED when no
  stop holds): the TCP speed limit `reduced_tcp_speed_mps` (UR's default reduced-mode limit, 750 mm/s).

`set_lines(...)` is the wiring: the safety I/O module's outputs (or a test) drive the lines; nothing else does.
"""

from __future__ import annotations

import time
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, Protocol

from hil.robot.emulator.arm import Arm, Motion
from hil.robot.emulator.log import EventLog
from hil.robot.modes import SafetyMode

RESET_MODES = ("automatic", "input")


class SafetyController(Protocol):
    """What the safety inputs need of their controller: its lock, log and arm, and the running program's pause."""

    @property
    def lock(self) -> AbstractContextManager[Any]: ...

    @property
    def log(self) -> EventLog: ...

    @property
    def arm(self) -> Arm: ...

    @property
    def program_running(self) -> bool: ...

    paused: bool                         # a Safeguard Stop pauses the program, its reset resumes it


@dataclass(frozen=True)
class SafetyInputConfig:
    reset: str = "automatic"             # how Safeguard Stop is left: "automatic" or "input" (Safeguard Reset)
    discrepancy_s: float = 1.0           # ⚠ channels may disagree this long before it is a fault
    reduced_tcp_speed_mps: float = 0.75  # the reduced-mode TCP speed limit

    def __post_init__(self) -> None:
        if self.reset not in RESET_MODES:
            raise ValueError(f"safeguard reset must be one of {RESET_MODES}, got {self.reset!r}")
        if not self.discrepancy_s > 0 or not self.reduced_tcp_speed_mps > 0:
            raise ValueError("discrepancy_s and reduced_tcp_speed_mps must be > 0")


@dataclass
class SafetyInputLines:
    """The input lines as wired (True = high = the 24 V that means "safe to run")."""

    safeguard_a: bool = True
    safeguard_b: bool = True
    reduced_a: bool = True
    reduced_b: bool = True
    reset: bool = False
    changed_at: dict[str, float] = field(default_factory=dict)


class SafetyInputs:
    """The safety inputs of one emulated controller."""

    def __init__(self, controller: SafetyController, config: SafetyInputConfig | None = None) -> None:
        self.controller = controller
        self.config = config or SafetyInputConfig()
        self.lines = SafetyInputLines()
        self.paused_program = False
        self.resume_motion: Motion | None = None      # the paused program's motion, continued after the reset
        self.reset_edge = False
        self.discrepancy_since: float | None = None
        self.events: list[tuple[float, str]] = []
        self.safeguard_low_at: float | None = None     # host time the first channel went low (latency records)
        self.safeguard_stopped_at: float | None = None  # host time the controller entered SAFEGUARD_STOP

    def set_lines(self, t: float | None = None, **levels: bool) -> None:
        """Drive input lines (`safeguard_a`, `safeguard_b`, `reduced_a`, `reduced_b`, `reset`) at host time `t`."""
        now = time.monotonic() if t is None else t
        rising = False
        with self.controller.lock:
            for name, level in levels.items():
                if not hasattr(self.lines, name) or name == "changed_at":
                    raise ValueError(f"unknown safety input {name!r}")
                old = getattr(self.lines, name)
                level = bool(level)
                if level != old:
                    setattr(self.lines, name, level)
                    self.lines.changed_at[name] = now
                    self.events.append((now, f"{name}={'high' if level else 'low'}"))
                    self.controller.log.write("safety_input", t=now, line=name, level=level)
                    if name == "reset" and level:
                        rising = True
                    if name.startswith("safeguard") and not level and self.safeguard_low_at is None:
                        self.safeguard_low_at = now
            if self.lines.safeguard_a and self.lines.safeguard_b:
                self.safeguard_low_at = None
                if rising:                   # a reset counts only with both safeguard channels high
                    self.reset_edge = True
            del self.events[:-1000]

    def from_module(self, outputs: int, t: float) -> None:
        """The safety I/O module's outputs wired to the inputs (bit 0/1 safeguard A/B, bit 2/3 reduced A/B)."""
        self.set_lines(t, safeguard_a=bool(outputs & 1), safeguard_b=bool(outputs & 2),
                       reduced_a=bool(outputs & 4), reduced_b=bool(outputs & 8))

    @property
    def safeguard_low(self) -> bool:
        return not (self.lines.safeguard_a and self.lines.safeguard_b)

    @property
    def reduced_low(self) -> bool:
        return not (self.lines.reduced_a and self.lines.reduced_b)

    def step(self, now: float) -> None:
        """One controller period (under the controller's lock)."""
        c = self.controller
        arm = c.arm
        lines = self.lines
        if (lines.safeguard_a and lines.safeguard_b and lines.reduced_a and lines.reduced_b
                and self.discrepancy_since is None and arm.reduced_tcp_speed_mps is None
                and arm.safety_mode is not SafetyMode.SAFEGUARD_STOP and arm.safety_mode is not SafetyMode.REDUCED):
            return                           # every line high and nothing to undo: the common period costs nothing
        clock = arm.time_s                   # the safety system's own time: the discrepancy timer runs on it
        if lines.safeguard_a != lines.safeguard_b or lines.reduced_a != lines.reduced_b:
            if self.discrepancy_since is None:
                self.discrepancy_since = clock
            elif clock - self.discrepancy_since > self.config.discrepancy_s and arm.safety_mode != SafetyMode.FAULT:
                arm.safety_mode = SafetyMode.FAULT
                arm.halt("safety_fault")
                self.paused_program = False
                c.paused = False
                self.events.append((now, "discrepancy fault"))
        else:
            self.discrepancy_since = None
        if self.safeguard_low:
            self.reset_edge = False
            if arm.safety_mode in (SafetyMode.NORMAL, SafetyMode.REDUCED):
                motion = arm.motion
                arm.safeguard_stop()
                self.safeguard_stopped_at = now
                if c.program_running and not c.paused:
                    c.paused = True
                    self.paused_program = True
                    self.resume_motion = None if motion.done or motion.kind == "idle" else motion
                self.events.append((now, "safeguard stop"))
        elif arm.safety_mode == SafetyMode.SAFEGUARD_STOP:
            allowed = self.config.reset == "automatic" or self.reset_edge
            if allowed and arm.leave_safeguard_stop(reduced=self.reduced_low):
                self.reset_edge = False
                if self.paused_program:
                    c.paused = False
                    self.paused_program = False
                    if self.resume_motion is not None and c.program_running:
                        self.resume_motion.leading_speed = 0.0     # it starts again from standstill
                        arm.motion = self.resume_motion
                    self.resume_motion = None
                self.events.append((now, "safeguard reset"))
        if arm.safety_mode == SafetyMode.NORMAL and self.reduced_low:
            arm.safety_mode = SafetyMode.REDUCED
        elif arm.safety_mode == SafetyMode.REDUCED and not self.reduced_low:
            arm.safety_mode = SafetyMode.NORMAL
        arm.reduced_tcp_speed_mps = self.config.reduced_tcp_speed_mps if self.reduced_low else None

    def snapshot(self) -> dict[str, Any]:
        lines = self.lines
        return {"safeguard_a": lines.safeguard_a, "safeguard_b": lines.safeguard_b, "reduced_a": lines.reduced_a,
                "reduced_b": lines.reduced_b, "reset": lines.reset, "reset_mode": self.config.reset,
                "safety_mode": int(self.controller.arm.safety_mode), "paused": self.controller.paused,
                "safeguard_low_at": self.safeguard_low_at, "safeguard_stopped_at": self.safeguard_stopped_at,
                "events": [f"{t:.4f} {e}" for t, e in self.events[-10:]]}
