"""A progress bar on stderr: runs done, runs per second and the time left."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, done: int = 0, width: int = 30, every_s: float = 0.2) -> None:
        self.total, self.done, self.width, self.every_s = total, done, width, every_s
        self._start_done = done
        self._start = time.perf_counter()
        self._last = 0.0
        self._tty = sys.stderr.isatty()

    def add(self, n: int) -> None:
        self.done += n
        now = time.perf_counter()
        # Not a terminal (CI, a log): a line every few seconds rather than carriage returns.
        every = self.every_s if self._tty else 5.0
        if now - self._last >= every or self.done == self.total:
            self._last = now
            self._show(now)

    def _show(self, now: float) -> None:
        elapsed = now - self._start
        rate = (self.done - self._start_done) / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        filled = int(self.width * self.done / max(self.total, 1))
        eta = f"{left:.0f} s" if left != float("inf") else "?"
        line = (f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} runs, "
                f"{rate:.1f} runs/s, ETA {eta}")
        end = "\n" if not self._tty or self.done == self.total else ""
        print(("\r" if self._tty else "") + line, end=end, file=sys.stderr, flush=True)
