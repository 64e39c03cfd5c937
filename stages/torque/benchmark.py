"""Real-time factor of the torque chain: ``python -m stages.torque.benchmark [RECORDING]``.

Three numbers, best of ``--repeat`` runs on preloaded input: the chain alone, the chain with every
signal going to an MCAP sink, and a whole ``replay`` (reading the recording included). Pin it to
one core with ``taskset -c 0`` to measure the one-core target.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from stages.torque.fig4 import DEMO


def measure(recording: Path, repeat: int = 5) -> dict[str, float]:
    from pipeline import Pipeline
    from pipeline.mcap_sink import McapSink
    from pipeline.mcap_source import McapSource
    from pipeline.replay import replay
    from pipeline.rig import parse_rig
    from stages.torque.chain import build

    src = McapSource(recording, chunk_ms=100)
    rig = parse_rig(src.rig_text)
    pipe0 = Pipeline(build(rig.torque))
    items = list(McapSource(recording, topics=pipe0.source_signals, chunk_ms=100))
    first = next(i for i in items if i.signal == rig.torque.tach_gearbox)
    seconds = sum(len(i) for i in items if i.signal == first.signal) / first.rate_hz
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        res = Path(tmp) / "results.mcap"
        for label, with_sink in (("chain", False), ("chain + MCAP sink", True)):
            best = float("inf")
            for _ in range(repeat):
                pipe = Pipeline(build(rig.torque), [McapSink(res)] if with_sink else [])
                t = time.perf_counter()
                pipe.run(iter(items))
                best = min(best, time.perf_counter() - t)
            out[label] = seconds / best
        best = float("inf")
        for _ in range(repeat):
            t = time.perf_counter()
            replay(recording, out=res)
            best = min(best, time.perf_counter() - t)
        out["replay (read + chain + write)"] = seconds / best
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recording", nargs="?", type=Path, default=DEMO)
    p.add_argument("--repeat", type=int, default=5)
    a = p.parse_args()
    for label, factor in measure(a.recording, a.repeat).items():
        print(f"{label:32s} {factor:7.0f}x real time")


if __name__ == "__main__":
    main()
