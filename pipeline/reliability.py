"""What commands do about damaged input and signals (see docs/reliability.md).

- :class:`Problems`: every :class:`~pipeline.diagnostics.Diagnostic` becomes one stderr line and
  one ``/diagnostics`` message in each sink that has ``write_diagnostic``; past
  :data:`LINES_PER_KIND` lines of one kind the rest are counted, and :meth:`Problems.summary`
  says how many (``/diagnostics`` keeps every one).
- :func:`handle_signals`: from the start of a command, SIGINT and SIGTERM raise
  :class:`Interrupted` (a ``KeyboardInterrupt``), which the command line turns into one line.
- :class:`StopOnInterrupt`: while a results file is being written, the first SIGINT or SIGTERM
  only asks the replay to stop between two chunks, so that the file is finished cleanly; a
  second one interrupts at once.

Which chains run when their inputs disagree in rate, and which channels get the sample-quality
checks, is decided with the rest of the plan (:mod:`pipeline.plan`).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections import Counter

from .diagnostics import Diagnostic

#: the signals that stop a command cleanly, with the word the stderr line uses
SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}
#: stderr lines per diagnostic kind; the rest are counted (a recording of 50 000 broken channels
#: must not print 50 000 lines)
LINES_PER_KIND = 20


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (``signum``)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.signum = signum

    @property
    def word(self) -> str:
        return SIGNALS.get(self.signum, "interrupted")

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


class ReplayInterrupted(Interrupted):
    """The replay stopped at a signal; the results are complete up to ``complete_s`` of recording."""

    def __init__(self, complete_s: float, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.complete_s = complete_s


def _raise(signum, frame) -> None:
    raise Interrupted(signum)


def handle_signals() -> None:
    """SIGINT and SIGTERM raise :class:`Interrupted` from now on (main thread only)."""
    if threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, _raise)


class Problems:
    """Reports diagnostics on stderr (at most :data:`LINES_PER_KIND` per kind) and to the sinks."""

    def __init__(self, origin_ns: int | None, stream=None, lines_per_kind: int = LINES_PER_KIND):
        self.origin_ns = origin_ns
        self.stream = stream
        self.lines_per_kind = lines_per_kind
        self.sinks: list = []
        self.count = 0
        self.kinds: Counter[str] = Counter()

    def report(self, d: Diagnostic) -> None:
        self.count += 1
        self.kinds[d.kind] += 1
        if self.kinds[d.kind] <= self.lines_per_kind:
            print(d.line(self.origin_ns), file=self.stream or sys.stderr, flush=True)
        for s in self.sinks:
            s.write_diagnostic(d, self.origin_ns)

    def summary(self) -> None:
        """One line per kind that had more problems than were printed."""
        for kind, n in self.kinds.items():
            if n > self.lines_per_kind:
                print(f"rotorscope: {kind}: {n - self.lines_per_kind} more not shown "
                      f"({n} in all; every one is in /diagnostics)", file=self.stream or sys.stderr)


class StopOnInterrupt:
    """While active (main thread only), the first SIGINT or SIGTERM sets :attr:`requested`
    (and :attr:`signum`); a second one raises :class:`Interrupted`."""

    def __init__(self):
        self.requested = False
        self.signum = signal.SIGINT
        self._previous: dict = {}

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise Interrupted(signum)
        self.requested, self.signum = True, signum

    def __enter__(self) -> "StopOnInterrupt":
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handler) for s in SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)


__all__ = ["Interrupted", "LINES_PER_KIND", "Problems", "ReplayInterrupted", "StopOnInterrupt",
           "handle_signals"]
