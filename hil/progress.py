"""A progress bar on stderr that never disturbs stdout (JSON, tables) and degrades to
occasional lines when stderr is not a terminal (CI logs)."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, label: str, total: float = 1.0, stream=None, enabled: bool = True):
        self.label = label
        self.total = total
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_line = -1.0

    def update(self, done: float, note: str = "") -> None:
        if not self.enabled:
            return
        frac = max(0.0, min(1.0, done / self.total if self.total else 1.0))
        elapsed = time.perf_counter() - self.t0
        if self.tty:
            width = 30
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            self.stream.write(f"\r{self.label} [{bar}] {frac * 100:5.1f}% {elapsed:6.1f}s {note[:40]:<40}")
            self.stream.flush()
        elif frac - self._last_line >= 0.25 or frac >= 1.0 and self._last_line < 1.0:
            self._last_line = frac
            self.stream.write(f"{self.label}: {frac * 100:.0f}% ({elapsed:.1f} s) {note}\n")
            self.stream.flush()

    def close(self, note: str = "done") -> None:
        if not self.enabled:
            return
        self.update(self.total, note)
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
