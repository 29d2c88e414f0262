"""A progress line on stderr whenever a command has said nothing for a while (`hil rig boot`'s failing slots).

A wait over two seconds never passes in silence: `Ticker(what)` prints `hil: <what()>` on stderr (or hands
`what()` to `say`) every `every_s` that goes by without a `said()` (the command calls it whenever it printed a line
of its own), from a daemon thread, until `close()`. `what` is asked at that moment, so the line says what is being
waited for now.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO


class Ticker:
    def __init__(self, what: Callable[[], str], every_s: float = 2.0, stream: TextIO | None = None,
                 say: Callable[[str], None] | None = None) -> None:
        self.what = what
        self.every_s = every_s
        self.stream = stream if stream is not None else sys.stderr
        self.say = say
        self._last = time.monotonic()
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="progress ticker", daemon=True)
        self._thread.start()

    def said(self) -> None:
        """The command printed a line: the next tick is `every_s` from now."""
        with self._lock:
            self._last = time.monotonic()

    def close(self) -> None:
        self._closed.set()
        self._thread.join(1.0)

    def __enter__(self) -> Ticker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        while not self._closed.wait(0.1):
            with self._lock:
                due = time.monotonic() - self._last >= self.every_s
                if due:
                    self._last = time.monotonic()
            if due and not self._closed.is_set():
                if self.say is not None:
                    self.say(self.what())
                else:
                    print(f"hil: {self.what()}", file=self.stream, flush=True)
