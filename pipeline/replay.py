"""Replay: run every chain a rig describes over a recording, into sinks.

The same composition as ``rotorscope replay``, as a function for scripts, ``regress`` and the
benchmarks.
"""

from __future__ import annotations

import fnmatch
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from .chains import build_stages
from .errors import UserError
from .follow import FollowSource, paced
from .graph import Pipeline, Sink
from .mcap_sink import McapSink
from .chunk import NS_PER_S
from .mcap_source import McapSource, RecordingError
from .reliability import (Problems, ReplayInterrupted, StopOnInterrupt, check_rig_topics, checked_topics,
                          trusted_stages)
from .progress import Progress
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK
from .rig import Rig, load_rig, parse_rig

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


def recording_rig(source: McapSource, rig_path: str | Path | None) -> Rig:
    """``--rig FILE`` if given, else the recording's ``rig.toml`` attachment."""
    if rig_path is not None:
        return load_rig(rig_path)
    if source.rig_text is None:
        raise UserError(f"{source.path}: has no rig.toml attachment; give one with --rig FILE")
    return parse_rig(source.rig_text, f"{source.path}:rig.toml")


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


def replay(recording: str | Path, *, rig: Rig | str | Path | None = None,
           out: str | Path | None = None, sinks: Iterable[Sink] = (), start_s: float | None = None,
           end_s: float | None = None, chunk_ms: float | None = DEFAULT_CHUNK_MS, raw: bool = False,
           topics: Iterable[str] | None = None, command: str | None = None, quiet: bool = True,
           compression: str = "lz4", raw_sinks: Iterable[Sink] = (), realtime: bool = False,
           follow: bool = False, follow_timeout_s: float = 10.0) -> ReplayStats:
    """Replay ``recording`` through its chains; write results to ``out`` and ``sinks``.

    ``raw_sinks`` also receive the raw input signals (the rerun sink); ``realtime`` paces the
    replay at recording speed; ``follow`` reads a recording that is still being written
    (:class:`pipeline.follow.FollowSource`, until its footer or ``follow_timeout_s`` idle).
    """
    if follow and (start_s is not None or end_s is not None):
        raise UserError("a followed recording is read whole: no --start/--end with --follow")
    probe = McapSource(recording)
    if probe.origin_ns is None:
        raise RecordingError(f"{recording}: no message could be read")
    if not isinstance(rig, Rig):
        rig = recording_rig(probe, rig)
    check_rig_topics(rig, probe)
    problems = Problems(probe.origin_ns)
    stages = trusted_stages(build_stages(rig), probe, problems)
    all_sinks: list[Sink] = []
    mcap_sink = None
    if out is not None:
        mcap_sink = McapSink(out, rig_text=rig.text, command=command, source=str(recording),
                             compression=compression)
        all_sinks.append(mcap_sink)
        problems.sinks.append(mcap_sink)
    all_sinks += list(sinks)
    raw_sinks = list(raw_sinks)
    problems.sinks += [s for s in [*sinks, *raw_sinks] if hasattr(s, "write_diagnostic")]
    if topics:
        all_sinks = [TopicFilter(s, topics) for s in all_sinks]
        raw_sinks = [TopicFilter(s, topics) for s in raw_sinks]
    pipe = Pipeline(stages, all_sinks + raw_sinks, on_diagnostic=problems.report)
    chain_inputs, inputs = set(pipe.source_signals), pipe.source_signals
    if raw_sinks:  # they also get the recording's other signals (a simulator's truth)
        inputs = tuple(dict.fromkeys([*inputs, *(t for t, s in probe.available.items()
                                                 if s in (SAMPLE_CHUNK, BLADE_PASSAGES))]))
    stop = StopOnInterrupt()
    if follow:
        source = FollowSource(recording, topics=inputs, chunk_ms=chunk_ms,
                              on_problem=problems.report, timeout_s=follow_timeout_s,
                              quality=checked_topics(rig, pipe.source_signals),
                              stop=lambda: stop.requested)
    else:
        source = McapSource(recording, topics=inputs, start_s=start_s, end_s=end_s,
                            chunk_ms=chunk_ms, on_problem=problems.report,
                            quality=checked_topics(rig, pipe.source_signals))
    lo = start_s or 0.0
    hi = probe.duration_s if end_s is None else min(end_s, probe.duration_s)
    progress = Progress(f"replay {Path(recording).name}", max(0.0, hi - lo), quiet=quiet)
    t0 = time.perf_counter()
    n_in = 0
    for d in problems.early:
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
        raise ReplayInterrupted((done - probe.origin_ns) / NS_PER_S if done is not None else 0.0)
    progress.done()
    if follow:
        hi = source.duration_s
    return ReplayStats(max(0.0, hi - lo), time.perf_counter() - t0, n_in)
