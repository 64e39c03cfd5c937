"""Composition: a pipeline wires stages by signal name.

Source chunks go in with :meth:`Pipeline.push`; every chunk a stage produces is routed to the
stages that read its signal (fan-out) and handed to every sink, so sinks see every intermediate
signal without the stages knowing about them. Stages of several sample inputs are fed through an
:class:`Aligner`, which releases only the index range that all inputs cover: once per source
chunk, after everything the chunk gave their inputs has come in.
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

    :meth:`add` takes a chunk, :meth:`release` gives every common range the inputs cover now,
    one chunk per input for each stretch without a gap (pieces that abut are joined), so that a
    stage of several inputs runs once per input chunk however its producers lag one another.
    Samples that have no partner on every input (one sensor starts earlier, or a gap in one
    input) are dropped; nothing is interpolated. Sources deliver in time order, so a sample
    whose partners have not come within ``max_lag_s`` of recording never gets one (that input
    stopped, or has a long gap): it is dropped then, which bounds the memory held.
    """

    def __init__(self, names: tuple[str, ...], max_lag_s: float = MAX_LAG_S):
        self.names = names
        self.max_lag_s = max_lag_s
        self.pending: dict[str, deque[Chunk]] = {n: deque() for n in names}
        self._queues = list(self.pending.values())

    def add(self, chunk: Chunk) -> None:
        """Hold ``chunk`` (of one of the inputs) until :meth:`release`."""
        if isinstance(chunk, EventChunk):
            raise PipelineError(f"{chunk.signal}: a stage of several inputs takes sample signals only")
        if len(chunk):
            self.pending[chunk.signal].append(chunk)

    def push(self, chunk: Chunk) -> list[tuple[Chunk, ...]]:
        """:meth:`add` then :meth:`release`."""
        self.add(chunk)
        return self.release()

    def release(self) -> list[tuple[Chunk, ...]]:
        """The aligned chunks of every range all inputs cover, in time order."""
        out = []
        queues = self._queues
        while all(queues):
            heads = [q[0] for q in queues]
            rates = {c.rate_hz for c in heads}
            if len(rates) > 1:
                raise PipelineError(f"inputs {self.names} have different rates {sorted(rates)}")
            lo = max([c.start for c in heads])
            if min([c.stop for c in heads]) <= lo:   # some head lies wholly before the others: drop it
                for q in queues:
                    if q[0].stop <= lo:
                        q.popleft()
                continue
            hi = min([_run_end(q) for q in queues])
            out.append(tuple([_take(q, lo, hi) for q in queues]))
        for q in queues:   # partners that never came within the lag
            if q:
                horizon = q[-1].stop - int(self.max_lag_s * q[-1].rate_hz)
                while q and q[0].stop <= horizon:
                    q.popleft()
        return out


def _run_end(q: deque[Chunk]) -> int:
    """Where the run of abutting chunks at the head of ``q`` ends."""
    stop = q[0].stop
    for k in range(1, len(q)):
        if q[k].start != stop:
            break
        stop = q[k].stop
    return stop


def _take(q: deque[Chunk], lo: int, hi: int) -> Chunk:
    """Indices ``lo`` to ``hi`` off the head of ``q`` (they abut there) as one chunk."""
    head = q[0]
    if head.start == lo and head.stop == hi:   # the common case: one whole chunk
        return q.popleft()
    parts = []
    while q and q[0].start < hi:
        c = q.popleft()
        if c.stop > hi:
            q.appendleft(c.slice(hi, c.stop))
        parts.append(c.samples[max(lo, c.start) - c.start:min(hi, c.stop) - c.start])
    return head.derive(parts[0] if len(parts) == 1 else np.concatenate(parts), start=lo)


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
        self._waiting: set[int] = set()   # stages of several inputs given chunks not yet released
        self.source_signals = _sources(self.stages)

    @property
    def signals(self) -> tuple[str, ...]:
        """Every signal the stages produce."""
        return tuple(o for st in self.stages for o in st.outputs)

    def push(self, item: Item, *, to_sinks: bool = False) -> list[Item]:
        """Feed a source chunk; return every chunk the stages produced from it."""
        produced: list[Item] = []
        self._route(item, produced, to_sinks)
        self._release(produced)
        return produced

    def finish(self) -> list[Item]:
        """Flush the stages in dependency order; return what they still emit."""
        produced: list[Item] = []
        for st in self.stages:
            for item in st.finish():
                if not isinstance(item, Diagnostic):
                    produced.append(item)
                self._route(item, produced, True)
            self._release(produced)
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
            if k in self._aligners:   # run once all of this source chunk's inputs are in
                self._aligners[k].add(item)
                self._waiting.add(k)
            else:
                self._run(k, (item,), produced)

    def _run(self, k: int, batch: tuple[Item, ...], produced: list[Item]) -> None:
        for out in self.stages[k].process(*batch):
            if not isinstance(out, Diagnostic):
                produced.append(out)
            self._route(out, produced, True)

    def _release(self, produced: list[Item]) -> None:
        """Run the stages of several inputs that were given chunks, in dependency order (what
        they produce reaches only stages after them)."""
        while self._waiting:
            k = min(self._waiting)
            self._waiting.discard(k)
            for batch in self._aligners[k].release():
                self._run(k, batch, produced)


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
