"""The one-line progress bar of a long run (stderr, terminals only)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on stderr with steps/s and ETA.

    Shown only on long runs and when stderr is a terminal (a piped run prints nothing).
    """

    def __init__(self, name: str, total: int, enabled: bool) -> None:
        self.name, self.total = name, total
        self.enabled = enabled and sys.stderr.isatty()
        self.start = self.last = time.perf_counter()

    def update(self, k: int) -> None:
        now = time.perf_counter()
        if not self.enabled or now - self.last < 0.5:
            return
        self.last = now
        rate = k / (now - self.start)
        eta = (self.total - k) / rate if rate > 0 else float("inf")
        bar = "#" * int(30 * k / self.total)
        sys.stderr.write(
            f"\r{self.name:<28} [{bar:<30}] {100 * k / self.total:5.1f}% "
            f"{rate:7.0f} steps/s ETA {eta:5.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.last > self.start:
            sys.stderr.write("\r" + " " * 100 + "\r")
            sys.stderr.flush()
