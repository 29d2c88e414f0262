"""What the benchmarks read of the machine's processes: CPU time from /proc, and CPU-bound hogs to run beside them.

Imported by the scripts in this folder (`python bench/bench_x.py` puts it on the path).
"""

from __future__ import annotations

import os
import subprocess
import sys


def cpu_seconds(pid: int | None) -> float:
    """User + system CPU seconds of process `pid` and its threads so far (0 once it is gone)."""
    if pid is None:
        return 0.0
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_hogs(count: int) -> list[subprocess.Popen]:
    """`count` CPU-bound processes at normal priority; kill them when done."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
