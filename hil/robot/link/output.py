"""ur_rtde's own prints in the robot link's child: taken off the process's stdout and stderr, counted, summarised.

ur_rtde's C++ clients print their warnings from their own threads straight to file descriptors 1 and 2, out of
Python's reach ("RTDEControlInterface: RTDE control script is not running!" every time a command meets a stopped
script: about a hundred lines in a demo with a protective stop). `OutputCapture` points both descriptors at pipes
read by a small filter process (this file run as a script, standard library only): a line that starts with one of
ur_rtde's client names is counted by its text and passed on only when `verbose`; every other line goes on to the
original descriptor unchanged, so nothing else the child prints is lost. The reader is a process of its own, not a
thread, because ur_rtde keeps the GIL in its blocking calls: a thread that needed it to drain the pipe could leave
ur_rtde's writer blocked on a full pipe while ur_rtde waits for that writer. At `stop()` the descriptors point back
where they were, the filter reads to the end and hands back its counts (one JSON object) before it exits.
"""

from __future__ import annotations

import json
import os
import re
import select
import subprocess
import sys
from collections.abc import Mapping

#: A line ur_rtde prints: one of its clients' names, a colon, the message.
UR_RTDE_LINE = re.compile(rb"^(RTDEControlInterface|RTDEReceiveInterface|RTDEIOInterface|DashboardClient|"
                          rb"ScriptClient|RTDEUtility|RTDE): ")


class OutputCapture:
    """This process's `fds` read through the filter: ur_rtde's lines counted, the rest passed on."""

    def __init__(self, fds: tuple[int, ...] = (1, 2), *, verbose: bool = False) -> None:
        self.fds = fds
        self.verbose = verbose
        self._saved: list[int] = []
        self._report = -1
        self._process: subprocess.Popen[bytes] | None = None

    def start(self) -> OutputCapture:
        pipes = [os.pipe() for _ in self.fds]
        self._report, report_write = os.pipe()
        self._saved = [os.dup(fd) for fd in self.fds]
        args = [f"{read}:{saved}" for (read, _), saved in zip(pipes, self._saved, strict=True)]
        self._process = subprocess.Popen(
            [sys.executable, "-I", __file__, str(report_write), *args, *(["--verbose"] if self.verbose else [])],
            pass_fds=[report_write, *self._saved, *(read for read, _ in pipes)], stdin=subprocess.DEVNULL)
        os.close(report_write)
        for fd, (read, write) in zip(self.fds, pipes, strict=True):
            os.dup2(write, fd)
            os.close(write)
            os.close(read)
        return self

    @property
    def original_fds(self) -> list[int]:
        """Copies of the descriptors as they were before the capture (a crash report can go there)."""
        return list(self._saved)

    def stop(self, timeout_s: float = 2.0) -> dict[str, int]:
        """Point the descriptors back where they were and return the filter's counts ({} if it gave none in time)."""
        if self._process is None:
            return {}
        for fd, saved in zip(self.fds, self._saved, strict=True):
            os.dup2(saved, fd)               # the pipes' last writers go: the filter reads to their end
        text = b""
        while select.select([self._report], [], [], timeout_s)[0]:
            chunk = os.read(self._report, 65536)
            if not chunk:
                break
            text += chunk
        os.close(self._report)
        try:
            self._process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._process.kill()
        self._process = None
        try:
            counts = json.loads(text)
        except ValueError:
            return {}
        return {str(k): int(v) for k, v in counts.items()} if isinstance(counts, dict) else {}


def summary(counts: Mapping[str, int]) -> str | None:
    """One line for what ur_rtde printed, most frequent first; None when it printed nothing."""
    if not counts:
        return None
    total = sum(counts.values())
    parts = [f"{n} x {text!r}" for text, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))]
    shown = "; ".join(parts[:3]) + (f"; {len(parts) - 3} other messages" if len(parts) > 3 else "")
    return f"ur_rtde printed {total} line{'s' * (total != 1)}: {shown}"


def _filter(report: int, pairs: list[tuple[int, int]], verbose: bool) -> None:
    """The filter process: read each pipe to its end, pass lines on or count them, then write the counts."""
    counts: dict[str, int] = {}
    pending = {read: b"" for read, _ in pairs}
    out = dict(pairs)

    def line(read: int, data: bytes) -> None:
        if UR_RTDE_LINE.match(data):
            text = data.strip().decode("utf-8", "replace")
            counts[text] = counts.get(text, 0) + 1
            if not verbose:
                return
        while data:
            try:
                data = data[os.write(out[read], data):]
            except OSError:
                return

    while pending:
        for read in select.select(list(pending), [], [])[0]:
            chunk = os.read(read, 65536)
            if not chunk:
                if pending[read]:
                    line(read, pending[read])
                del pending[read]
                continue
            *lines, pending[read] = (pending[read] + chunk).split(b"\n")
            for data in lines:
                line(read, data + b"\n")
    try:
        os.write(report, json.dumps(counts).encode())
    except BrokenPipeError:
        pass                              # the child was killed: nobody is left to read the counts


if __name__ == "__main__":
    _filter(int(sys.argv[1]), [(int(a), int(b)) for a, b in (p.split(":") for p in sys.argv[2:] if ":" in p)],
            "--verbose" in sys.argv[2:])
