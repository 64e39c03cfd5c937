"""Fast acquisition: the tracker's centre seeded from a short spectrum of its input.

The search of eq. 20 climbs to the line at a few per cent of ν per 10 ms and needs most of
0.5 s from a 10 % offset (seed 000, fig. 4). Instead, the first ``acquire_s`` of input after a
restart is Hann-windowed and its power spectrum evaluated (Goertzel) at frequencies
ACQUIRE_STEP_REL apart over the search range; when its peak stands ACQUIRE_PROMINENCE above the
median of the candidates off its main lobe, ν starts at the peak (refined on the parabola
through the log-powers around it) and the tracker takes over from there. Otherwise the next
window is tried, and the search of eq. 20 runs meanwhile; and a line that the reading band
(±``band_rel``·ν around the start) already holds seeds ν from the reading itself
(``tracker.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

ACQUIRE_STEP_REL = 0.005     # candidate frequencies 0.5 % apart over the search range
ACQUIRE_PROMINENCE = 15.0    # the peak's power over the median of the candidates off its lobe
                             # (white noise reaches 9 in a tenth of 0.1 s windows)
LOBE_BINS = 2.0              # a Hann window's main lobe: 2 bins (1/window) either side
MIN_AWAY = 8                 # fewer candidates off the lobe: the window is too short to tell


@njit(cache=True, nogil=True, error_model="numpy")
def spectral_peak(x, dt, f_min, f_max):
    """The strongest frequency of ``x`` over [f_min, f_max] and its prominence.

    Parameters
    ----------
    x : ndarray of float64
        The input window (finite samples, interval ``dt`` s).
    dt : float
    f_min, f_max : float
        The search range, Hz.

    Returns
    -------
    f : float
        The peak frequency, Hz.
    prominence : float
        Its power over the median power of the candidates beyond its main lobe (0 when the
        search range holds too few of them: the window is too short for it).
    """
    n = len(x)
    xw = np.empty(n)
    for i in range(n):  # Hann window
        xw[i] = x[i] * (0.5 - 0.5 * math.cos(2.0 * math.pi * (i + 0.5) / n))
    k_max = int(math.log(f_max / f_min) / math.log1p(ACQUIRE_STEP_REL)) + 1
    power = np.empty(k_max)
    for k in range(k_max):  # Goertzel at each candidate
        c = 2.0 * math.cos(2.0 * math.pi * f_min * (1.0 + ACQUIRE_STEP_REL) ** k * dt)
        s1 = s2 = 0.0
        for i in range(n):
            s1, s2 = xw[i] + c * s1 - s2, s1
        power[k] = s1 * s1 + s2 * s2 - c * s1 * s2
    best = int(np.argmax(power))
    frac = 0.0
    if 0 < best < k_max - 1 and power[best - 1] > 0.0 and power[best + 1] > 0.0:
        a, b, c = math.log(power[best - 1]), math.log(power[best]), math.log(power[best + 1])
        if a - 2.0 * b + c < 0.0:
            frac = 0.5 * (a - c) / (a - 2.0 * b + c)
    f_peak = f_min * (1.0 + ACQUIRE_STEP_REL) ** (best + frac)
    away = np.empty(k_max)   # the background: candidates beyond the peak's main lobe
    m = 0
    for k in range(k_max):
        if abs(f_min * (1.0 + ACQUIRE_STEP_REL) ** k - f_peak) * n * dt > LOBE_BINS:
            away[m] = power[k]
            m += 1
    if m < MIN_AWAY:
        return f_peak, 0.0
    median = np.median(away[:m])
    return f_peak, power[best] / median if median > 0.0 else 0.0
