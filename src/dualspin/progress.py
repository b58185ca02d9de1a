"""A small progress bar on stderr for long work (shown once work passes a second)."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "sweep") as p: p.update(k)``; silent for work under ``delay`` s.

    On a terminal the bar redraws in place; elsewhere (logs, CI) it prints at
    most one line per 10 % so logs stay short.
    """

    def __init__(self, total: int, label: str, stream=None, delay: float = 1.0, enabled: bool = True):
        self.total, self.label = max(int(total), 1), label
        self.stream = stream or sys.stderr
        self.delay, self.enabled = delay, enabled
        self.done = 0
        self.t0 = time.perf_counter()
        self._shown = False
        self._last_decile = -1
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        if el < self.delay:
            return
        frac = min(self.done / self.total, 1.0)
        eta = el / frac - el if frac > 0 else float("nan")
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r{self.label}: [{bar:<30}] {100 * frac:5.1f} %  "
                              f"{self.done}/{self.total}  {el:6.1f} s  eta {eta:6.1f} s")
            self.stream.flush()
            self._shown = True
        elif int(10 * frac) > self._last_decile:
            self._last_decile = int(10 * frac)
            self.stream.write(f"{self.label}: {100 * frac:5.1f} % ({self.done}/{self.total}, {el:.1f} s)\n")
            self._shown = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._shown and self.tty:
            self.stream.write("\n")
            self.stream.flush()
        return False
