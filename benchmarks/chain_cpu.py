"""CPU time of a recording's chains, alone and with the MCAP sink of every intermediate.

``taskset -c 1 python -m benchmarks.chain_cpu RECORDING [--chunk-ms MS ...] [--repeat N]``

The recording's input is read into memory first; then the chains (as ``rotorscope replay``
builds them from the recording's rig) run over it, best of ``--repeat`` runs, and the figure is
the process's CPU time (``time.process_time``), which a shared machine's load disturbs less than
wall time. Prints × real time, ms of CPU per second of recording, and the minor page faults
(fresh memory from the system, each about a microsecond) per second of recording.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from pipeline import Pipeline
from pipeline.mcap_sink import McapSink
from pipeline.mcap_source import McapSource
from pipeline.plan import plan_replay


def cpu_seconds(plan, chunks, with_sink: bool) -> tuple[float, int]:
    """CPU seconds and minor page faults of one run of the plan's chains over ``chunks``."""
    with tempfile.TemporaryDirectory() as d:
        sinks = [McapSink(Path(d) / "r.mcap", rig_text=plan.rig.text)] if with_sink else []
        pipe = Pipeline(plan.stages(), sinks)
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        t0 = time.process_time()
        for c in chunks:
            pipe.push(c)
        pipe.finish()
        for s in sinks:
            s.close()
        return time.process_time() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--chunk-ms", type=float, nargs="+", default=[250.0, 100.0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    plan = plan_replay(a.recording)
    for ms in a.chunk_ms:
        chunks = list(McapSource(a.recording, topics=plan.inputs, chunk_ms=ms))
        cpu_seconds(plan, chunks, True)   # kernels loaded
        for with_sink in (False, True):
            best, faults = min(cpu_seconds(plan, chunks, with_sink) for _ in range(a.repeat))
            what = "+ MCAP sink" if with_sink else "alone"
            print(f"{a.recording.name}, {ms:g} ms chunks, {what}: {plan.duration_s / best:.0f}x real time "
                  f"({1000 * best / plan.duration_s:.1f} ms CPU and {faults / plan.duration_s:.0f} page "
                  f"faults per s of recording)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
