"""Progress on stderr for long work: percent, recording time done and speed against real time."""

from __future__ import annotations

import sys
import time


class Progress:
    """Call :meth:`update` often; it redraws at most every ``interval`` seconds."""

    def __init__(self, label: str, total_s: float, *, quiet: bool = False, interval: float = 0.5,
                 stream=None):
        self.label, self.total_s, self.quiet, self.interval = label, total_s, quiet, interval
        self.stream = stream or sys.stderr
        self.t_start = time.perf_counter()
        self._last = 0.0
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, fraction: float, *, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.interval:
            return
        self._last = now
        wall = now - self.t_start
        done = fraction * self.total_s
        speed = done / wall if wall > 0 else 0.0
        line = f"{self.label}: {100 * fraction:5.1f}%  {done:8.2f}/{self.total_s:.2f} s  {speed:6.1f}x real time"
        self.stream.write(("\r" + line) if self._tty else (line + "\n"))
        self.stream.flush()

    def done(self) -> None:
        if self.quiet:
            return
        self.update(1.0, force=True)
        if self._tty:
            self.stream.write("\n")
        self.stream.flush()
