"""Composition: a pipeline wires stages by signal name.

Source chunks go in with :meth:`Pipeline.push`; every chunk a stage produces is routed to the
stages that read its signal (fan-out) and handed to every sink, so sinks see every intermediate
signal without the stages knowing about them. Stages of several sample inputs are fed through an
:class:`Aligner`, which releases only the index range that all inputs cover.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Iterable, Protocol

import numpy as np

from .chunk import Chunk, EventChunk
from .diagnostics import Diagnostic
from .stage import Item, Stage


class Sink(Protocol):
    def write(self, item: Item) -> None: ...
    def close(self) -> None: ...


#: an input sample whose partners have not come within this much recording never gets one
MAX_LAG_S = 10.0


class PipelineError(ValueError):
    """The stages do not wire up: a duplicated output or a cycle."""


class Aligner:
    """Buffers several sample inputs and releases equal-length chunks on a common index range.

    Samples that have no partner on every input (one sensor starts earlier, or a gap in one
    input) are dropped; nothing is interpolated. Sources deliver in time order, so a sample
    whose partners have not come within ``max_lag_s`` of recording never gets one (that input
    stopped, or has a long gap): it is dropped then, which bounds the memory held.
    """

    def __init__(self, names: tuple[str, ...], max_lag_s: float = MAX_LAG_S):
        self.names = names
        self.max_lag_s = max_lag_s
        self.pending: dict[str, deque[Chunk]] = {n: deque() for n in names}

    def push(self, chunk: Chunk) -> list[tuple[Chunk, ...]]:
        if isinstance(chunk, EventChunk):
            raise PipelineError(f"{chunk.signal}: a stage of several inputs takes sample signals only")
        if len(chunk):
            self.pending[chunk.signal].append(chunk)
        out = []
        while all(self.pending.values()):
            heads = [self.pending[n][0] for n in self.names]
            rates = {c.rate_hz for c in heads}
            if len(rates) > 1:
                raise PipelineError(f"inputs {self.names} have different rates {sorted(rates)}")
            lo = max(c.start for c in heads)
            hi = min(c.stop for c in heads)
            if hi <= lo:  # some head lies wholly before the others: drop it
                for n in self.names:
                    if self.pending[n][0].stop <= lo:
                        self.pending[n].popleft()
                continue
            out.append(tuple(c.slice(lo, hi) for c in heads))
            for n, c in zip(self.names, heads):
                if c.stop == hi:
                    self.pending[n].popleft()
                else:
                    self.pending[n][0] = c.slice(hi, c.stop)
        if len(chunk):
            q = self.pending[chunk.signal]
            horizon = chunk.stop - int(self.max_lag_s * chunk.rate_hz)
            while q and q[0].stop <= horizon:
                q.popleft()
        return out


class Pipeline:
    """Stages wired by signal name, run in dependency order.

    A stage may return :class:`~pipeline.diagnostics.Diagnostic` items among its chunks (a chain
    that cannot measure says so): they go to ``on_diagnostic`` (``replay`` prints them and writes
    them to ``/diagnostics``), or are kept in :attr:`diagnostics` when there is none.
    """

    def __init__(self, stages: Iterable[Stage], sinks: Iterable[Sink] = (),
                 on_diagnostic: Callable[[Diagnostic], None] | None = None):
        self.stages = _in_dependency_order(list(stages))
        self.sinks = list(sinks)
        self.on_diagnostic = on_diagnostic
        self.diagnostics: list[Diagnostic] = []
        self._readers: dict[str, list[int]] = {}
        for k, st in enumerate(self.stages):
            for name in st.inputs:
                self._readers.setdefault(name, []).append(k)
        self._aligners = {k: Aligner(st.inputs) for k, st in enumerate(self.stages)
                          if len(st.inputs) > 1}
        self.source_signals = _sources(self.stages)

    @property
    def signals(self) -> tuple[str, ...]:
        """Every signal the stages produce."""
        return tuple(o for st in self.stages for o in st.outputs)

    def push(self, item: Item, *, to_sinks: bool = False) -> list[Item]:
        """Feed a source chunk; return every chunk the stages produced from it."""
        produced: list[Item] = []
        self._route(item, produced, to_sinks)
        return produced

    def finish(self) -> list[Item]:
        """Flush the stages in dependency order; return what they still emit."""
        produced: list[Item] = []
        for st in self.stages:
            for item in st.finish():
                if not isinstance(item, Diagnostic):
                    produced.append(item)
                self._route(item, produced, True)
        return produced

    def run(self, source: Iterable[Item], *, raw_to_sinks: bool = False) -> None:
        """Push every chunk of ``source``, finish, and close the sinks."""
        try:
            for item in source:
                self.push(item, to_sinks=raw_to_sinks)
            self.finish()
        finally:
            for sink in self.sinks:
                sink.close()

    def _route(self, item: Item, produced: list[Item], to_sinks: bool) -> None:
        if isinstance(item, Diagnostic):
            if self.on_diagnostic is not None:
                self.on_diagnostic(item)
            else:
                self.diagnostics.append(item)
            return
        if to_sinks:
            for sink in self.sinks:
                sink.write(item)
        for k in self._readers.get(item.signal, ()):
            st = self.stages[k]
            if k in self._aligners:
                batches = self._aligners[k].push(item)
            else:
                batches = [(item,)]
            for batch in batches:
                for out in st.process(*batch):
                    if not isinstance(out, Diagnostic):
                        produced.append(out)
                    self._route(out, produced, True)


def source_signals(stages: Iterable[Stage]) -> tuple[str, ...]:
    """The signals the stages read that none of them produces (the source's), in the order a
    :class:`Pipeline` of them first reads them."""
    return _sources(_in_dependency_order(list(stages)))


def _sources(ordered: list[Stage]) -> tuple[str, ...]:
    produced = {o for st in ordered for o in st.outputs}
    return tuple(dict.fromkeys(n for st in ordered for n in st.inputs if n not in produced))


def _in_dependency_order(stages: list[Stage]) -> list[Stage]:
    producer: dict[str, int] = {}
    for k, st in enumerate(stages):
        for o in st.outputs:
            if o in producer:
                raise PipelineError(f"signal {o} is produced by both {stages[producer[o]]} and {st}")
            producer[o] = k
    order: list[int] = []
    state = [0] * len(stages)  # 0 new, 1 visiting, 2 done

    def visit(k: int) -> None:
        if state[k] == 2:
            return
        if state[k] == 1:
            raise PipelineError(f"stages form a cycle through {stages[k]}")
        state[k] = 1
        for name in stages[k].inputs:
            if name in producer:
                visit(producer[name])
        state[k] = 2
        order.append(k)

    for k in range(len(stages)):
        visit(k)
    return [stages[k] for k in order]


def collect(items: Iterable[Item]) -> dict[str, np.ndarray]:
    """Concatenate the samples of each signal (handy in tests and scripts)."""
    out: dict[str, list[np.ndarray]] = {}
    for it in items:
        if isinstance(it, Chunk):
            out.setdefault(it.signal, []).append(it.samples)
    return {k: np.concatenate(v) for k, v in out.items()}
