"""What crosses between the robot link's two processes: the child's configuration, the command and event records on
the queues, and the state snapshot in shared memory.

The snapshot is one array of doubles written by the child alone and read by the parent without a lock: a sequence
counter, odd while a write is under way and bumped again after it, makes a torn read detectable. The same array
carries the child's heartbeat, which the parent's supervisor watches. This module knows the layout and the records;
it knows neither ur_rtde nor how either side uses them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing.context import BaseContext
from typing import Any, NamedTuple

CLOSE = "close"              # the command that ends the child: it disconnects, flushes its events and exits

# The snapshot's slots (doubles).
_SEQ, _HEARTBEAT, _TIMESTAMP, _RECEIVED = 0, 1, 2, 3
_Q, _QD, _TCP, _TCP_SPEED = 4, 10, 16, 22
_SAFETY, _ROBOT, _RUNTIME, _FRACTION, _SCALING, _PROGRAM = 28, 29, 30, 31, 32, 33
_SLOTS = 34


@dataclass(frozen=True)
class ChildConfig:
    """What a child is started with; every child the parent starts gets the parent's newest."""

    host: str
    series: str                          # "e" (500 Hz) or "cb3" (125 Hz): the polling period
    remote_control_check: bool | None    # False: ur_rtde's FLAG_DISABLE_REMOTE_CONTROL_CHECK
    dashboard_port: int
    reconnect_after_s: float
    state_hz: float | None               # None: the controller's rate
    realtime: str                        # a `hil.realtime.ThreadPolicy`, as text
    watchdog_hz: float | None = None     # the watchdog a child arms whenever it connects the control interface
    verbose_output: bool = False         # pass ur_rtde's own prints on as they come (they are counted either way)


class Command(NamedTuple):
    """One command on the parent-to-child queue."""

    name: str                            # a RobotLink method's name (set_speed_fraction, speed_j, ...) or CLOSE
    ident: int                           # the parent's number for it, reported back with the outcome
    args: tuple[Any, ...]
    enqueued: float                      # host time.monotonic() when the caller sent it


@dataclass(frozen=True)
class RobotState:
    timestamp: float                    # controller time (s)
    received_at: float                  # host time.monotonic() when the child got this snapshot
    q: tuple[float, ...]
    qd: tuple[float, ...]
    tcp_pose: tuple[float, ...]
    tcp_speed: tuple[float, ...]
    safety_mode: int
    robot_mode: int
    runtime_state: int
    speed_fraction: float               # target_speed_fraction (the slider)
    speed_scaling: float
    program_running: bool


@dataclass(frozen=True)
class LinkEvent:
    """What the child reported: `kind` is started, connected, connect_failed, disconnected, reconnected,
    script_restarted, command, error, child_restarted (the replaced child's `pid` and the `reason`) or closed (its
    `exitcode`: negative when the child had to be killed); `detail` says the rest."""

    t: float                            # host time.monotonic()
    kind: str
    detail: dict[str, Any] = field(default_factory=dict)


class Snapshot:
    """The newest state and the child's heartbeat, in memory both processes map (the child writes, the parent
    reads). Made by the parent before it starts the child, which gets it as a start-up argument."""

    def __init__(self, ctx: BaseContext) -> None:
        self.values = ctx.RawArray("d", _SLOTS)

    def beat(self, now: float) -> None:
        self.values[_HEARTBEAT] = now

    @property
    def heartbeat(self) -> float:
        """The child's last beat (host time.monotonic(); 0.0 before the first)."""
        return float(self.values[_HEARTBEAT])

    def publish(self, state: RobotState) -> None:
        v = self.values
        v[_SEQ] += 1
        v[_TIMESTAMP], v[_RECEIVED] = state.timestamp, state.received_at
        v[_Q:_Q + 6], v[_QD:_QD + 6] = state.q, state.qd
        v[_TCP:_TCP + 6], v[_TCP_SPEED:_TCP_SPEED + 6] = state.tcp_pose, state.tcp_speed
        v[_SAFETY], v[_ROBOT], v[_RUNTIME] = state.safety_mode, state.robot_mode, state.runtime_state
        v[_FRACTION], v[_SCALING], v[_PROGRAM] = state.speed_fraction, state.speed_scaling, float(state.program_running)
        v[_SEQ] += 1

    def read(self, tries: int = 4) -> RobotState | None:
        """A consistent copy of the newest state; None before the first, or if every try met a write."""
        values = self.values
        for _ in range(tries):
            before = values[_SEQ]
            if before == 0 or int(before) % 2:
                continue
            copy = values[:]
            if values[_SEQ] == before:
                return _to_state(copy)
        return None


def _to_state(v: Sequence[float]) -> RobotState:
    return RobotState(
        timestamp=v[_TIMESTAMP], received_at=v[_RECEIVED], q=tuple(v[_Q:_Q + 6]), qd=tuple(v[_QD:_QD + 6]),
        tcp_pose=tuple(v[_TCP:_TCP + 6]), tcp_speed=tuple(v[_TCP_SPEED:_TCP_SPEED + 6]),
        safety_mode=int(v[_SAFETY]), robot_mode=int(v[_ROBOT]), runtime_state=int(v[_RUNTIME]),
        speed_fraction=v[_FRACTION], speed_scaling=v[_SCALING], program_running=bool(v[_PROGRAM]))
