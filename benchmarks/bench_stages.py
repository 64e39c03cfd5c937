"""Single stages: our numba kernels beside scipy/numpy and a pure-Python loop of the same recursion."""

from __future__ import annotations

import numpy as np
from scipy import signal

from pipeline import Chunk
from stages.iir import SosFilter

from .timing import Row, best_time

RATE = 100_000.0


def _sosfilt_python(sos, x):
    zi = [[0.0, 0.0] for _ in sos]
    y = []
    for v in x:
        for s, (b0, b1, b2, _, a1, a2) in enumerate(sos):
            out = b0 * v + zi[s][0]
            zi[s][0] = b1 * v - a1 * out + zi[s][1]
            zi[s][1] = b2 * v - a2 * out
            v = out
        y.append(v)
    return y


def run(n: int = 1_000_000) -> list[Row]:
    x = np.random.default_rng(0).standard_normal(n).astype(np.float32)
    sos = signal.butter(4, [3000, 15000], btype="band", fs=RATE, output="sos")
    stage = SosFilter("/x", "/y", sos)
    chunk = Chunk("/x", 0, RATE, x)
    small = x[:20_000].astype(float).tolist()
    sos_list = sos.tolist()
    return [
        Row("stage", "SosFilter (8th-order band-pass)", "rotorscope", n, best_time(lambda: stage.process(chunk)), RATE),
        Row("stage", "SosFilter (8th-order band-pass)", "scipy", n, best_time(lambda: signal.sosfilt(sos, x)), RATE),
        Row("stage", "SosFilter (8th-order band-pass)", "pure Python", len(small),
            best_time(lambda: _sosfilt_python(sos_list, small), repeat=1), RATE),
    ]
