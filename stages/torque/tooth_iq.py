"""The phase difference of the two carriers at each gearbox tooth, from every sample of the two
teeth around it.

Between two upward crossings t_a, t_b of the gearbox carrier (one tooth's segment) the reference
phase runs linearly, φ = 2π·u with u = (t − t_a)/(t_b − t_a). Each carrier's samples are
demodulated against it under a Hann window two teeth long centred on a gearbox crossing: its
rising half sin²(πu/2) on the segment before the crossing, its falling half cos²(πu/2) on the
one after, z = Σ_k x_k·w_k·e^{−jφ_k}, and arg(z_turbine·z_gearbox*) is the phase difference of
the two carriers at the crossing (seed 000, eq. 16). Both carriers are projected on the same
reference, so the reference's own error (the crossings' noise) cancels.

The window's transform falls as 1/f³: the carrier's image at −f and its harmonics vanish, and
the sampled sum's alias of the image (fs − 2f away) stays below 0.1 mrad from 9 samples a tooth
on, where the straight lines through the samples of a one-tooth window missed the sine's
curvature by about 1 mrad. The halves overlap by a tooth and add up to one, so every sample
counts once; each segment's samples are summed once (:func:`segment_sums`) and give the falling
half of one window and the rising half of the next. The samples are kept in a ring
(:func:`store`) until the segment's second crossing is known.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit


def ring_length(samples_per_tooth_at_min: float) -> int:
    """A power of two holding four tooth periods at the least speed (the segment, the wait for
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
def segment_sums(ring, t_a, t_b, newest):
    """The window halves of both carriers over the segment [t_a, t_b] (fractional sample
    indices, two consecutive gearbox crossings): (rise gearbox, fall gearbox, rise turbine, fall
    turbine), complex, each twice Σ x·w·e^{−jφ} over the samples t_a < k ≤ t_b; NaN if the ring
    no longer holds them.

    With S0 = Σ x·e^{−jφ} and S1 = Σ x·cos(πu)·e^{−jφ}, rise = S0 − S1 (2·sin²(πu/2) = 1 − cos πu)
    and fall = S0 + S1; e^{−jφ} advances by a rotation per sample, cos(πu) by the Chebyshev
    recurrence c₊ = 2·cos(π/L)·c − c₋ (L the segment's length in samples).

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
    i0, i1 = int(math.floor(t_a)) + 1, int(math.floor(t_b))
    if i1 > newest or newest - i0 >= mask or i1 < i0:
        nan = complex(np.nan, np.nan)
        return nan, nan, nan, nan
    half = math.pi / (t_b - t_a)               # half the reference's phase per sample
    ch, sh = math.cos(half), math.sin(half)
    c, s = math.cos(half * (i0 - t_a)), math.sin(half * (i0 - t_a))   # cos(πu), sin(πu) at i0
    # by the double angle: e^{−jφ} at i0 and its step; cos(πu) at i0 − 1
    er, ei = 2.0 * c * c - 1.0, -2.0 * s * c
    rr, ri = 2.0 * ch * ch - 1.0, -2.0 * sh * ch
    c_prev = c * ch + s * sh
    two_cos = 2.0 * ch
    g0r = g0i = g1r = g1i = t0r = t0i = t1r = t1i = 0.0   # S0, S1 of gearbox and turbine
    for k in range(i0, i1 + 1):
        a, b = ring[k & mask, 0], ring[k & mask, 1]
        pr, pi_ = a * er, a * ei
        qr, qi = b * er, b * ei
        g0r += pr
        g0i += pi_
        g1r += c * pr
        g1i += c * pi_
        t0r += qr
        t0i += qi
        t1r += c * qr
        t1i += c * qi
        er, ei = er * rr - ei * ri, er * ri + ei * rr
        c, c_prev = two_cos * c - c_prev, c
    return (complex(g0r - g1r, g0i - g1i), complex(g0r + g1r, g0i + g1i),
            complex(t0r - t1r, t0i - t1i), complex(t0r + t1r, t0i + t1i))


@njit(cache=True, nogil=True, error_model="numpy")
def window_phase(gearbox, turbine):
    """arg(z_turbine·z_gearbox*) of one window's sums (rise of the segment before the crossing
    plus fall of the one after), rad in (−π, π]; NaN if either is unknown."""
    return cmath.phase(turbine * gearbox.conjugate())
