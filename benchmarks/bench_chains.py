"""Whole chains on the shipped demo recordings: with no sink, the MCAP sink, the rerun sink, both;
and the full ``replay`` (MCAP source + chain + MCAP sink) as a user runs it."""

from __future__ import annotations

import tempfile
from pathlib import Path

from pipeline import Pipeline
from pipeline.mcap_sink import McapSink
from pipeline.mcap_source import McapSource
from pipeline.plan import plan_replay
from pipeline.replay import replay

from .timing import Row, best_time

ROOT = Path(__file__).resolve().parents[1]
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
        chunks = list(McapSource(path, topics=plan.inputs, chunk_ms=100))
        n_in = sum(len(c) for c in chunks)
        rate = sum(probe_rate(chunks, t) for t in plan.inputs)

        def run_with(make_sinks):
            sinks = make_sinks()
            pipe = Pipeline(plan.stages(), sinks)
            for c in chunks:
                pipe.push(c)
            pipe.finish()
            for s in sinks:
                s.close()

        cases = {
            "rotorscope": lambda: [],
            "+ MCAP sink": lambda: [McapSink(tmp / "b.mcap", rig_text=plan.rig.text)],
            "+ rerun sink": lambda: [_rerun_sink(tmp / "b.rrd", plan)],
            "+ MCAP + rerun": lambda: [McapSink(tmp / "b.mcap", rig_text=plan.rig.text),
                                       _rerun_sink(tmp / "b.rrd", plan)],
        }
        for impl, make in cases.items():
            rows.append(Row("chain", name, impl, n_in, best_time(lambda: run_with(make), repeat=5, min_time=0.0), rate))
        rows.append(Row("chain", name, "replay CLI path", n_in,
                        best_time(lambda: replay(path, out=tmp / "r.mcap"), repeat=5, min_time=0.0), rate))
    return rows, notes


def probe_rate(chunks, topic: str) -> float:
    for c in chunks:
        if c.signal == topic:
            return c.rate_hz
    return 0.0
