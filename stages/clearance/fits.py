"""Fits of the code extremes of a blade passage (position I) and of a gap (position II).

The extreme of noisy samples is biased; the vertex of a least-squares parabola is not. Where a
dip spans only a few samples a parabola is a poor model of its bottom (biased by a fixed
fraction of the depth), so the blade extreme is refined by a fit of the sensor's dip shape
``B − A·(1 + ((t − t0)/W)²)^-p`` once the probe's exponent ``p`` is known.

Every fit reads a window ``ring[lo..hi]`` of absolute sample indices from the detector's ring
buffer (its length a power of two: sample ``j`` sits at ``j & (len(ring) − 1)``); untrusted
samples (NaN, from the source's checks) are left out of the sums.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

# --- the dip shape (1 + u)^-p, u = v², tabulated for the fit ----------------------------------
SHAPE_U_MAX = 16.0    # table range of u; beyond it the shape is computed (the far tails, rare)
SHAPE_STEPS = 4096    # table steps: linear interpolation is exact to 2e-6 relative
# --- the dip-shape fit --------------------------------------------------------------------------
SHAPE_FIT_MIN_SPAN = 4        # no fit over a window spanning fewer samples (hi − lo) than this
SHAPE_FIT_MARGIN = 1.0        # t0 may leave the fitted window by this much (samples), no more
# --- the parabola ---------------------------------------------------------------------------------
VERTEX_MARGIN = 0.5           # a vertex further than this outside its window is no extremum


def shape_table(p: float) -> np.ndarray:
    """(1 + u)^-p and its derivative's (1 + u)^-(p + 1) on SHAPE_STEPS + 1 points of u in
    [0, SHAPE_U_MAX], as rows; zeros when p is 0 (no shape fit)."""
    if p <= 0:
        return np.zeros((2, SHAPE_STEPS + 1))
    q = 1.0 + np.linspace(0.0, SHAPE_U_MAX, SHAPE_STEPS + 1)
    return np.stack([q ** -p, q ** -(p + 1.0)])


@njit(cache=True, nogil=True)
def fit_parabola(ring, lo, hi, c):
    """Least-squares parabola ``A·t² + B·t + C`` through ring[lo..hi], ``t = j − c``.

    Parameters
    ----------
    ring : ndarray of float64
        The detector's ring buffer.
    lo, hi : int
        First and last sample index of the window.
    c : int or float
        The origin of ``t`` (the window's centre sample, or the instant to evaluate at).

    Returns
    -------
    curvature : float
        ``A``; 0 when the fit failed (fewer than 3 samples, singular); its sign tells a
        minimum (> 0) from a maximum.
    vertex : float
        Offset of the vertex from ``c``.
    value : float
        The parabola at its vertex.
    left_out : int
        Untrusted (NaN) samples of the window left out.
    """
    mask = len(ring) - 1
    s0 = s1 = s2 = s3 = s4 = 0.0
    y0 = y1 = y2 = 0.0
    for j in range(lo, hi + 1):
        t = float(j - c)
        v = ring[j & mask]
        if v != v:
            continue
        t2 = t * t
        s0 += 1.0
        s1 += t
        s2 += t2
        s3 += t2 * t
        s4 += t2 * t2
        y0 += v
        y1 += v * t
        y2 += v * t2
    # normal equations [s4 s3 s2; s3 s2 s1; s2 s1 s0] [A B C] = [y2 y1 y0], by Cramer's rule
    det = s4 * (s2 * s0 - s1 * s1) - s3 * (s3 * s0 - s1 * s2) + s2 * (s3 * s1 - s2 * s2)
    left_out = hi + 1 - lo - int(s0)
    if s0 < 3 or det == 0.0:
        return 0.0, 0.0, 0.0, left_out
    a = (y2 * (s2 * s0 - s1 * s1) - s3 * (y1 * s0 - s1 * y0) + s2 * (y1 * s1 - s2 * y0)) / det
    b = (s4 * (y1 * s0 - s1 * y0) - y2 * (s3 * s0 - s1 * s2) + s2 * (s3 * y0 - y1 * s2)) / det
    cc = (s4 * (s2 * y0 - y1 * s1) - s3 * (s3 * y0 - y1 * s2) + y2 * (s3 * s1 - s2 * s2)) / det
    if a == 0.0:
        return 0.0, 0.0, 0.0, left_out
    tv = -b / (2.0 * a)
    return a, tv, cc - b * b / (4.0 * a), left_out


@njit(cache=True, nogil=True)
def fit_value_at(ring, lo, hi, t):
    """Value at an instant of the least-squares parabola through ring[lo..hi].

    Parameters
    ----------
    ring, lo, hi
        As :func:`fit_parabola`.
    t : float
        The instant (absolute index).

    Returns
    -------
    value : float
        The parabola at ``t``; NaN when the fit failed.
    left_out : int
        Untrusted samples of the window left out.
    """
    a, tv, val, left_out = fit_parabola(ring, lo, hi, t)
    if a == 0.0:
        return np.nan, left_out
    return val + a * tv * tv, left_out


@njit(cache=True, nogil=True)
def fit_extremum(ring, lo, hi, c, sample, sign):
    """Fitted extremum over ring[lo..hi] around the extreme sample ``c`` (value ``sample``).

    Parameters
    ----------
    ring, lo, hi
        As :func:`fit_parabola`.
    c : int
        Index of the extreme sample.
    sample : float
        Its value, returned when the fit fails.
    sign : float
        +1 for a minimum, −1 for a maximum.

    Returns
    -------
    ok : bool
        False when the parabola failed, was curved the wrong way or put its vertex outside the
        window by more than VERTEX_MARGIN (then the sample is returned).
    position, value, curvature : float
        The vertex (absolute index), its value and the parabola's ``A``.
    left_out : int
        Untrusted samples of the window left out.
    """
    a, tv, val, left_out = fit_parabola(ring, lo, hi, c)
    if a * sign > 0.0 and c + tv >= lo - VERTEX_MARGIN and c + tv <= hi + VERTEX_MARGIN:
        return True, c + tv, val, a, left_out
    return False, float(c), sample, a, left_out


@njit(cache=True, nogil=True, inline="always")
def solve_normal4(upper, rhs):
    """Solve the symmetric positive definite 4 × 4 system ``S·x = r`` by Cholesky, unrolled:
    ``upper`` the upper triangle of S row by row (s00, s01, s02, s03, s11, s12, s13, s22, s23,
    s33), ``rhs`` (r0, r1, r2, r3), both tuples; returns (ok, x0, x1, x2, x3), ok False when S is
    not positive definite."""
    s00, s01, s02, s03, s11, s12, s13, s22, s23, s33 = upper
    r0, r1, r2, r3 = rhs
    if s00 <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    l00 = math.sqrt(s00)
    l10, l20, l30 = s01 / l00, s02 / l00, s03 / l00
    d1 = s11 - l10 * l10
    if d1 <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    l11 = math.sqrt(d1)
    l21, l31 = (s12 - l20 * l10) / l11, (s13 - l30 * l10) / l11
    d2 = s22 - l20 * l20 - l21 * l21
    if d2 <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    l22 = math.sqrt(d2)
    l32 = (s23 - l30 * l20 - l31 * l21) / l22
    d3 = s33 - l30 * l30 - l31 * l31 - l32 * l32
    if d3 <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0
    l33 = math.sqrt(d3)
    y0 = r0 / l00
    y1 = (r1 - l10 * y0) / l11
    y2 = (r2 - l20 * y0 - l21 * y1) / l22
    y3 = (r3 - l30 * y0 - l31 * y1 - l32 * y2) / l33
    x3 = y3 / l33
    x2 = (y2 - l32 * x3) / l22
    x1 = (y1 - l21 * x2 - l31 * x3) / l11
    x0 = (y0 - l10 * x1 - l20 * x2 - l30 * x3) / l00
    return True, x0, x1, x2, x3


@njit(cache=True, nogil=True)
def fit_dip(ring, lo, hi, vertex, base, p, tab):
    """Least-squares fit of the dip shape ``B − A·(1 + ((t − t0)/W)²)^-p`` over ring[lo..hi].

    One Gauss-Newton step over (B, A, t0, W) from a parabola's vertex (a second moves the
    clearance of the tuning rotors 460-479 by at most 0.1 µm).

    Parameters
    ----------
    ring, lo, hi
        As :func:`fit_parabola`; a window with ``hi − lo < SHAPE_FIT_MIN_SPAN`` is not fitted.
    vertex : tuple of float
        (position, value, curvature) of the parabola's vertex (:func:`fit_extremum`).
    base : float
        The gap level B to start from.
    p : float
        The probe's dip exponent (> 0).
    tab : ndarray
        :func:`shape_table` of ``p`` (two rows).

    Returns
    -------
    ok : bool
        False when the start is not a dip, a step diverged or the system was singular; then
        ``t0`` and ``bottom`` mean nothing.
    t0 : float
        The dip's centre (absolute index).
    bottom : float
        B − A, the code at the bottom of the dip.
    """
    t0, bottom, curvature = vertex
    inv_step = SHAPE_STEPS / SHAPE_U_MAX
    b = base
    a = base - bottom
    if a <= 0.0 or curvature <= 0.0 or hi - lo < SHAPE_FIT_MIN_SPAN:
        return False, t0, bottom
    mask = len(ring) - 1
    w = math.sqrt(a * p / curvature)
    shape, slope = tab[0], tab[1]
    s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = 0.0
    r0 = r1 = r2 = r3 = 0.0
    inv_w = 1.0 / w
    scale = 2.0 * p * a * inv_w
    for j in range(lo, hi + 1):
        x = ring[j & mask]
        if x != x:
            continue
        v = (j - t0) * inv_w
        u = v * v
        if u < SHAPE_U_MAX:
            ux = u * inv_step
            k = int(ux)
            f = ux - k
            sh = shape[k] + f * (shape[k + 1] - shape[k])
            sl = slope[k] + f * (slope[k + 1] - slope[k])
        else:
            sh = math.exp(-p * math.log1p(u))
            sl = sh / (1.0 + u)
        g = scale * v * sl
        e = x - (b - a * sh)
        j1, j2, j3 = -sh, -g, -g * v
        s00 += 1.0
        s01 += j1
        s02 += j2
        s03 += j3
        s11 += j1 * j1
        s12 += j1 * j2
        s13 += j1 * j3
        s22 += j2 * j2
        s23 += j2 * j3
        s33 += j3 * j3
        r0 += e
        r1 += j1 * e
        r2 += j2 * e
        r3 += j3 * e
    ok, db, da, dt, dw = solve_normal4((s00, s01, s02, s03, s11, s12, s13, s22, s23, s33),
                                       (r0, r1, r2, r3))
    if not ok:
        return False, t0, bottom
    b += db
    a += da
    t0 += dt
    w += dw
    if not (a > 0.0 and w > 0.0 and t0 >= lo - SHAPE_FIT_MARGIN and t0 <= hi + SHAPE_FIT_MARGIN):
        return False, t0, bottom
    return True, t0, b - a

