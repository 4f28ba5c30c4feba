"""A one-line progress display for long runs (stderr, so JSON on stdout stays clean)."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, label: str, total: int, enabled: bool = True, every_s: float = 0.5):
        self.label, self.total, self.enabled, self.every_s = label, total, enabled, every_s
        self.count, self.t0, self._last = 0, time.perf_counter(), 0.0

    def update(self, detail: str = "") -> None:
        self.count += 1
        now = time.perf_counter()
        if self.enabled and (now - self._last >= self.every_s or self.count == self.total):
            self._last = now
            pct = 100.0 * self.count / max(self.total, 1)
            sys.stderr.write(f"\r  {self.label}: {self.count}/{self.total} ({pct:3.0f}%) "
                             f"{now - self.t0:6.1f}s  {detail}   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
