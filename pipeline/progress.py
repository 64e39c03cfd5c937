"""Progress on stderr for long work: percent, recording time done and speed against real time."""

from __future__ import annotations

import sys
import time


class Progress:
    """Call :meth:`update` often; it redraws at most every ``interval`` seconds.

    ``total_s`` is the recording time the work covers; ``None`` when it is not known in advance
    (a recording still being written): the line then shows the time read so far.
    """

    def __init__(self, label: str, total_s: float | None, *, quiet: bool = False,
                 interval: float = 0.5, stream=None):
        self.label, self.total_s, self.quiet, self.interval = label, total_s, quiet, interval
        self.stream = stream or sys.stderr
        self.t_start = time.perf_counter()
        self._last = 0.0
        self._done_s = 0.0
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, fraction: float, *, done_s: float | None = None, force: bool = False) -> None:
        """``fraction`` of ``total_s`` done (``done_s``: the recording time read, when there is
        no total)."""
        if self.total_s is not None:
            self._done_s = fraction * self.total_s
        elif done_s is not None:
            self._done_s = max(self._done_s, done_s)
        if self.quiet:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.interval:
            return
        self._last = now
        wall = now - self.t_start
        speed = self._done_s / wall if wall > 0 else 0.0
        if self.total_s is None:
            where = f"{self._done_s:8.2f} s read"
        else:
            where = f"{100 * fraction:5.1f}%  {self._done_s:8.2f}/{self.total_s:.2f} s"
        line = f"{self.label}: {where}  {speed:6.1f}x real time"
        self.stream.write(("\r" + line) if self._tty else (line + "\n"))
        self.stream.flush()

    def done(self) -> None:
        if self.quiet:
            return
        self.update(1.0, force=True)
        if self._tty:
            self.stream.write("\n")
        self.stream.flush()
