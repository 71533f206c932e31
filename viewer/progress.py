"""A progress line for long headless runs: what is being rendered, and for how long so far.

The first physics step of a scene in a new process compiles physim's Numba kernels when the
cache is empty (tens of seconds) and the first frames wait for it; without a line that moves, a
user cannot tell a compile from a hang.  A daemon thread rewrites one line on a terminal every
second (``\\r``), or appends a line every ``LOG_INTERVAL`` seconds when stderr is a file or a
pipe (CI logs), until the run ends.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterable, Iterator
from typing import TextIO

#: Seconds between lines when the stream is not a terminal.
LOG_INTERVAL = 15.0


class Progress:
    """Report ``label``'s frames done out of ``total`` on ``stream`` while a run goes on.

    Use as a context manager around the run and pass its frames through :meth:`count`.
    ``interval`` (s) is how often the line is rewritten (default: 1 s on a terminal,
    ``LOG_INTERVAL`` otherwise).
    """

    def __init__(self, label: str, total: int, stream: TextIO | None = None, interval: float | None = None) -> None:
        self.label, self.total = label, total
        self.stream = sys.stderr if stream is None else stream
        self.terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if interval is not None else (1.0 if self.terminal else LOG_INTERVAL)
        self.done = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._report_until_stopped, daemon=True)
        self._started = 0.0

    def line(self) -> str:
        """What the run is doing now."""
        seconds = time.perf_counter() - self._started
        if self.done <= 1:  # frame 0 is drawn before any step; frame 1 waits for the first step
            return f"{self.label}: first physics step ({seconds:.0f} s; a first run compiles physim's kernels)"
        return f"{self.label}: frame {self.done}/{self.total} ({seconds:.0f} s)"

    def count(self, frames: Iterable) -> Iterator:
        """Pass ``frames`` through, counting them."""
        for frame in frames:
            self.done += 1
            yield frame

    def _report_until_stopped(self) -> None:
        while not self._stop.wait(self.interval):
            if self.terminal:
                self.stream.write("\r" + self.line() + "\033[K")
            else:
                self.stream.write(self.line() + "\n")
            self.stream.flush()

    def __enter__(self) -> Progress:
        self._started = time.perf_counter()
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._stop.set()
        self._thread.join()
        if self.terminal:
            self.stream.write("\r\033[K")
            self.stream.flush()
