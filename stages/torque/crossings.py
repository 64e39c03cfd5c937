"""Tooth detection on a carrier: upward zero crossings with hysteresis, placed on a cubic.

A crossing counts only after the signal went below −HYSTERESIS·amplitude since the last one
(the amplitude a peak tracker decaying over AMPLITUDE_MEMORY_TEETH tooth periods at the least
speed) and while that amplitude is at least the carrier minimum. The detector looks one sample
ahead to place the crossing on the cubic through the four samples around it: a straight line
between two samples is biased by the carrier's curvature (0.01 rad rms at 7 samples per period).

The streaming detector's state is a :data:`Detector` (a value, so that a kernel keeps it in
registers through its loop) loaded from and stored to a :data:`DETECTOR` record.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

HYSTERESIS = 0.25              # a crossing needs a dip below −0.25·amplitude first
AMPLITUDE_MEMORY_TEETH = 4.0   # the peak tracker forgets over 4 tooth periods at the least speed
NEWTON_STEPS = 4               # on the cubic, from the straight line's root, which is close

#: one detector's state in a kernel's state record
DETECTOR = np.dtype((np.record, [   # np.record: fields read by name in Python too
    ("prev", np.float64),    # the previous sample x₋₁
    ("prev2", np.float64),   # x₋₂
    ("prev3", np.float64),   # x₋₃
    ("amp", np.float64),     # the tracked amplitude (decaying peak of |x|)
    ("armed", np.int64),     # 1 once below −HYSTERESIS·amp since the last crossing
    ("seen", np.int64),      # trusted samples since a reset, up to 3 (the cubic needs x₋₃)
    ("last_t", np.float64),  # time of the last crossing (or reset), fractional sample index
]))

#: the same fields as a value
Detector = namedtuple("Detector", DETECTOR.names)


@njit(cache=True, nogil=True, inline="always")
def load(rec):
    """The :data:`Detector` held in a DETECTOR record."""
    return Detector(rec.prev, rec.prev2, rec.prev3, rec.amp, rec.armed, rec.seen, rec.last_t)


@njit(cache=True, nogil=True, inline="always")
def store(rec, d):
    """Write the :data:`Detector` ``d`` into the DETECTOR record ``rec``."""
    rec.prev, rec.prev2, rec.prev3, rec.amp = d.prev, d.prev2, d.prev3, d.amp
    rec.armed, rec.seen, rec.last_t = d.armed, d.seen, d.last_t


@njit(cache=True, nogil=True, inline="always")
def restarted(d, seen, last_t):
    """``d`` with ``seen`` and ``last_t`` replaced (after untrusted samples or a lost carrier)."""
    return Detector(d.prev, d.prev2, d.prev3, d.amp, d.armed, seen, last_t)


def amplitude_decay(samples_per_tooth: float) -> float:
    """Per-sample decay of the peak tracker, from the samples per tooth at the least speed."""
    return math.exp(-1.0 / (AMPLITUDE_MEMORY_TEETH * samples_per_tooth))


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _root(y0, y1, y2, y3, cubic):
    """Zero in [0, 1] of the signal through (−1, y0), (0, y1 < 0), (1, y2 ≥ 0), (2, y3).

    Newton's method on the cubic through the four samples, from the straight line between the
    middle two (used alone when there is no earlier sample or the cubic's root leaves [0, 1]).
    """
    lin = -y1 / (y2 - y1)
    if not cubic:
        return lin
    c1 = -y0 / 3.0 - 0.5 * y1 + y2 - y3 / 6.0
    c2 = 0.5 * y0 - y1 + 0.5 * y2
    c3 = (y3 - y0) / 6.0 + 0.5 * (y1 - y2)
    u = lin
    for _ in range(NEWTON_STEPS):
        d = c1 + u * (2.0 * c2 + 3.0 * c3 * u)
        if d <= 0.0:
            return lin
        u -= (y1 + u * (c1 + u * (c2 + c3 * u))) / d
    return u if 0.0 <= u <= 1.0 else lin


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def detect(x, i, d, amp_min, decay):
    """One trusted sample through a crossing detector.

    Parameters
    ----------
    x : float
        The sample, at global index ``i``.
    i : int
    d : Detector
        The detector before the sample.
    amp_min : float
        Least amplitude at which crossings count.
    decay : float
        Per-sample decay of the tracked amplitude (:func:`amplitude_decay`).

    Returns
    -------
    t : float
        Time (fractional sample index) of an upward zero crossing between samples i−2 and i−1,
        or NaN.
    d : Detector
        The detector after the sample (every field).
    """
    x = np.float64(x)  # a float32 carrier: the same values, one type for the detector
    t = np.nan
    armed, last_t = d.armed, d.last_t
    amp = max(abs(x), d.amp * decay)
    if amp >= amp_min:
        if d.seen >= 2 and armed != 0 and d.prev2 < 0.0 and d.prev >= 0.0:
            t = i - 2 + _root(d.prev3, d.prev2, d.prev, x, d.seen >= 3)
            armed = 0
            last_t = t
        if d.seen >= 1 and x < -HYSTERESIS * amp:
            armed = 1
    return t, Detector(x, d.prev, d.prev2, amp, armed, min(d.seen + 1, 3), last_t)


@njit(cache=True, nogil=True, error_model="numpy")
def crossing_times(x, start, amp_min, decay):
    """Every upward zero crossing of one carrier, by the rules of the streaming detector.

    Parameters
    ----------
    x : ndarray of float64
        The carrier, the first sample at global index ``start``; NaN/Inf resets the detector.
    start : int
    amp_min, decay : float
        As for :func:`detect`.

    Returns
    -------
    t : ndarray of float64
        The crossing times, fractional global sample indices.
    """
    out = np.empty(len(x) // 2 + 1)
    n = 0
    d = Detector(0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)
    for k in range(len(x)):
        if not np.isfinite(x[k]):
            d = restarted(d, 0, d.last_t)
            continue
        t, d = detect(x[k], start + k, d, amp_min, decay)
        if t == t:
            out[n] = t
            n += 1
    return out[:n]
