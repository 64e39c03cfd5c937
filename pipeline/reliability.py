"""What ``replay`` does about damaged input and interruptions (see docs/reliability.md).

- :class:`Problems`: every :class:`~pipeline.diagnostics.Diagnostic` becomes one stderr line and
  one ``/diagnostics`` message in each sink that has ``write_diagnostic``.
- :func:`trusted_stages`: a stage reading several recording channels at different rates cannot
  be fed (its inputs are aligned sample by sample), so its whole chain is left out, reported as
  ``rate_mismatch``; the other chains run.
- :func:`checked_topics`: the analog inputs of the chains (tachometers, probe codes) get the
  sample-quality checks of :mod:`pipeline.quality`; the once-per-revolution TTL (flat by nature)
  does not.
- :class:`StopOnInterrupt`: Ctrl-C (SIGINT) stops the replay between two chunks, so that the
  results file is finished cleanly; a second Ctrl-C interrupts at once.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import Iterable

from .chains import analog_channels, named_channels
from .diagnostics import Diagnostic
from .errors import UserError
from .mcap_source import McapSource, RecordingError
from .proto import SAMPLE_CHUNK
from .rig import Rig
from .stage import Stage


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
        self.early: list[Diagnostic] = []   # found before the sinks exist
        self.count = 0

    def report(self, d: Diagnostic) -> None:
        self.count += 1
        print(d.line(self.origin_ns), file=self.stream or sys.stderr, flush=True)
        for s in self.sinks:
            s.write_diagnostic(d, self.origin_ns)


def chains_of(stages: list[Stage]) -> list[list[Stage]]:
    """Stages grouped into chains: connected through the signals they produce and read."""
    parent = list(range(len(stages)))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    producer = {o: k for k, st in enumerate(stages) for o in st.outputs}
    for k, st in enumerate(stages):
        for name in st.inputs:
            if name in producer:
                parent[root(k)] = root(producer[name])
    groups: dict[int, list[Stage]] = {}
    for k, st in enumerate(stages):
        groups.setdefault(root(k), []).append(st)
    return list(groups.values())


def trusted_stages(stages: list[Stage], source: McapSource, problems: Problems) -> list[Stage]:
    """The stages of every chain whose multi-input stages read channels of one rate."""
    produced = {o for st in stages for o in st.outputs}
    needed = {n for st in stages for n in st.inputs if n not in produced}
    rates = source.rates(needed)
    keep: list[Stage] = []
    dropped: list[str] = []
    for chain in chains_of(stages):
        bad = None
        for st in chain:
            r = {n: rates[n] for n in st.inputs if n not in produced and n in rates}
            if len(r) > 1 and len(set(r.values())) > 1:
                bad = r
                break
        if bad is None:
            keep += chain
            continue
        what = ", ".join(f"{n} at {v:g} Hz" for n, v in bad.items())
        outputs = sorted(o for st in chain for o in st.outputs)
        line = (f"inputs of one chain disagree in rate ({what}): the chain is not run "
                f"({len(outputs)} outputs missing, e.g. {outputs[0]})")
        dropped.append(line)
        problems.early.append(Diagnostic("rate_mismatch", ", ".join(bad), source.origin_ns or 0, line))
    if stages and not keep:
        raise UserError(f"{source.path}: nothing to replay: {'; '.join(dropped)}")
    return keep


def check_rig_topics(rig: Rig, source: McapSource) -> None:
    """Every channel the rig names must be in the recording (a clear error before any work)."""
    named = named_channels(rig)
    missing = [f"{t} ({key})" for key, t in named if t not in source.available]
    if missing:
        have = ", ".join(sorted(source.available)) or "none"
        raise RecordingError(f"{source.path}: no channel {', '.join(missing)} named by the rig "
                             f"(it has: {have})")
    wrong = [(key, t) for key, t in named if source.available[t] != SAMPLE_CHUNK]
    if wrong:
        key, t = wrong[0]
        raise RecordingError(f"{source.path}: channel {t} ({key}) has schema "
                             f"{source.available[t]!r}, expected {SAMPLE_CHUNK}")


def checked_topics(rig: Rig, source_signals: Iterable[str]) -> list[str]:
    """The recording channels that get the sample-quality checks: tachometers and probe codes."""
    analog = analog_channels(rig)
    return [t for t in source_signals if t in analog]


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


__all__ = ["Problems", "ReplayInterrupted", "StopOnInterrupt", "chains_of", "check_rig_topics",
           "checked_topics",
           "trusted_stages"]
