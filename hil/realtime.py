"""Scheduling by role, where the operating system permits it.

A policy is written `fifo:N` (SCHED_FIFO at priority N, 1-99), `nice:N` (normal scheduling at nice N, -20..19) or
`normal`. The plan (the safety config's `[realtime]` section holds it):
- the safety path's thread: `fifo:80`. It makes every stop and never spins (it waits in `poll()` on its ports), so
  it can take a core whenever it needs one without ever holding one;
- the emulators' processes (the radar modules, the UR controller): `fifo:70`, below the path. They are the world
  the path is judged against, and a world does not slow down with its host: at `nice:-5` two worlds on two cores
  (the suite's two workers) sent radar frames p99 34-55 ms and at most 96 ms late, and the path rightly stopped
  for radars lost; at `fifo:70` p99 3 ms, at most 11 ms (16 ms with three worlds beside two CPU hogs). They sleep
  between frames and control periods, yet in a world of six radars each takes 37-53 % of a core;
- the robot link's child (ur_rtde): raised among the normal tasks (`nice:-10`), so a CPU-bound job beside it gets
  a small share of the CPU it wants, yet the kernel still shares it. Not real-time: ur_rtde busy-waits while it
  connects, so at a real-time priority above a real-time UR emulator on a 2-core host it can starve the emulator
  and hang the connection; `fifo` for the link is for a bench whose controller is another machine;
- everything else (loggers, the arm's motion, the test runner, other jobs) at normal scheduling.
Linux schedules threads, so `ThreadPolicy.apply()` acts on the calling thread only; threads it starts afterwards
inherit the policy (so a process applies it first). Where a policy is not permitted (no CAP_SYS_NICE or rtprio
limit, another OS) it says so in one warning line on stderr and the thread runs as before: the safety path stays
safe without it (its reaction time is bounded by construction, see `hil.safety.supervisor`), it only misses its
deadline more often on a busy host.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

#: mlockall(2) flags: pages mapped now and later stay in memory (no page fault in the middle of a decision).
_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: The interpreter's thread switch interval in the path's process. The safety path shares it with six frame readers,
#: its decision log's writer (and in the scenario world the arm's motion): a thread woken by a frame must get the
#: interpreter lock within a fraction of a millisecond, not after Python's default 5 ms (the radar emulator's
#: process does the same for its data threads).
PATH_SWITCH_INTERVAL_S = 0.0005
_warned: set[str] = set()
_lock = threading.Lock()


@dataclass(frozen=True)
class ThreadPolicy:
    """How one role's thread is scheduled (see the module docstring); `lock_memory` also mlockall()s."""

    kind: str = "normal"           # "normal", "fifo" or "nice"
    value: int = 0                 # the FIFO priority or the nice value
    lock_memory: bool = False

    @classmethod
    def parse(cls, text: str, lock_memory: bool = False) -> ThreadPolicy:
        """`normal`, `fifo:N` or `nice:N`; ValueError naming the rule otherwise."""
        kind, _, value = text.strip().partition(":")
        if kind == "normal" and not value:
            return cls(lock_memory=lock_memory)
        try:
            number = int(value)
        except ValueError:
            number = None
        if kind == "fifo" and number is not None and 1 <= number <= 99:
            return cls("fifo", number, lock_memory)
        if kind == "nice" and number is not None and -20 <= number <= 19:
            return cls("nice", number, lock_memory)
        raise ValueError(f"{text!r} is not a policy: normal, fifo:N (1-99) or nice:N (-20..19)")

    def __str__(self) -> str:
        return "normal" if self.kind == "normal" else f"{self.kind}:{self.value}"

    @property
    def fifo_priority(self) -> int:
        """The SCHED_FIFO priority, 0 when the policy is not real-time (what ur_rtde's `rt_priority` takes)."""
        return self.value if self.kind == "fifo" else 0

    def apply(self, role: str) -> str:
        """Apply to the calling thread; returns what it runs with: `fifo:80`, `nice:-10`, `normal`, or `normal (...)`
        saying what was refused."""
        if self.lock_memory:
            _lock_memory(role)
        try:
            if self.kind == "fifo":
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.value))
            elif self.kind == "nice":
                os.setpriority(os.PRIO_PROCESS, 0, self.value)    # Linux: the calling thread
        except (PermissionError, AttributeError, OSError) as err:
            reason = "not permitted" if isinstance(err, PermissionError) else f"not available ({err})"
            warn(f"{role} runs at normal priority: {self} is {reason} (grant CAP_SYS_NICE or an rtprio limit; see "
                 f"docs/guides/safety-path.md#scheduling)")
            return f"normal ({self} {reason})"
        return str(self)


def process_policy(pid: int | None) -> str:
    """The policy of process `pid`'s main thread, as `ThreadPolicy` writes it."""
    if pid is None:
        return "not running"
    try:
        if os.sched_getscheduler(pid) == os.SCHED_FIFO:
            return f"fifo:{os.sched_getparam(pid).sched_priority}"
        nice = os.getpriority(os.PRIO_PROCESS, pid)
    except (AttributeError, OSError):
        return "unknown"
    return f"nice:{nice}" if nice else "normal"


@contextmanager
def path_process(policy: ThreadPolicy, switch_interval_s: float = PATH_SWITCH_INTERVAL_S) -> Iterator[str]:
    """Schedule the calling thread, and every thread it starts meanwhile, as the safety path's process: `policy` (the
    `[realtime] path_process` role) and an interpreter switch interval of `switch_interval_s`, so that a thread woken
    by a frame gets the interpreter lock within that, not after Python's default 5 ms. Both are restored on exit;
    yields what the policy gave."""
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    interval = sys.getswitchinterval()
    applied = policy.apply("the path's process")
    sys.setswitchinterval(switch_interval_s)
    try:
        yield applied
    finally:
        sys.setswitchinterval(interval)
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except OSError:
            pass


def warn(text: str) -> None:
    """One line on stderr, once per distinct text and process."""
    with _lock:
        if text in _warned:
            return
        _warned.add(text)
    print(f"hil: warning: {text}", file=sys.stderr, flush=True)


def _lock_memory(role: str) -> None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
    except (OSError, AttributeError) as err:
        warn(f"{role}: memory not locked ({err}); page faults may delay it")
