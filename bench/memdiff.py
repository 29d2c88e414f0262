"""What grew between two tracemalloc snapshots of one process (see `bench/memtrace/sitecustomize.py`).

    .venv/bin/python bench/memdiff.py DIR            # every process in DIR: first vs last snapshot, top 12 lines
"""

from __future__ import annotations

import argparse
import glob
import os
import tracemalloc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir")
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args()
    pids = sorted({os.path.basename(p).split("-")[0] for p in glob.glob(os.path.join(args.dir, "*.snap"))})
    for pid in pids:
        snaps = sorted(glob.glob(os.path.join(args.dir, f"{pid}-*.snap")),
                       key=lambda p: int(p.rsplit("-", 1)[1].split(".")[0]))
        if len(snaps) < 2:
            continue
        try:
            with open(os.path.join(args.dir, f"{pid}.argv")) as f:
                argv = f.read()[:120]
        except OSError:
            argv = "?"
        first, last = tracemalloc.Snapshot.load(snaps[0]), tracemalloc.Snapshot.load(snaps[-1])
        stats = last.compare_to(first, "lineno")
        total = sum(s.size_diff for s in stats)
        print(f"== pid {pid} ({argv}): {len(snaps)} snapshots, {total / 1e6:+.2f} MB traced between first and last")
        for s in stats[:args.top]:
            print(f"  {s.size_diff / 1e3:+10.1f} kB {s.count_diff:+8d} blocks  {s.traceback[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
