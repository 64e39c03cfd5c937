"""Regression on stored recordings: replay each one and summarise its result topics.

A summary is a plain dictionary (picklable, the same whichever process made it) holding, per
result topic, statistics (count, mean, std, min, max, percentiles) and a decimated trace
(bucket means over time); per-blade means and stds for blade-passage topics. Replays run
serially, in local processes (``jobs``) or as one Dask task per recording (``dask``).
:mod:`pipeline.regress_expect` stores and compares summaries; :mod:`pipeline.regress_report`
plots them.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from .chunk import NS_PER_S, Chunk, EventChunk
from .fanout import fan_out, find_recordings
from .mcap_source import McapSource
from .plan import plan_replay
from .replay import replay

#: the result topics of the contract (DESIGN.md), compared by default
TORQUE_TOPICS = ("/torque/speed", "/torque/twist", "/torque/frequency", "/torque/stiffness",
                 "/torque/torque")
PASSAGES_TOPIC = re.compile(r"/clearance/[^/]+/passages")
CONTRACT_PATTERNS = (*TORQUE_TOPICS, "/clearance/*/passages")
PERCENTILES = (1, 5, 25, 50, 75, 95, 99)
#: value columns of event topics, the first present one is the main (traced, per blade)
EVENT_COLUMNS = ("clearance_mm", "delta_code", "code_blade", "code_gap")
TRACE_POINTS = 200


def is_contract_topic(topic: str) -> bool:
    return topic in TORQUE_TOPICS or PASSAGES_TOPIC.fullmatch(topic) is not None


def expected_path(recording: Path) -> Path:
    """``NAME.mcap`` -> ``NAME.expected.toml`` beside it."""
    return recording.with_name(recording.name[:-len(".mcap")] + ".expected.toml")


def summarize(recording: str | Path, intermediates: bool = False,
              trace_points: int = TRACE_POINTS) -> dict:
    """Replay ``recording`` and summarise its result topics (all of them with ``intermediates``)."""
    rec = Path(recording)
    plan = plan_replay(rec)
    with tempfile.TemporaryDirectory(prefix="rotorscope-regress-") as tmp:
        out = Path(tmp) / "results.mcap"
        replay(plan, out=out, quiet=True, topics=None if intermediates else CONTRACT_PATTERNS,
               command="rotorscope regress")
        topics = summarize_results(out, plan.origin_ns, trace_points)
    return {"recording": rec.name, "intermediates": intermediates, "trace_points": trace_points,
            "topics": topics}


def summarize_results(results: str | Path, origin_ns: int, trace_points: int = TRACE_POINTS) -> dict:
    """Summaries of every topic of a results MCAP; times in s from ``origin_ns``."""
    samples: dict[str, list[Chunk]] = {}
    events: dict[str, list[EventChunk]] = {}
    for item in McapSource(results):
        if isinstance(item, EventChunk):
            events.setdefault(item.signal, []).append(item)
        elif len(item):
            samples.setdefault(item.signal, []).append(item)
    out = {t: _sample_summary(cs, origin_ns, trace_points) for t, cs in samples.items()}
    out.update({t: _event_summary(es, origin_ns, trace_points) for t, es in events.items()})
    return dict(sorted(out.items()))


def _stats(x: np.ndarray) -> dict:
    f = x[np.isfinite(x)]
    d: dict = {"nonfinite": int(len(x) - len(f))}
    if len(f):
        d.update(mean=float(np.mean(f)), std=float(np.std(f)), min=float(np.min(f)),
                 max=float(np.max(f)))
        d.update({f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(f, PERCENTILES))})
    else:
        d.update(dict.fromkeys(["mean", "std", "min", "max", *(f"p{q}" for q in PERCENTILES)],
                               float("nan")))
    return d


def _bucket_means(pos: np.ndarray, x: np.ndarray, span: int, n: int) -> list[float]:
    """Means of the finite ``x`` in ``n`` equal buckets of ``pos`` in [0, span); NaN if empty."""
    n = max(1, min(n, span))
    b = (pos * n) // span
    ok = np.isfinite(x)
    sums = np.bincount(b[ok], weights=x[ok], minlength=n)
    counts = np.bincount(b[ok], minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (sums / counts).tolist()


def _sample_summary(chunks: list[Chunk], origin_ns: int, n: int) -> dict:
    x = np.concatenate([c.samples for c in chunks]).astype(np.float64)
    lo, hi = chunks[0].start, chunks[-1].stop
    pos = np.concatenate([np.arange(c.start - lo, c.stop - lo, dtype=np.int64) for c in chunks])
    first = chunks[0]
    return {"kind": "samples", "unit": first.unit, "rate_hz": float(first.rate_hz),
            "start_s": (first.t0_ns - origin_ns) / NS_PER_S, "duration_s": (hi - lo) / first.rate_hz,
            "count": int(len(x)), **_stats(x), "trace": _bucket_means(pos, x, hi - lo, n)}


def _event_summary(chunks: list[EventChunk], origin_ns: int, n: int) -> dict:
    cols = {k: np.concatenate([c.fields[k] for c in chunks]) for k in chunks[0].fields}
    t = cols["t_ns"].astype(np.int64)
    d: dict = {"kind": "events", "count": int(len(t))}
    if not len(t):
        return d
    lo, hi = int(t.min()), int(t.max()) + 1
    d.update(start_s=(lo - origin_ns) / NS_PER_S, duration_s=(hi - 1 - lo) / NS_PER_S)
    present = [c for c in EVENT_COLUMNS if c in cols and len(cols[c])]
    for k, name in enumerate(present):
        x = cols[name].astype(np.float64)
        d[name] = _stats(x)
        if k == 0:
            d[name]["trace"] = _bucket_means(t - lo, x, hi - lo, min(n, len(t)))
    if present and "blade" in cols:
        d["per_blade"] = _per_blade(cols["blade"], cols[present[0]].astype(np.float64), present[0])
    return d


def _per_blade(blade: np.ndarray, x: np.ndarray, column: str) -> dict:
    ids = np.unique(blade)
    means, stds, counts = [], [], []
    for b in ids:
        v = x[(blade == b) & np.isfinite(x)]
        counts.append(int(np.sum(blade == b)))
        means.append(float(np.mean(v)) if len(v) else float("nan"))
        stds.append(float(np.std(v)) if len(v) else float("nan"))
    return {"column": column, "blade": ids.astype(int).tolist(), "count": counts,
            "mean": means, "std": stds}


def summarize_all(recordings: list[Path], *, intermediates: bool = False,
                  trace_points: list[int] | None = None, jobs: int = 1, dask: str | None = None,
                  on_done: Callable[[int, dict], None] | None = None) -> list[dict]:
    """Summaries of ``recordings`` in order: serially, on ``jobs`` processes or on a Dask cluster
    at address ``dask`` (one task per recording; the paths must be visible to its workers);
    ``on_done(index, summary)`` as each is made (:func:`pipeline.fanout.fan_out`)."""
    paths = [str(Path(r).resolve()) for r in recordings]
    points = trace_points or [TRACE_POINTS] * len(paths)
    calls = [(p, intermediates, n) for p, n in zip(paths, points)]
    return fan_out(summarize, calls, jobs=jobs, dask=dask, on_done=on_done)


__all__ = ["CONTRACT_PATTERNS", "TORQUE_TOPICS", "expected_path", "find_recordings",
           "is_contract_topic", "summarize", "summarize_all", "summarize_results"]
