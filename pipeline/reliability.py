"""What ``replay`` does about damaged input and interruptions (see docs/reliability.md).

- :class:`Problems`: every :class:`~pipeline.diagnostics.Diagnostic` becomes one stderr line and
  one ``/diagnostics`` message in each sink that has ``write_diagnostic``.
- :class:`StopOnInterrupt`: Ctrl-C (SIGINT) stops the replay between two chunks, so that the
  results file is finished cleanly; a second Ctrl-C interrupts at once.

Which chains run when their inputs disagree in rate, and which channels get the sample-quality
checks, is decided with the rest of the plan (:mod:`pipeline.plan`).
"""

from __future__ import annotations

import signal
import sys
import threading

from .diagnostics import Diagnostic


class ReplayInterrupted(KeyboardInterrupt):
    """The replay stopped at Ctrl-C; the results are complete up to ``complete_s`` of recording."""

    def __init__(self, complete_s: float):
        super().__init__(complete_s)
        self.complete_s = complete_s


class Problems:
    """Reports diagnostics on stderr and to the sinks that take them."""

    def __init__(self, origin_ns: int | None, stream=None):
        self.origin_ns = origin_ns
        self.stream = stream
        self.sinks: list = []
        self.count = 0

    def report(self, d: Diagnostic) -> None:
        self.count += 1
        print(d.line(self.origin_ns), file=self.stream or sys.stderr, flush=True)
        for s in self.sinks:
            s.write_diagnostic(d, self.origin_ns)


class StopOnInterrupt:
    """While active (main thread only), the first SIGINT sets :attr:`requested`."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> "StopOnInterrupt":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


__all__ = ["Problems", "ReplayInterrupted", "StopOnInterrupt"]
