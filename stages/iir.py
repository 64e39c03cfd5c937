"""IIR filtering in second-order sections with explicit state (as ``scipy.signal.sosfilt(zi=)``)."""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline import Chunk, Stage


@njit(cache=True)
def sosfilt_kernel(sos, x, zi):
    """Filter ``x`` through sections ``sos`` (n, 6), updating the state ``zi`` (n, 2) in place.

    Transposed direct form II, the same recursion as scipy's ``sosfilt``.
    """
    y = np.empty(len(x), dtype=np.float64)
    n_sec = sos.shape[0]
    for k in range(len(x)):
        v = x[k]
        for s in range(n_sec):
            b0, b1, b2 = sos[s, 0], sos[s, 1], sos[s, 2]
            a1, a2 = sos[s, 4], sos[s, 5]
            out = b0 * v + zi[s, 0]
            zi[s, 0] = b1 * v - a1 * out + zi[s, 1]
            zi[s, 1] = b2 * v - a2 * out
            v = out
        y[k] = v
    return y


class SosFilter(Stage):
    """Filter one signal through second-order sections; the output keeps the input's grid."""

    def __init__(self, input: str, output: str, sos: np.ndarray, *, dtype=np.float64):
        self.inputs, self.outputs = (input,), (output,)
        self.sos = np.ascontiguousarray(sos, dtype=np.float64)
        if self.sos.ndim != 2 or self.sos.shape[1] != 6:
            raise ValueError("sos must have shape (n_sections, 6)")
        self.sos = self.sos / self.sos[:, 3:4]
        self.zi = np.zeros((len(self.sos), 2))
        self.dtype = np.dtype(dtype)

    def process(self, chunk: Chunk) -> list[Chunk]:
        y = sosfilt_kernel(self.sos, chunk.samples.astype(np.float64), self.zi)
        return [chunk.derive(y.astype(self.dtype, copy=False), signal=self.outputs[0])]
