"""A local-linear-trend Kalman filter of the line frequency, and its Rauch–Tung–Striebel pass.

State (f, f'): the level follows a random walk of relative rate q_l (1/√s) and the slope one of
relative rate q_s (1/(s·√s)), so over a step d the prediction is f + f'·d with the covariance
grown by f²·(q_l²·d·[[1, 0], [0, 0]] + q_s²·[[d³/3, d²/2], [d²/2, d]]); a reading z of variance
r updates the level. With q_s = 0 and no slope prior it is a random walk. Each epoch is an
EPOCH record (its prediction, its update and its smoothed state), so that the backward pass
can run over a ring of them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: one epoch of the filter (a ring of them for the smoother)
EPOCH = np.dtype((np.record, [
    ("t", np.int64),                                      # output index it stands for
    ("read", np.int64),                                   # 1: a reading was taken
    ("x0", np.float64), ("x1", np.float64),               # the updated level (Hz) and slope (Hz/s)
    ("p00", np.float64), ("p01", np.float64), ("p11", np.float64),     # and covariance
    ("xp0", np.float64), ("xp1", np.float64),             # the prediction before the reading
    ("pp00", np.float64), ("pp01", np.float64), ("pp11", np.float64),  # and its covariance
    ("s0", np.float64), ("s1", np.float64),               # the smoothed state (last pass)
]))


@njit(cache=True, nogil=True, error_model="numpy")
def start(e, z, r, slope_sd):
    """The first epoch ``e``: level ``z`` of variance ``r``, slope 0 of deviation ``slope_sd``."""
    e.x0, e.x1, e.p00, e.p01, e.p11 = z, 0.0, r, 0.0, slope_sd * slope_sd
    e.xp0, e.xp1, e.pp00, e.pp01, e.pp11 = z, 0.0, np.inf, 0.0, np.inf
    e.s0, e.s1 = e.x0, e.x1


@njit(cache=True, nogil=True, error_model="numpy")
def step(prev, e, d, q_level, q_slope, z, r):
    """Epoch ``e`` from ``prev`` after ``d`` seconds, with the reading ``z`` (variance ``r``) if
    finite: the prediction, then the update (written into ``e``)."""
    f2 = prev.x0 * prev.x0
    ql, qs = q_level * q_level * f2, q_slope * q_slope * f2
    e.xp0, e.xp1 = prev.x0 + d * prev.x1, prev.x1
    e.pp00 = prev.p00 + 2.0 * d * prev.p01 + d * d * prev.p11 + ql * d + qs * d ** 3 / 3.0
    e.pp01 = prev.p01 + d * prev.p11 + qs * d * d / 2.0
    e.pp11 = prev.p11 + qs * d
    e.x0, e.x1, e.p00, e.p01, e.p11 = e.xp0, e.xp1, e.pp00, e.pp01, e.pp11
    if z == z:
        s = e.pp00 + r
        k0, k1 = e.pp00 / s, e.pp01 / s
        e.x0, e.x1 = e.xp0 + k0 * (z - e.xp0), e.xp1 + k1 * (z - e.xp0)
        e.p00, e.p01, e.p11 = e.pp00 - k0 * e.pp00, e.pp01 - k0 * e.pp01, e.pp11 - k1 * e.pp01
    e.s0, e.s1 = e.x0, e.x1


@njit(cache=True, nogil=True, error_model="numpy")
def smooth_back(a, b, d):
    """One Rauch–Tung–Striebel step: ``a``'s smoothed state from its successor ``b`` (``d`` s
    later), a.s = a.x + C·(b.s − b.xp), C = P_a·Fᵀ·P_pred,b⁻¹."""
    if not b.pp00 < np.inf:   # b started the filter afresh: nothing flows back
        a.s0, a.s1 = a.x0, a.x1
        return
    m00, m01 = a.p00 + d * a.p01, a.p01            # P_a·Fᵀ
    m10, m11 = a.p01 + d * a.p11, a.p11
    det = b.pp00 * b.pp11 - b.pp01 * b.pp01
    if not det > 0.0:  # a random walk: slope neither kept nor predicted
        c = m00 / b.pp00
        a.s0, a.s1 = a.x0 + c * (b.s0 - b.xp0), a.x1
        return
    i00, i01, i11 = b.pp11 / det, -b.pp01 / det, b.pp00 / det
    c00, c01 = m00 * i00 + m01 * i01, m00 * i01 + m01 * i11
    c10, c11 = m10 * i00 + m11 * i01, m10 * i01 + m11 * i11
    r0, r1 = b.s0 - b.xp0, b.s1 - b.xp1
    a.s0, a.s1 = a.x0 + c00 * r0 + c01 * r1, a.x1 + c10 * r0 + c11 * r1
