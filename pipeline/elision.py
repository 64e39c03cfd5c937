"""Lossless elision for display: the samples of a series its drawn line does not need.

A line leaves out a sample exactly collinear with its two neighbours, a step series (drawn
step-after) a sample equal to the one before it; what is kept gives every left-out sample back
exactly. The latest sample is held in a state record until its right neighbour arrives, so a
series cut anywhere sends the same samples. :class:`pipeline.decimation.Series` runs it on each
batch, after the min/max decimation.
"""

from __future__ import annotations

import numpy as np

from . import _numba_cache  # noqa: F401  (before numba)
from numba import njit

#: how a series is drawn, which decides what :func:`elide` may leave out
ELIDE_NONE, ELIDE_LINE, ELIDE_STEPS = 0, 1, 2
#: an elision's settings
ELISION_SETTINGS = np.dtype([
    ("shape", np.int64),         # ELIDE_LINE: linear interpolation; ELIDE_STEPS: step after
])
#: the samples an elision holds back until their right neighbour is known
ELISION_STATE = np.dtype([
    ("held", np.int64),          # 0: none; 1: the latest; 2: it and its left neighbour; 3: the
                                 # left neighbour only (the latest was sent at a live flush)
    ("prev_index", np.int64),    # the latest sample's left neighbour (already decided)
    ("last_index", np.int64),    # the latest sample, not yet decided
    ("prev", np.float64),
    ("last", np.float64),
])


@njit(cache=True, nogil=True)
def _exact_difference(a, b):
    """``a - b`` and whether it is exact (TwoSum: the rounding error of ``a + (-b)`` is zero)."""
    d = a - b
    bv = d - a
    err = (a - (d - bv)) + (-b - bv)
    return d, err == 0.0


@njit(cache=True, nogil=True)
def _same(a, b):
    """``a`` and ``b`` have the same bits (finite values: equal, and the same sign for zeros)."""
    return a == b and np.signbit(a) == np.signbit(b)


@njit(cache=True, nogil=True)
def _needless(shape, i0, v0, i1, v1, i2, v2):
    """Whether sample ``(i1, v1)`` between its neighbours adds nothing to the drawn series.

    Lines: the three are finite and exactly collinear — equal values (bit for bit), or equal
    index steps and equal, exactly computed value steps, so ``v1`` is exactly the midpoint and
    linear interpolation between the neighbours gives it back (a -0.0 on a slope is kept). Steps:
    the three are finite and ``v1`` equals ``v0`` (the value a step-after line holds). A NaN and
    its neighbours are kept. The first test rejects most samples of a varying signal at once.
    """
    if shape == ELIDE_STEPS:
        if v1 != v0:
            return False
    elif v1 - v0 != v2 - v1:
        return False
    if not (np.isfinite(v0) and np.isfinite(v1) and np.isfinite(v2)):
        return False
    if shape == ELIDE_STEPS:
        return _same(v0, v1)
    if _same(v0, v1) and _same(v1, v2):
        return True
    if i1 - i0 != i2 - i1 or (v1 == 0.0 and np.signbit(v1)):   # -0.0 would come back as 0.0
        return False
    d1, exact1 = _exact_difference(v1, v0)
    d2, exact2 = _exact_difference(v2, v1)
    return exact1 and exact2 and d1 != 0.0


@njit(cache=True, nogil=True)
def elide(idx, x, final, now, cfg, st, out_idx, out_val):
    """The samples of a series the drawn line needs, in time order.

    Each sample is decided once its right neighbour arrives (:func:`_needless`); the latest
    sample is held back in ``st`` until then, or until ``final``, which keeps it (the series'
    last sample). The first sample is always kept. So the output does not depend on how the
    series is cut into calls. ``now`` (a live viewer's flush) sends the latest sample too, so
    that a flat line reaches the present; it is a true sample, so the line drawn is the same,
    but where ``now`` falls changes what is sent.

    Parameters
    ----------
    idx : ndarray of int64, ascending
        Grid index of each sample.
    x : ndarray of float64
        The samples.
    final : bool
        The series ends here: send the held sample.
    now : bool
        Send the held sample and keep it as the next one's left neighbour.
    cfg : record of :data:`ELISION_SETTINGS`
        ``cfg.shape``: :data:`ELIDE_LINE` or :data:`ELIDE_STEPS`.
    st : record of :data:`ELISION_STATE`
        The held samples; updated.
    out_idx, out_val : ndarray of int64, float64
        Room for ``len(x) + 1`` samples.

    Returns
    -------
    int
        How many samples were written to ``out_idx``/``out_val``.
    """
    shape = cfg.shape
    held, i0, v0, i1, v1 = st.held, st.prev_index, st.prev, st.last_index, st.last
    k = j = 0
    n = len(x)
    if held == 3 and n:   # the latest was sent at a live flush: now the left neighbour
        i1, v1, held, j = idx[0], x[0], 2, 1
    while held < 2 and j < n:   # the series' first samples: the first has no left neighbour
        if held == 1:
            out_idx[k], out_val[k] = i1, v1
            k += 1
        i0, v0, i1, v1 = i1, v1, idx[j], x[j]
        held += 1
        j += 1
    for jj in range(j, n):
        i2, v2 = idx[jj], x[jj]
        if not _needless(shape, i0, v0, i1, v1, i2, v2):
            out_idx[k], out_val[k] = i1, v1
            k += 1
        i0, v0, i1, v1 = i1, v1, i2, v2
    if (final or now) and (held == 1 or held == 2):
        out_idx[k], out_val[k] = i1, v1
        k += 1
        i0, v0, held = i1, v1, 3
    if final:
        held = 0
    st.held, st.prev_index, st.prev, st.last_index, st.last = held, i0, v0, i1, v1
    return k


# Series calls it with its records' one-element arrays (numba takes those faster than records)
@njit(cache=True, nogil=True)
def elide_of(idx, x, final, now, cfg, st, out_idx, out_val):
    return elide(idx, x, final, now, cfg[0], st[0], out_idx, out_val)


__all__ = ["ELIDE_LINE", "ELIDE_NONE", "ELIDE_STEPS", "ELISION_SETTINGS", "ELISION_STATE", "elide",
           "elide_of"]
