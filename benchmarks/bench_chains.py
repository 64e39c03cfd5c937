"""Whole chains on the shipped demo recordings: with no sink, the MCAP sink, the rerun sink, both;
and the full ``replay`` (MCAP source + chain + MCAP sink) as a user runs it."""

from __future__ import annotations

import tempfile
from pathlib import Path

from pipeline import Pipeline
from pipeline.mcap_sink import McapSink
from pipeline.mcap_source import McapSource
from pipeline.plan import plan_replay
from pipeline.replay import DEFAULT_CHUNK_MS, replay

from .timing import Row, best_time

ROOT = Path(__file__).resolve().parents[1]
BENCH_CHUNK_MS = 100  # ms per chunk of the chain rows (a live feed's); again at replay's DEFAULT_CHUNK_MS
DEMOS = {"torque chain (2 x 100 kHz)": ROOT / "recordings" / "torque_demo.mcap",
         "clearance chain (1 probe)": ROOT / "recordings" / "clearance_demo.mcap"}


def _rerun_sink(path: Path, plan):
    import rerun as rr
    from pipeline.rerun_sink import RerunSink
    rec = rr.RecordingStream("rotorscope-bench")
    rec.set_sinks(rr.FileSink(str(path)))
    return RerunSink(rec, plan=plan)


def run() -> tuple[list[Row], list[str]]:
    rows, notes = [], []
    tmp = Path(tempfile.mkdtemp(prefix="rotorscope-bench-"))
    for name, path in DEMOS.items():
        if not path.exists():
            notes.append(f"{name}: {path.name} missing, not measured")
            continue
        plan = plan_replay(path)
        for chunk_ms in (BENCH_CHUNK_MS, DEFAULT_CHUNK_MS):
            label = name if chunk_ms == BENCH_CHUNK_MS else f"{name}, {chunk_ms:g} ms chunks"
            sinks = _CASES if chunk_ms == BENCH_CHUNK_MS else ("rotorscope", "+ MCAP sink")
            rows += _chain_rows(label, plan, path, chunk_ms, sinks, tmp)
        chunks = list(McapSource(path, topics=plan.inputs, chunk_ms=BENCH_CHUNK_MS))
        rows.append(Row("chain", name, "replay CLI path", sum(len(c) for c in chunks),
                        best_time(lambda: replay(path, out=tmp / "r.mcap"), repeat=5, min_time=0.0),
                        _rate(chunks, plan)))
    return rows, notes


_CASES = ("rotorscope", "+ MCAP sink", "+ rerun sink", "+ MCAP + rerun")


def _chain_rows(name: str, plan, path: Path, chunk_ms: float, cases, tmp: Path) -> list[Row]:
    """The chain of ``plan`` on ``path`` preloaded in ``chunk_ms`` chunks, with each sink case."""
    chunks = list(McapSource(path, topics=plan.inputs, chunk_ms=chunk_ms))
    n_in = sum(len(c) for c in chunks)
    make = {
        "rotorscope": lambda: [],
        "+ MCAP sink": lambda: [McapSink(tmp / "b.mcap", rig_text=plan.rig.text)],
        "+ rerun sink": lambda: [_rerun_sink(tmp / "b.rrd", plan)],
        "+ MCAP + rerun": lambda: [McapSink(tmp / "b.mcap", rig_text=plan.rig.text),
                                   _rerun_sink(tmp / "b.rrd", plan)],
    }

    def run_with(make_sinks):
        sinks = make_sinks()
        pipe = Pipeline(plan.stages(), sinks)
        for c in chunks:
            pipe.push(c)
        pipe.finish()
        for s in sinks:
            s.close()

    return [Row("chain", name, impl, n_in, best_time(lambda: run_with(make[impl]), repeat=5, min_time=0.0),
                _rate(chunks, plan)) for impl in cases]


def _rate(chunks, plan) -> float:
    return sum(probe_rate(chunks, t) for t in plan.inputs)


def probe_rate(chunks, topic: str) -> float:
    for c in chunks:
        if c.signal == topic:
            return c.rate_hz
    return 0.0
