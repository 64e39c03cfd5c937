"""Fits of the code extremes of a blade passage (position I) and of a gap (position II).

The extreme of noisy samples is biased; the vertex of a least-squares parabola is not. Where a
dip spans only a few samples a parabola is a poor model of its bottom (biased by a fixed
fraction of the depth), so the blade extreme is refined by a fit of the sensor's dip shape
``B − A·(1 + ((t − t0)/W)²)^-p`` once the probe's exponent ``p`` is known.

Every fit reads a window ``ring[lo..hi]`` of absolute sample indices from the detector's ring
buffer (its length a power of two: sample ``j`` sits at ``j & (len(ring) − 1)``).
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
SHAPE_FIT_ITERATIONS = 3      # Gauss-Newton steps at most (2-3 reach the tolerance below)
SHAPE_FIT_MIN_SPAN = 4        # no fit over a window spanning fewer samples (hi − lo) than this
SHAPE_FIT_TOL_CODE = 0.05     # stop when the bottom B − A moved less than this (codes) ...
SHAPE_FIT_TOL_POS = 0.01      # ... and the centre t0 less than this (samples)
SHAPE_FIT_MARGIN = 1.0        # t0 may leave the fitted window by this much (samples), no more
# --- the parabola ---------------------------------------------------------------------------------
VERTEX_MARGIN = 0.5           # a vertex further than this outside its window is no extremum


def shape_table(p: float) -> np.ndarray:
    """(1 + u)^-p on SHAPE_STEPS + 1 points of u in [0, SHAPE_U_MAX]; zeros when p is 0 (no
    shape fit)."""
    if p <= 0:
        return np.zeros(SHAPE_STEPS + 1)
    return (1.0 + np.linspace(0.0, SHAPE_U_MAX, SHAPE_STEPS + 1)) ** -p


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
    """
    mask = len(ring) - 1
    s0 = s1 = s2 = s3 = s4 = 0.0
    y0 = y1 = y2 = 0.0
    for j in range(lo, hi + 1):
        t = float(j - c)
        v = ring[j & mask]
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
    if s0 < 3 or det == 0.0:
        return 0.0, 0.0, 0.0
    a = (y2 * (s2 * s0 - s1 * s1) - s3 * (y1 * s0 - s1 * y0) + s2 * (y1 * s1 - s2 * y0)) / det
    b = (s4 * (y1 * s0 - s1 * y0) - y2 * (s3 * s0 - s1 * s2) + s2 * (s3 * y0 - y1 * s2)) / det
    cc = (s4 * (s2 * y0 - y1 * s1) - s3 * (s3 * y0 - y1 * s2) + y2 * (s3 * s1 - s2 * s2)) / det
    if a == 0.0:
        return 0.0, 0.0, 0.0
    tv = -b / (2.0 * a)
    return a, tv, cc - b * b / (4.0 * a)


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
    float
        The parabola at ``t``; NaN when the fit failed.
    """
    a, tv, val = fit_parabola(ring, lo, hi, t)
    if a == 0.0:
        return np.nan
    return val + a * tv * tv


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
    """
    a, tv, val = fit_parabola(ring, lo, hi, c)
    if a * sign > 0.0 and c + tv >= lo - VERTEX_MARGIN and c + tv <= hi + VERTEX_MARGIN:
        return True, c + tv, val, a
    return False, float(c), sample, a


@njit(cache=True, nogil=True)
def solve_in_place(m, r):
    """Solve ``m·x = r`` by Gaussian elimination with partial pivoting (small systems).

    ``m`` is overwritten; ``x`` replaces ``r``. Returns False when ``m`` is singular.
    """
    n = len(r)
    for col in range(n):
        piv = col
        for row in range(col + 1, n):
            if abs(m[row, col]) > abs(m[piv, col]):
                piv = row
        if m[piv, col] == 0.0:
            return False
        if piv != col:
            for k in range(n):
                m[col, k], m[piv, k] = m[piv, k], m[col, k]
            r[col], r[piv] = r[piv], r[col]
        for row in range(col + 1, n):
            f = m[row, col] / m[col, col]
            for k in range(col, n):
                m[row, k] -= f * m[col, k]
            r[row] -= f * r[col]
    for row in range(n - 1, -1, -1):
        acc = r[row]
        for k in range(row + 1, n):
            acc -= m[row, k] * r[k]
        r[row] = acc / m[row, row]
    return True


@njit(cache=True, nogil=True)
def fit_dip(ring, lo, hi, vertex, base, p, tab, work):
    """Least-squares fit of the dip shape ``B − A·(1 + ((t − t0)/W)²)^-p`` over ring[lo..hi].

    Gauss-Newton over (B, A, t0, W) from a parabola's vertex, at most SHAPE_FIT_ITERATIONS
    steps.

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
        :func:`shape_table` of ``p``.
    work : tuple of ndarray
        Scratch: (4, 4) and (4,) arrays for the normal equations and their right-hand side.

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
    m, r = work
    b = base
    a = base - bottom
    if a <= 0.0 or curvature <= 0.0 or hi - lo < SHAPE_FIT_MIN_SPAN:
        return False, t0, bottom
    mask = len(ring) - 1
    w = math.sqrt(a * p / curvature)
    for _ in range(SHAPE_FIT_ITERATIONS):
        s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = 0.0
        r0 = r1 = r2 = r3 = 0.0
        for j in range(lo, hi + 1):
            v = (j - t0) / w
            u = v * v
            q = 1.0 + u
            if u < SHAPE_U_MAX:
                x = u * inv_step
                k = int(x)
                sh = tab[k] + (x - k) * (tab[k + 1] - tab[k])
            else:
                sh = math.exp(-p * math.log(q))
            g = a * 2.0 * p * v * sh / q / w
            e = ring[j & mask] - (b - a * sh)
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
        m[0, 0], m[0, 1], m[0, 2], m[0, 3] = s00, s01, s02, s03
        m[1, 0], m[1, 1], m[1, 2], m[1, 3] = s01, s11, s12, s13
        m[2, 0], m[2, 1], m[2, 2], m[2, 3] = s02, s12, s22, s23
        m[3, 0], m[3, 1], m[3, 2], m[3, 3] = s03, s13, s23, s33
        r[0], r[1], r[2], r[3] = r0, r1, r2, r3
        if not solve_in_place(m, r):
            return False, t0, bottom
        b += r[0]
        a += r[1]
        t0 += r[2]
        w += r[3]
        if not (a > 0.0 and w > 0.0 and t0 >= lo - SHAPE_FIT_MARGIN and t0 <= hi + SHAPE_FIT_MARGIN):
            return False, t0, bottom
        if abs(r[0] - r[1]) < SHAPE_FIT_TOL_CODE and abs(r[2]) < SHAPE_FIT_TOL_POS:
            break
    return True, t0, b - a
