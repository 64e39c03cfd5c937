"""Replay: run the chains of a :class:`~pipeline.plan.ReplayPlan` over its recording, into sinks.

The same composition as ``rotorscope replay``, as a function for scripts, ``regress`` and the
benchmarks. The plan (:mod:`pipeline.plan`) has resolved the rig against the recording; here
its stages are wired (:class:`pipeline.graph.Pipeline`), fed from a source that reads the
plan's channels with its sample checks, and their outputs written to the sinks. What replay does
about damage and interruptions: :mod:`pipeline.reliability`.
"""

from __future__ import annotations

import fnmatch
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, TextIO

from .chunk import NS_PER_S
from .diagnostics import DIAGNOSTICS_TOPIC
from .errors import UserError
from .follow import FollowSource, paced
from .graph import Pipeline, Sink
from .mcap_sink import McapSink
from .mcap_source import McapSource, RecordingError
from .plan import ReplayPlan, plan_replay
from .progress import Progress
from .reliability import Problems, ReplayInterrupted, StopOnInterrupt
from .replay_options import DEFAULT_CHUNK_MS, FOLLOW_TIMEOUT_S
from .rig import Rig
from .threads import ReadAhead, SinkThread, available_cores



@dataclass
class ReplayStats:
    recording_s: float
    wall_s: float
    samples_in: int
    problems: Counter = field(default_factory=Counter)   # diagnostics by kind
    summary: list[str] = field(default_factory=list)     # the chains' lines (ChainSpec.summary)

    @property
    def realtime_factor(self) -> float:
        return self.recording_s / self.wall_s if self.wall_s > 0 else float("inf")


def matches(topic: str, patterns: Iterable[str]) -> bool:
    """Whether ``topic`` matches one of the glob ``patterns``."""
    return any(fnmatch.fnmatchcase(topic, p) for p in patterns)


class TopicFilter:
    """A sink wrapper passing only the topics that match one of the glob patterns."""

    def __init__(self, sink: Sink, patterns: Iterable[str]):
        self.sink, self.patterns = sink, list(patterns)
        self._seen: dict[str, bool] = {}

    def write(self, item) -> None:
        ok = self._seen.get(item.signal)
        if ok is None:
            ok = self._seen[item.signal] = matches(item.signal, self.patterns)
        if ok:
            self.sink.write(item)

    def close(self) -> None:
        self.sink.close()


def written_topics(plan: ReplayPlan, stages: list, raw: bool) -> list[str]:
    """The topics a replay of ``plan`` writes (its stages' outputs, the raw inputs with ``raw``,
    and ``/diagnostics``)."""
    out = [o for st in stages for o in st.outputs]
    return out + (list(plan.inputs) if raw else []) + [DIAGNOSTICS_TOPIC]


def check_request(plan: ReplayPlan, start_s: float | None, end_s: float | None,
                  topics: Iterable[str] | None, written: list[str], *, each: bool = False) -> None:
    """What cannot give any result, as a one-line error before anything is written: a
    ``--start`` at or after the recording's end, ``--topics`` patterns that match nothing this
    replay writes (``each``: any pattern that matches nothing, a typo)."""
    if start_s is not None and plan.duration_s is not None:
        _check_start(plan, start_s, plan.duration_s)
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise UserError(f"--end {end_s:g} is not after --start {start_s:g}")
    patterns = list(topics or ())
    unmatched = [p for p in patterns if not any(fnmatch.fnmatchcase(t, p) for t in written)]
    if unmatched and (each or len(unmatched) == len(patterns)):
        raise UserError(f"--topics {' '.join(unmatched)}: matches no topic this replay writes "
                        f"(it writes: {', '.join(written)})")


def _check_start(plan: ReplayPlan, start_s: float, duration_s: float) -> None:
    if start_s >= duration_s:
        raise UserError(f"--start {start_s:g} s is not before the end of {plan.recording.name} "
                        f"({duration_s:.3f} s)")


def default_chunk_ms(plan: ReplayPlan, *, watched: bool = False) -> float:
    """The processing chunk when none is asked for: the shortest of the chains' own
    (``ChainSpec.chunk_ms``); :data:`DEFAULT_CHUNK_MS` when someone watches (``--realtime``,
    ``--follow``) or no chain runs."""
    if watched or not plan.chains:
        return DEFAULT_CHUNK_MS
    return min(chain.spec.chunk_ms for chain in plan.chains)


