"""The phase difference of the two carriers over one gearbox tooth, from every sample of it.

Between two upward crossings t_a, t_b of the gearbox carrier the reference phase runs linearly,
φ(t) = 2π·(t − t_a)/(t_b − t_a). Each carrier, taken as the straight lines through its samples,
is demodulated against it over exactly that period, z = ∫ x(t)·e^{−jφ(t)} dt (in closed form on
each piece); over one whole period the carrier's harmonics and its image at −2φ integrate to
about nothing, and arg(z_turbine·z_gearbox*) is the phase difference of the two carriers averaged
over the tooth (seed 000, eq. 16). Both carriers are projected on the same reference, so the
reference's own error (the crossings' noise) cancels: ψ of a tooth comes from all its samples,
with about a third of the crossings' noise at 12-15 samples per tooth. The samples are kept in
a ring (:func:`store`) until the tooth's second crossing is known.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit


def ring_length(samples_per_tooth_at_min: float) -> int:
    """A power of two holding four tooth periods at the least speed (the window, the wait for
    the turbine crossing after it, the detector's look-ahead)."""
    need = int(math.ceil(4.0 * samples_per_tooth_at_min)) + 8
    return 1 << max(4, (need - 1).bit_length())


@njit(cache=True, nogil=True, inline="always")
def store(ring, i, a, b):
    """Samples ``a`` (gearbox) and ``b`` (turbine) of global index ``i`` into the ring (R, 2)."""
    k = i & (ring.shape[0] - 1)
    ring[k, 0] = a
    ring[k, 1] = b


@njit(cache=True, nogil=True, error_model="numpy")
def tooth_phase(ring, t_a, t_b, newest):
    """arg(z_turbine·z_gearbox*) over the window [t_a, t_b] (fractional sample indices), rad in
    (−π, π]; NaN if the ring no longer holds the window.

    On the piece of sample interval [k, k+1] the line has slope β_k = x_{k+1} − x_k, and
    ∫ (α + βt)·e^{−jwt} dt = e^{−jwt}·(β/w² + j·x(t)/w); summed over the pieces of one whole
    period (e^{−jw·(t_b − t_a)} = 1) this is z = j·(x(t_b) − x(t_a))/w + Σ_k β_k·(E_k+1 − E_k)/w²,
    E the reference e^{−jw·(t − t_a)} at the pieces' ends (a rotation per sample).

    Parameters
    ----------
    ring : ndarray of float64, shape (R, 2)
        The last R samples of both carriers (:func:`store`), R a power of two.
    t_a, t_b : float
        Two consecutive upward crossings of the gearbox carrier.
    newest : int
        Global index of the newest sample in the ring.
    """
    mask = ring.shape[0] - 1
    i0, i1 = int(math.floor(t_a)), int(math.ceil(t_b))
    if i1 > newest or newest - i0 >= mask or i1 - i0 < 2:
        return np.nan
    w = 2.0 * math.pi / (t_b - t_a)
    # the rotation per sample e^{−jw} and E at the end of the first piece, e^{−jw·(i0 + 1 − t_a)}
    # (i0 + 1 − t_a > 0): cos and sin of the phases cmath.exp would see, the same bits
    c, s = math.cos(-w), math.sin(-w)
    er, ei = math.cos(-w * (i0 + 1 - t_a)), math.sin(-w * (i0 + 1 - t_a))
    pr, pi_ = 1.0, 0.0                         # E at the start of the piece
    # Σ β_k·(E_k+1 − E_k) of each carrier in real arithmetic: a real β times the complex step
    # is the complex product less its terms β·0, which add ±0 to sums that start at +0 (the
    # same bits)
    r1 = m1 = r2 = m2 = 0.0
    a0, a1 = ring[i0 & mask, 0], ring[i0 & mask, 1]
    for k in range(i0 + 1, i1 + 1):
        b0, b1 = ring[k & mask, 0], ring[k & mask, 1]
        dr, di = er - pr, ei - pi_
        r1 += (b0 - a0) * dr
        m1 += (b0 - a0) * di
        r2 += (b1 - a1) * dr
        m2 += (b1 - a1) * di
        pr, pi_ = er, ei
        # E·step, and at the window's end one whole period of the reference
        er, ei = (er * c - ei * s, er * s + ei * c) if k + 1 < i1 else (1.0, 0.0)
        a0, a1 = b0, b1
    s1, s2 = complex(r1, m1), complex(r2, m2)
    fa, fb = t_a - i0, t_b - (i1 - 1)   # the window's ends within their sample intervals
    j0, j1, j2, j3 = i0 & mask, (i0 + 1) & mask, (i1 - 1) & mask, i1 & mask
    x_a1 = ring[j0, 0] + fa * (ring[j1, 0] - ring[j0, 0])
    x_b1 = ring[j2, 0] + fb * (ring[j3, 0] - ring[j2, 0])
    x_a2 = ring[j0, 1] + fa * (ring[j1, 1] - ring[j0, 1])
    x_b2 = ring[j2, 1] + fb * (ring[j3, 1] - ring[j2, 1])
    z1 = 1j * (x_b1 - x_a1) / w + s1 / (w * w)
    z2 = 1j * (x_b2 - x_a2) / w + s2 / (w * w)
    return cmath.phase(z2 * z1.conjugate())
