"""Single stages: our numba kernels beside scipy/numpy and pure-Python loops of the same code.

Every stage of both shipped chains is timed alone on the signals it sees in a replay of its demo
recording; the pure-Python figure is the same stage with numba's JIT disabled
(``NUMBA_DISABLE_JIT=1``, in a subprocess, over a short stretch). Plain numpy/scipy versions of
the same computations are in :mod:`benchmarks.plain`.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy import signal

from pipeline import Chunk
from stages.iir import SosFilter

from . import plain
from .chain_stages import stage_inputs, time_stage
from .timing import Row, best_time

RATE = 100_000.0
ROOT = Path(__file__).resolve().parents[1]
DEMOS = [ROOT / "recordings" / "torque_demo.mcap", ROOT / "recordings" / "clearance_demo.mcap"]
PURE_PYTHON_S = 0.02  # seconds of recording run with the JIT off


def _pure_python(recording: Path) -> dict[str, tuple[int, float]]:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-m", "benchmarks.chain_stages", str(recording), str(PURE_PYTHON_S)],
                         env=env, capture_output=True, text=True, check=True).stdout
    rows = {}
    for line in out.splitlines():
        name, inputs, n, t = line.split("|")
        rows[f"{name}({inputs})"] = (int(n), float(t))
    return rows


def run() -> list[Row]:
    rows = []
    x = np.random.default_rng(0).standard_normal(1_000_000).astype(np.float32)
    sos = signal.butter(4, [3000, 15000], btype="band", fs=RATE, output="sos")
    stage = SosFilter("/x", "/y", sos)
    chunk = Chunk("/x", 0, RATE, x)
    rows += [Row("stage", "SosFilter (8th-order band-pass)", "rotorscope", len(x), best_time(lambda: stage.process(chunk)), RATE),
             Row("stage", "SosFilter (8th-order band-pass)", "scipy", len(x), best_time(lambda: signal.sosfilt(sos, x)), RATE)]
    for rec in DEMOS:
        if not rec.exists():
            continue
        stages, seen = stage_inputs(rec)
        duration = max(c.stop / c.rate_hz for cs in seen.values() for c in cs if not hasattr(c, "fields"))
        slow = _pure_python(rec)
        for st in stages:
            key = f"{type(st).__name__}({','.join(st.inputs)})"
            label = f"{type(st).__name__} {st.inputs[0].split('/')[-2] if st.inputs[0].count('/') > 1 else ''}".strip()
            n, t = time_stage(st, seen)
            rate = n / duration  # input items per second of recording: x real time = duration / t
            rows.append(Row("stage", label, "rotorscope", n, t, rate))
            ref = plain.REFERENCES.get(type(st).__name__)
            if ref is not None:
                rows.append(Row("stage", label, "numpy/scipy", *ref(st, seen), rate))
            if key in slow and slow[key][0]:  # (a stage whose outputs lag more than the stretch: none)
                n_s, t_s = slow[key]
                rows.append(Row("stage", label, "pure Python", n_s, t_s, n_s / PURE_PYTHON_S))
    return rows
