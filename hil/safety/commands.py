"""What a supervisor's decision is made of: its modes, the commands it hands on, the decision and a mode's transition.

Plain records: `hil.safety.supervisor` makes them, `hil.safety.path` hands the commands to the robot link or the CAN
safety channel, `hil.safety.decisions` logs and replays them.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any


class Mode(str, enum.Enum):  # noqa: UP042 -- not StrEnum: str() names the member ("Mode.STOP"), `.value` is read
    """The supervisor's state: each has one transition (`hil.safety.transitions.TRANSITIONS`)."""

    NORMAL = "NORMAL"
    REDUCED = "REDUCED"
    STOP = "STOP"


#: The states a `SAFETY_DEMAND` names (`hil.can.srdo.State`'s names).
SAFE_STATES = ("RUN", "REDUCED", "STOP")


class CommandKind(str, enum.Enum):  # noqa: UP042 -- not StrEnum, as `Mode`
    """What `SafetyPath` hands on: the value is the method's name, `RobotLink`'s or, for the two `SAFETY_*`
    kinds, the CAN safety channel's."""

    SET_SPEED_FRACTION = "set_speed_fraction"
    PROTECTIVE_STOP = "protective_stop"
    UNLOCK_PROTECTIVE_STOP = "unlock_protective_stop"
    SET_WATCHDOG = "set_watchdog"
    KICK_WATCHDOG = "kick_watchdog"
    SAFETY_DEMAND = "demand"                   # value: "RUN", "REDUCED" or "STOP"
    SAFETY_RESET = "request_reset"

    @property
    def on_can(self) -> bool:
        return self in (CommandKind.SAFETY_DEMAND, CommandKind.SAFETY_RESET)


@dataclass(frozen=True)
class Command:
    kind: CommandKind
    value: float | str | None = None   # the slider, the watchdog's Hz, a kick's valid_until (monotonic s), or the
                                       # demanded safe state's name

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "value": self.value}


@dataclass(frozen=True)
class Decision:
    """One decision: what the supervisor concluded at `t`, the commands it issues, and the inputs it used."""

    t: float
    event: str                         # "start", "frame", "robot", "rejections", "tick", "overrun"
    mode: Mode
    speed_fraction: float              # the slider as last commanded
    commands: tuple[Command, ...]
    reason: str
    inputs: dict[str, Any] = field(default_factory=dict)

    @property
    def stops(self) -> bool:
        """A stop on either channel: a protective stop, or STOP demanded on CAN."""
        return any(c.kind is CommandKind.PROTECTIVE_STOP or (c.kind is CommandKind.SAFETY_DEMAND and c.value == "STOP")
                   for c in self.commands)


@dataclass(frozen=True)
class Transition:
    """What a mode's transition concludes: the next mode, the slider, why, and the commands that get there."""

    mode: Mode
    speed_fraction: float
    reason: str
    commands: tuple[Command, ...] = ()
