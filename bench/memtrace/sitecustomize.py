"""Allocation snapshots of every Python process started with this folder on PYTHONPATH (the benchmarks' memory
probe): with `HIL_TRACEMALLOC_DIR` set, each process traces its allocations (`tracemalloc`, 1 frame) and writes a
snapshot to `<dir>/<pid>-<n>.snap` every `HIL_TRACEMALLOC_EVERY_S` seconds (default 60), so two snapshots a
minute apart show what grows (`bench/memdiff.py`); `HIL_TRACEMALLOC_MATCH` (a substring of the command line) limits
it to some processes, since tracing slows a process several times. Without the variable it does nothing.
"""

import os

_DIR = os.environ.get("HIL_TRACEMALLOC_DIR")
if _DIR:
    with open("/proc/self/cmdline", "rb") as _f:      # sys.argv does not name a `-m` module yet
        _CMDLINE = _f.read().replace(b"\0", b" ").decode(errors="replace")
    if not any(m in _CMDLINE for m in os.environ.get("HIL_TRACEMALLOC_MATCH", "").split(",")):
        _DIR = None
if _DIR:
    import threading
    import time
    import tracemalloc

    def _dump() -> None:
        every = float(os.environ.get("HIL_TRACEMALLOC_EVERY_S", "60"))
        n = 0
        with open(os.path.join(_DIR, f"{os.getpid()}.argv"), "w") as f:
            f.write(_CMDLINE)
        while True:
            time.sleep(every)
            tracemalloc.take_snapshot().dump(os.path.join(_DIR, f"{os.getpid()}-{n}.snap"))
            n += 1

    tracemalloc.start(int(os.environ.get("HIL_TRACEMALLOC_FRAMES", "1")))
    threading.Thread(target=_dump, name="tracemalloc snapshots", daemon=True).start()
