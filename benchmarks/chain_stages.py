"""Each stage of a shipped chain timed alone on the signals it sees in a replay of the demo.

``python -m benchmarks.chain_stages RECORDING SECONDS`` prints ``stage samples seconds`` lines;
run with ``NUMBA_DISABLE_JIT=1`` it measures the same stages as pure-Python loops.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path

from pipeline import Pipeline
from pipeline.graph import Aligner
from pipeline.mcap_source import McapSource
from pipeline.plan import plan_replay


def stage_inputs(recording: Path, end_s: float | None = None):
    """(fresh stages, {signal: [chunks]}) from one replay of ``recording`` in 100 ms chunks."""
    plan = plan_replay(recording)
    pipe = Pipeline(plan.stages())
    seen: dict[str, list] = {}
    for c in McapSource(recording, topics=plan.inputs, chunk_ms=100, end_s=end_s):
        seen.setdefault(c.signal, []).append(c)
        for o in pipe.push(c):
            seen.setdefault(o.signal, []).append(o)
    return plan.stages(), seen


def batches(stage, seen):
    """The aligned input chunks ``stage`` got in the replay: its inputs' chunks through an
    :class:`~pipeline.graph.Aligner` in time order, as the pipeline feeds a stage of several
    inputs (their producers may lag one another)."""
    lists = [seen.get(n, []) for n in stage.inputs]
    if len(lists) == 1:
        return [(c,) for c in lists[0]]
    aligner = Aligner(stage.inputs)
    chunks = sorted((c for lst in lists for c in lst if len(c)), key=lambda c: c.stop / c.rate_hz)
    return [batch for c in chunks for batch in aligner.push(c)]


def time_stage(stage, seen, repeat: int = 3) -> tuple[int, float]:
    """(input samples, best seconds) of a fresh copy of ``stage`` over its inputs."""
    work = batches(stage, seen)
    n = sum(len(b[0]) for b in work) * len(stage.inputs)
    best = float("inf")
    for _ in range(repeat):
        st = copy.deepcopy(stage)
        t0 = time.perf_counter()
        for b in work:
            st.process(*b)
        st.finish()
        best = min(best, time.perf_counter() - t0)
    return n, best


def main() -> None:
    recording, seconds = Path(sys.argv[1]), float(sys.argv[2])
    stages, seen = stage_inputs(recording, seconds)
    for st in stages:
        n, t = time_stage(st, seen, repeat=1)
        print(f"{type(st).__name__}|{','.join(st.inputs)}|{n}|{t}")


if __name__ == "__main__":
    main()
