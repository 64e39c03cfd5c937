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
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from .chunk import NS_PER_S
from .errors import UserError
from .follow import FOLLOW_TIMEOUT_S, FollowSource, paced
from .graph import Pipeline, Sink
from .mcap_sink import McapSink
from .mcap_source import McapSource
from .plan import ReplayPlan, plan_replay
from .progress import Progress
from .reliability import Problems, ReplayInterrupted, StopOnInterrupt
from .rig import Rig

#: processing chunk: larger amortises the per-chunk Python work (100 ms: 73x, 250 ms: 95x real
#: time on a 20 s torque recording), smaller lowers the latency of live viewing; results are equal
DEFAULT_CHUNK_MS = 250.0


@dataclass
class ReplayStats:
    recording_s: float
    wall_s: float
    samples_in: int

    @property
    def realtime_factor(self) -> float:
        return self.recording_s / self.wall_s if self.wall_s > 0 else float("inf")


class TopicFilter:
    """A sink wrapper passing only the topics that match one of the glob patterns."""

    def __init__(self, sink: Sink, patterns: Iterable[str]):
        self.sink, self.patterns = sink, list(patterns)
        self._seen: dict[str, bool] = {}

    def write(self, item) -> None:
        ok = self._seen.get(item.signal)
        if ok is None:
            ok = self._seen[item.signal] = any(fnmatch.fnmatchcase(item.signal, p) for p in self.patterns)
        if ok:
            self.sink.write(item)

    def close(self) -> None:
        self.sink.close()


def replay(recording: str | Path | ReplayPlan, *, rig: Rig | str | Path | None = None,
           out: str | Path | None = None, sinks: Iterable[Sink] = (), start_s: float | None = None,
           end_s: float | None = None, chunk_ms: float | None = DEFAULT_CHUNK_MS, raw: bool = False,
           topics: Iterable[str] | None = None, command: str | None = None, quiet: bool = True,
           compression: str = "lz4", raw_sinks: Iterable[Sink] = (), realtime: bool = False,
           follow: bool = False, follow_timeout_s: float = FOLLOW_TIMEOUT_S) -> ReplayStats:
    """Replay a recording through its chains; write results to ``out`` and ``sinks``.

    ``recording`` is a :class:`~pipeline.plan.ReplayPlan`, or a recording's path, planned here
    with ``rig`` (:func:`pipeline.plan.plan_replay`). ``raw_sinks`` also receive the raw input
    signals and the recording's other signals (the rerun sink); ``realtime`` paces the replay
    at recording speed; ``follow`` reads a recording that is still being written
    (:class:`pipeline.follow.FollowSource`, until its footer or ``follow_timeout_s`` idle).
    """
    if follow and (start_s is not None or end_s is not None):
        raise UserError("a followed recording is read whole: no --start/--end with --follow")
    plan = recording if isinstance(recording, ReplayPlan) else plan_replay(recording, rig)
    problems = Problems(plan.origin_ns)
    all_sinks: list[Sink] = []
    mcap_sink = None
    if out is not None:
        mcap_sink = McapSink(out, rig_text=plan.rig.text, command=command, source=str(plan.recording),
                             compression=compression)
        all_sinks.append(mcap_sink)
        problems.sinks.append(mcap_sink)
    all_sinks += list(sinks)
    raw_sinks = list(raw_sinks)
    problems.sinks += [s for s in [*sinks, *raw_sinks] if hasattr(s, "write_diagnostic")]
    if topics:
        all_sinks = [TopicFilter(s, topics) for s in all_sinks]
        raw_sinks = [TopicFilter(s, topics) for s in raw_sinks]
    pipe = Pipeline(plan.stages(), all_sinks + raw_sinks, on_diagnostic=problems.report)
    chain_inputs = set(plan.inputs)
    inputs = plan.inputs + plan.others if raw_sinks else plan.inputs  # a simulator's truth, too
    stop = StopOnInterrupt()
    if follow:
        source = FollowSource(plan.recording, topics=inputs, chunk_ms=chunk_ms,
                              on_problem=problems.report, timeout_s=follow_timeout_s,
                              quality=plan.checked, stop=lambda: stop.requested)
    else:
        source = McapSource(plan.recording, topics=inputs, start_s=start_s, end_s=end_s,
                            chunk_ms=chunk_ms, on_problem=problems.report, quality=plan.checked)
    lo = start_s or 0.0
    hi = plan.duration_s if end_s is None else min(end_s, plan.duration_s)
    progress = Progress(f"replay {plan.recording.name}", max(0.0, hi - lo), quiet=quiet)
    t0 = time.perf_counter()
    n_in = 0
    for d in plan.diagnostics:
        problems.report(d)
    with stop:
        try:
            for item in paced(source) if realtime else source:
                if item.signal in chain_inputs:
                    n_in += len(item)
                    pipe.push(item, to_sinks=raw)
                if not raw or item.signal not in chain_inputs:
                    for s in raw_sinks:
                        s.write(item)
                progress.update(source.progress())
                if stop.requested:
                    break
            else:
                pipe.finish()
        finally:
            for s in pipe.sinks:
                s.close()
    if stop.requested:
        done = mcap_sink.complete_ns() if mcap_sink is not None else source.position_ns
        raise ReplayInterrupted((done - plan.origin_ns) / NS_PER_S if done is not None else 0.0)
    progress.done()
    if follow:
        hi = source.duration_s
    return ReplayStats(max(0.0, hi - lo), time.perf_counter() - t0, n_in)