def replay(recording: str | Path | ReplayPlan, *, rig: Rig | str | Path | None = None,
           out: str | Path | None = None, sinks: Iterable[Sink] = (), start_s: float | None = None,
           end_s: float | None = None, chunk_ms: float | None = None, raw: bool = False,
           topics: Iterable[str] | None = None, command: str | None = None, quiet: bool = True,
           compression: str = "lz4", raw_sinks: Iterable[Sink] = (), realtime: bool = False,
           follow: bool = False, follow_timeout_s: float = FOLLOW_TIMEOUT_S,
           stderr: TextIO | None = None, threads: int | None = None) -> ReplayStats:
    """Replay a recording through its chains; write results to ``out`` and ``sinks``.

    ``recording`` is a :class:`~pipeline.plan.ReplayPlan`, or a recording's path, planned here
    with ``rig`` (:func:`pipeline.plan.plan_replay`). ``raw_sinks`` also receive the raw input
    signals and the recording's other signals (the rerun sink); ``realtime`` paces the replay
    at recording speed; ``chunk_ms`` is the processing chunk (default :func:`default_chunk_ms`);
    ``follow`` reads a recording that is still being written
    (:class:`pipeline.follow.FollowSource`, until its footer or ``follow_timeout_s`` idle).
    Diagnostics go to ``stderr`` (default ``sys.stderr``) and to ``/diagnostics``. A signal
    stops the replay between two chunks with the results finished
    (:class:`~pipeline.reliability.ReplayInterrupted`); a recording of which no sample of the
    chains' inputs could be read is a :class:`~pipeline.mcap_source.RecordingError`, after the
    results (with their ``/diagnostics``) are finished, as is a ``start_s`` past the end of a
    summary-less recording (whose end the planning did not read to). ``threads`` (default: the cores
    available) of 2 or more read the recording ahead and write the results behind the chains,
    each in a thread of its own (:mod:`pipeline.threads`; the same results, byte for byte).
    """
    if follow and (start_s is not None or end_s is not None):
        raise UserError("a followed recording is read whole: no --start/--end with --follow")
    plan = recording if isinstance(recording, ReplayPlan) else plan_replay(recording, rig)
    if chunk_ms is None:
        chunk_ms = default_chunk_ms(plan, watched=realtime or follow)
    built = [(chain, chain.build()) for chain in plan.chains]
    stages = [st for _, chain_stages in built for st in chain_stages]
    written = written_topics(plan, stages, raw)
    check_request(plan, None if follow else start_s, end_s, topics, written)
    problems = Problems(plan.origin_ns, stream=stderr)
    inputs = plan.inputs + plan.others if raw_sinks else plan.inputs  # a simulator's truth, too
    stop = StopOnInterrupt()
    if follow:
        source = FollowSource(plan.recording, topics=inputs, chunk_ms=chunk_ms,
                              on_problem=problems.report, timeout_s=follow_timeout_s,
                              quality=plan.checked, stop=lambda: stop.requested)
    else:
        source = McapSource(plan.recording, topics=inputs, start_s=start_s, end_s=end_s,
                            chunk_ms=chunk_ms, on_problem=problems.report, quality=plan.checked,
                            summary=plan.summary)
    pipelined = (available_cores() if threads is None else threads) > 1
    lo = start_s or 0.0
    known = None if follow or plan.duration_s is None else plan.duration_s
    span = None if known is None else max(0.0, (known if end_s is None else min(end_s, known)) - lo)
    progress = Progress(f"replay {plan.recording.name}", span, quiet=quiet)
    t0 = time.perf_counter()
    with stop:   # from the results file's creation on, a signal only asks to stop
        mcap_sink = None
        if out is not None:
            expect = [t for t in written if t != DIAGNOSTICS_TOPIC and (not topics or matches(t, topics))]
            mcap_sink = McapSink(out, rig_text=plan.rig.text, command=command, expect=expect,
                                 source=str(plan.recording), compression=compression,
                                 background=pipelined)
            problems.sinks.append(mcap_sink)
        all_sinks = ([mcap_sink] if mcap_sink else []) + list(sinks)
        raw_sinks = [SinkThread(s) if pipelined else s for s in raw_sinks]   # rerun's logging
        problems.sinks += [s for s in [*sinks, *raw_sinks] if hasattr(s, "write_diagnostic")]
        if topics:
            all_sinks = [TopicFilter(s, topics) for s in all_sinks]
            raw_sinks = [TopicFilter(s, topics) for s in raw_sinks]
        pipe = Pipeline(stages, all_sinks + raw_sinks, on_diagnostic=problems.report)
        n_in = 0
        try:
            for d in plan.diagnostics:
                problems.report(d)
            if not stop.requested:
                source = ReadAhead(source) if pipelined else source
                n_in = _feed(source, pipe, set(plan.inputs), raw, raw_sinks, realtime, progress, stop)
        finally:
            if isinstance(source, ReadAhead):
                source.close()
            for s in pipe.sinks:
                s.close()
    problems.summary()
    if stop.requested:
        done = mcap_sink.complete_ns() if mcap_sink is not None else source.position_ns
        raise ReplayInterrupted((done - plan.origin_ns) / NS_PER_S if done is not None else 0.0,
                                stop.signum)
    if not follow and known is None and start_s is not None:
        _check_start(plan, start_s, source.duration_s)   # now that the end is read
    if plan.inputs and n_in == 0:
        raise RecordingError(f"{plan.recording}: no sample of {', '.join(plan.inputs)} could be "
                             "read (see the problems above, also in the results' /diagnostics)")
    progress.done()
    lo = 0.0 if follow else lo
    hi = source.duration_s if known is None else known
    if end_s is not None and not follow:
        hi = min(end_s, hi)
    lines = [line for chain, st in built if chain.spec.summary for line in chain.spec.summary(st)]
    return ReplayStats(max(0.0, hi - lo), time.perf_counter() - t0, n_in, problems.kinds, lines)


def _feed(source, pipe: Pipeline, chain_inputs: set[str], raw: bool, raw_sinks: list,
          realtime: bool, progress: Progress, stop: StopOnInterrupt) -> int:
    """Push the source through the pipeline (and the raw sinks) until its end or a signal;
    the number of input samples pushed."""
    n_in = 0
    for item in paced(source) if realtime else source:
        if item.signal in chain_inputs:
            n_in += len(item)
            pipe.push(item, to_sinks=raw)
        if not raw or item.signal not in chain_inputs:
            for s in raw_sinks:
                s.write(item)
        progress.update(source.progress(), done_s=source.seconds_read())
        if stop.requested:
            return n_in
    pipe.finish()
    return n_in
