"""Progress of a long loop (an evaluation episode, a batch of rollouts, recorded gradients) on stderr.

On a terminal one line is rewritten in place, at most twice a second; in a log file (a sweep's, CI's) a line is
written at every tenth of the work, so that logs stay short but still show where a run is and how long it needs.
"""
from __future__ import annotations

import sys
import time
from typing import Optional, TextIO


class Progress:
    def __init__(self, total: int, label: str, unit: str = "", stream: Optional[TextIO] = None,
                 enabled: bool = True):
        self.total, self.label, self.unit = max(int(total), 1), label, unit
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and getattr(self.stream, "isatty", lambda: False)()
        self.done = 0
        self.t0 = self._last = time.perf_counter()
        self._next_tenth = 1

    def update(self, n: int = 1, note: str = "") -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            if now - self._last >= 0.5 or self.done >= self.total:
                self._last = now
                self.stream.write("\r" + self._line(now, note) + "\033[K")
                self.stream.flush()
        elif self.done * 10 >= self._next_tenth * self.total:
            self._next_tenth = self.done * 10 // self.total + 1
            self.stream.write(self._line(now, note) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
            self.tty = False

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *_) -> None:
        self.close()

    def _line(self, now: float, note: str) -> str:
        elapsed = now - self.t0
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        unit = f" {self.unit}" if self.unit else ""
        line = (f"{self.label}: {self.done}/{self.total}{unit} ({100 * self.done / self.total:.0f} %), "
                f"{elapsed:.0f} s, about {eta:.0f} s left")
        return f"{line} | {note}" if note else line
