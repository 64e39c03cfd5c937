"""IIR filtering in second-order sections with explicit state (as ``scipy.signal.sosfilt(zi=)``).

:func:`sos_section` is the one second-order section of the package (transposed direct form II,
scipy's recursion); :func:`sosfilt_kernel` runs a cascade of them, and the torque chain's
``Separate`` its fixed filters.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline import Chunk, Stage


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def sos_section(b0, b1, b2, a1, a2, z0, z1, v):
    """One sample ``v`` through a normalised second-order section (a0 = 1).

    Parameters
    ----------
    b0, b1, b2, a1, a2 : float
        The section's coefficients (a row ``b0 b1 b2 1 a1 a2`` of an SOS matrix).
    z0, z1 : float
        Its transposed-direct-form-II state before the sample.
    v : float
        The input sample.

    Returns
    -------
    out, z0, z1 : float
        The output sample and the state after it.
    """
    out = b0 * v + z0
    return out, b1 * v - a1 * out + z1, b2 * v - a2 * out


@njit(cache=True, nogil=True)
def sosfilt_kernel(sos, x, zi):
    """Filter ``x`` through a cascade of second-order sections, as scipy's ``sosfilt``.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
        Normalised sections (a0 = 1), first section first.
    x : ndarray
        Input samples.
    zi : ndarray, shape (n_sections, 2)
        Each section's state; updated in place.

    Returns
    -------
    y : ndarray of float64
        The filtered samples.
    """
    y = np.empty(len(x), dtype=np.float64)
    n_sec = sos.shape[0]
    for k in range(len(x)):
        v = x[k]
        for s in range(n_sec):
            v, zi[s, 0], zi[s, 1] = sos_section(sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4],
                                                sos[s, 5], zi[s, 0], zi[s, 1], v)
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
