"""Rerun sink throughput on the torque chain's mix, against the chain itself.

``python -m benchmarks.bench_rerun [--seconds S]``. The mix per second of recording, as the torque
chain produces it: two raw tachometer signals and two carriers at 100 kHz (f32), two vibration
signals at 10 kHz (f32) and sixteen 1 kHz series; in 100 ms chunks. The sink writes a .rrd
(the viewer's own cost is not included). Then full replays of a simulated torque recording of
the same length with and without the rerun sink (if the torque chain is there) show what logging
adds to a replay.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline import Chunk
from pipeline.rerun_sink import DEFAULT_BUDGET, RerunSink
from pipeline.rerun_viewer import RerunTargets, open_recording

from .timing import Row

REPEAT = 5   # best of: the machine is shared
MIX = [*((f"/tach{k}/raw", 100_000.0, np.float32) for k in (1, 2)),
       *((f"/torque/{s}/carrier", 100_000.0, np.float32) for s in ("gearbox", "turbine")),
       *((f"/torque/{s}/vibration", 10_000.0, np.float32) for s in ("gearbox", "turbine")),
       *((f"/torque/slow_{k:02d}", 1_000.0, np.float64) for k in range(16))]


def mix_chunks(seconds: float, chunk_s: float = 0.1) -> list[Chunk]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(int(round(seconds / chunk_s))):
        for topic, rate, dtype in MIX:
            n = int(rate * chunk_s)
            out.append(Chunk(topic, k * n, rate, rng.standard_normal(n).astype(dtype)))
    return out


def sink_seconds(chunks: list[Chunk], budget: float) -> float:
    with tempfile.TemporaryDirectory() as d:
        rec, _ = open_recording(RerunTargets(save=Path(d) / "bench.rrd"))
        t0 = time.perf_counter()
        sink = RerunSink(rec, budget=budget)
        for c in chunks:
            sink.write(c)
        sink.close()
        return time.perf_counter() - t0


def replay_seconds(recording: Path, rerun: bool, budget: float) -> tuple[float, float, int]:
    """Wall time of a full replay (results MCAP, plus a .rrd if ``rerun``)."""
    from pipeline.plan import plan_replay
    from pipeline.replay import replay
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        plan = plan_replay(recording)   # the recording's summary and the rate check, as replay does
        sinks = []
        if rerun:
            rec, _ = open_recording(RerunTargets(save=Path(d) / "demo.rrd"))
            sinks = [RerunSink(rec, plan=plan, budget=budget)]
        stats = replay(plan, out=Path(d) / "demo.results.mcap", raw_sinks=sinks)
        return time.perf_counter() - t0, stats.recording_s, stats.samples_in


def run(seconds: float = 10.0) -> tuple[list[Row], list[str]]:
    chunks = mix_chunks(seconds)
    n = sum(len(c) for c in chunks)
    rate = n / seconds
    rows, notes = [], []
    for budget in (DEFAULT_BUDGET, 0):
        sink_seconds(chunks[: len(MIX) * 3], budget)            # warm-up: numba, rerun threads
        best = min(sink_seconds(chunks, budget) for _ in range(REPEAT))
        rows.append(Row("rerun sink", f"torque mix, budget {budget:g}", "rotorscope", n, best, rate))
    try:
        import stages.torque.chain  # noqa: F401
    except ModuleNotFoundError:
        notes.append("no torque chain: full-replay comparison skipped")
        return rows, notes
    from pipeline.cli import main as cli
    with tempfile.TemporaryDirectory() as d:
        recording = Path(d) / "torque.mcap"
        cli(["simulate", "torque", "--out", str(recording), "--duration", f"{seconds:g}"])
        replay_seconds(recording, False, 0)                      # warm-up (numba cache)
        plain, rec_s, n_in = min(replay_seconds(recording, False, 0) for _ in range(REPEAT))
        rows.append(Row("rerun sink", "torque chain itself (replay)", "rotorscope", n_in, plain,
                        n_in / rec_s))
        for budget in (DEFAULT_BUDGET, 0):
            logged = min(replay_seconds(recording, True, budget)[0] for _ in range(REPEAT))
            notes.append(f"full replay of a simulated {rec_s:.0f} s torque recording ({n_in} input "
                         f"samples): {plain:.2f} s without rerun, {logged:.2f} s with --rerun "
                         f"(budget {budget:g}): rerun adds {logged - plain:.2f} s "
                         f"= {(logged - plain) / plain:.0%} of the chain's time")
    return rows, notes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_rerun", description=__doc__)
    p.add_argument("--seconds", type=float, default=10.0, help="seconds of recording in the mix")
    args = p.parse_args(argv)
    from .timing import table
    rows, notes = run(args.seconds)
    print(table(rows) + "".join(f"\n- {n}" for n in notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
