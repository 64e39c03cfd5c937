"""Min/max decimation for display: the extremes of each bucket of the global sample grid.

A series faster than the display budget is cut into buckets of ``bucket`` grid steps
(``index // bucket``, on the global grid, so buckets do not depend on chunking) and each bucket
shows its minimum and maximum, in time order. The open bucket is carried in a state record, so
a stream cut anywhere gives the same output. NaNs are ignored (a bucket of NaNs shows its first
sample).

Lossless elision (:func:`elide`) then leaves out the samples the drawn line does not need: a
sample exactly collinear with its two neighbours (a line), or equal to the one before it (a step
series). :class:`Series` buffers one logged series between two sends of the rerun sink.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from .chunk import NS_PER_S, indices_to_ns
from .settings import settings_record, state_record

#: a decimation's settings
DECIMATION_SETTINGS = np.dtype([
    ("bucket", np.int64),        # grid steps per bucket
])
#: the bucket being filled
BUCKET_STATE = np.dtype([
    ("end", np.int64),           # first grid index past the open bucket
    ("lo_index", np.int64),      # index of the minimum so far (-1: none, every sample NaN)
    ("hi_index", np.int64),      # index of the maximum so far
    ("first_index", np.int64),   # index of the bucket's first sample
    ("open", np.int64),          # 1 while a bucket is open
    ("lo", np.float64),          # the minimum so far
    ("hi", np.float64),          # the maximum so far
    ("first", np.float64),       # the bucket's first sample (shown if every sample is NaN)
])


@njit(cache=True, nogil=True)
def _open_bucket(st, idx, bucket, v):
    """Open the bucket holding grid index ``idx``, whose first sample is ``v``; return its end."""
    st.end = (idx // bucket + 1) * bucket
    st.first_index = idx
    st.open = 1
    st.first = v
    return st.end


@njit(cache=True, nogil=True)
def _close_bucket(st, lo, hi, lo_i, hi_i, out_idx, out_val, k):
    """Close the open bucket, whose extremes are ``lo`` at ``lo_i`` and ``hi`` at ``hi_i``: write
    them in time order at ``out_*[k:]`` (every sample NaN: its first) and return the new ``k``."""
    st.open = 0
    if lo_i < 0:
        out_idx[k], out_val[k] = st.first_index, st.first
        return k + 1
    if lo_i == hi_i:
        out_idx[k], out_val[k] = lo_i, lo
        return k + 1
    if lo_i < hi_i:
        out_idx[k], out_val[k], out_idx[k + 1], out_val[k + 1] = lo_i, lo, hi_i, hi
    else:
        out_idx[k], out_val[k], out_idx[k + 1], out_val[k + 1] = hi_i, hi, lo_i, lo
    return k + 2


@njit(cache=True, nogil=True)
def minmax_regular(x, start, cfg, st, out_idx, out_val):
    """Min/max decimation of samples at grid indices ``start, start + 1, …``.

    Parameters
    ----------
    x : ndarray of float
        The samples, the first at grid index ``start``.
    start : int
        Grid index of ``x[0]``.
    cfg : record of :data:`DECIMATION_SETTINGS`
        ``cfg.bucket``: grid steps per bucket.
    st : record of :data:`BUCKET_STATE`
        The open bucket; updated.
    out_idx, out_val : ndarray of int64, float64
        Room for the extremes of every bucket ``x`` closes: two per bucket.

    Returns
    -------
    int
        How many extremes were written to ``out_idx``/``out_val`` (in time order).
    """
    bucket = cfg.bucket
    k = 0
    j = 0
    n = len(x)
    # the open bucket in locals over the loop (numba cannot keep record fields in registers)
    is_open, end = st.open, st.end
    lo, hi, lo_i, hi_i = st.lo, st.hi, st.lo_index, st.hi_index
    while j < n:
        if is_open == 0 or start + j >= end:
            if is_open:
                k = _close_bucket(st, lo, hi, lo_i, hi_i, out_idx, out_val, k)
            end, is_open = _open_bucket(st, start + j, bucket, x[j]), 1
            lo, hi, lo_i, hi_i = np.inf, -np.inf, -1, -1
        stop = min(n, end - start)
        for jj in range(j, stop):
            v = x[jj]
            if v < lo:
                lo, lo_i = v, start + jj
            if v > hi:
                hi, hi_i = v, start + jj
        j = stop
    st.lo, st.hi, st.lo_index, st.hi_index = lo, hi, lo_i, hi_i
    return k


@njit(cache=True, nogil=True)
def minmax_events(x, idx, cfg, st, out_idx, out_val):
    """:func:`minmax_regular` for samples at irregular grid indices.

    Parameters
    ----------
    x : ndarray of float64
        The samples.
    idx : ndarray of int64, ascending
        Grid index of each sample.
    cfg, st, out_idx, out_val
        As for :func:`minmax_regular`; ``out_*`` need room for the extremes of one closed
        bucket per sample and one more.

    Returns
    -------
    int
        How many extremes were written to ``out_idx``/``out_val``.
    """
    bucket = cfg.bucket
    k = 0
    is_open, end = st.open, st.end
    lo, hi, lo_i, hi_i = st.lo, st.hi, st.lo_index, st.hi_index
    for j in range(len(x)):
        at, v = idx[j], x[j]
        if is_open == 0 or at >= end:
            if is_open:
                k = _close_bucket(st, lo, hi, lo_i, hi_i, out_idx, out_val, k)
            end, is_open = _open_bucket(st, at, bucket, v), 1
            lo, hi, lo_i, hi_i = np.inf, -np.inf, -1, -1
        if v < lo:
            lo, lo_i = v, at
        if v > hi:
            hi, hi_i = v, at
    st.lo, st.hi, st.lo_index, st.hi_index = lo, hi, lo_i, hi_i
    return k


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


# Series calls the kernels through these, with its records' one-element arrays: numba takes an
# array argument in about half the time of a record (0.8 against 1.5 µs a call), which is a few
# per cent of the rerun sink on a replay (one call per series and chunk, 50 per-blade series)
@njit(cache=True, nogil=True)
def _regular_of(x, start, cfg, st, out_idx, out_val):
    return minmax_regular(x, start, cfg[0], st[0], out_idx, out_val)


@njit(cache=True, nogil=True)
def _events_of(x, idx, cfg, st, out_idx, out_val):
    return minmax_events(x, idx, cfg[0], st[0], out_idx, out_val)


@njit(cache=True, nogil=True)
def _elide_of(idx, x, final, now, cfg, st, out_idx, out_val):
    return elide(idx, x, final, now, cfg[0], st[0], out_idx, out_val)


@njit(cache=True, nogil=True)
def _close_of(st, out_idx, out_val):
    """Close the open bucket with the extremes kept in ``st[0]`` (at the end of a series)."""
    s = st[0]
    return _close_bucket(s, s.lo, s.hi, s.lo_index, s.hi_index, out_idx, out_val, 0)


def _run_indices(starts: list[int], runs: list[np.ndarray]) -> np.ndarray:
    """Grid indices of the samples of runs starting at ``starts``: one ``arange`` if they abut."""
    stop = starts[-1] + len(runs[-1])
    if stop - starts[0] == sum(len(r) for r in runs):
        return np.arange(starts[0], stop, dtype=np.int64)
    return np.concatenate([np.arange(s, s + len(r), dtype=np.int64) for s, r in zip(starts, runs)])


def grid_ns(idx: np.ndarray, rate_hz: float) -> np.ndarray:
    """:func:`~pipeline.chunk.indices_to_ns` from origin 0; one multiply when the step is whole ns."""
    if float(rate_hz).is_integer() and NS_PER_S % int(rate_hz) == 0:
        return idx * (NS_PER_S // int(rate_hz))
    return indices_to_ns(0, idx, rate_hz)


@dataclass
class Series:
    """One logged scalar series: the samples ready to send, and its decimation state.

    Parameters
    ----------
    entity : str
        The entity path the series is logged at.
    rate_hz : float
        The rate of the grid its indices are on (events: 1 GHz, index = ns since the origin).
    bucket : int
        Grid steps per min/max bucket; 0 keeps every sample.
    shape : int
        How the series is drawn: :data:`ELIDE_LINE` or :data:`ELIDE_STEPS` leave out what the
        drawn line does not need (:func:`elide`, after the decimation); :data:`ELIDE_NONE`
        sends every (decimated) sample.
    """

    entity: str
    rate_hz: float            # grid of the indices (events: 1 GHz, index = ns since origin)
    bucket: int               # grid steps per min/max bucket; 0 = keep every sample
    shape: int = ELIDE_NONE   # how it is drawn: what elide may leave out
    idx: list = field(default_factory=list)   # index arrays; unbucketed runs: each run's start
    val: list = field(default_factory=list)
    count: int = 0            # samples buffered (before the elision)

    def __post_init__(self):
        self.settings = settings_record(DECIMATION_SETTINGS, bucket=self.bucket)
        self.state = state_record(BUCKET_STATE)
        self._cfg, self._st = self.settings.base, self.state.base   # their one-element arrays
        self._ecfg = settings_record(ELISION_SETTINGS, shape=self.shape).base
        self._est = state_record(ELISION_STATE).base

    def _out(self, buckets: int) -> tuple[np.ndarray, np.ndarray]:
        """Room for the extremes of ``buckets`` closed buckets (two each)."""
        return np.empty(2 * buckets, np.int64), np.empty(2 * buckets, np.float64)

    def _keep(self, idx: np.ndarray, val: np.ndarray) -> None:
        if len(idx):
            self.idx.append(idx)
            self.val.append(val)
            self.count += len(idx)

    def add_run(self, start: int, x: np.ndarray) -> None:
        """Samples ``start, start + 1, …`` of the grid."""
        if not len(x):
            return
        if not self.bucket:   # kept as (start, samples) runs; their indices made once, in take
            self.idx.append(int(start))
            self.val.append(x)
            self.count += len(x)
            return
        oi, ov = self._out(len(x) // self.bucket + 2)   # the one open before, and each passed
        k = _regular_of(x, start, self._cfg, self._st, oi, ov)
        self._keep(oi[:k], ov[:k])

    def add_events(self, idx: np.ndarray, x: np.ndarray) -> None:
        """Irregular samples at grid indices ``idx`` (ascending)."""
        if not len(x):
            return
        if not self.bucket:
            self._keep(np.asarray(idx, np.int64), np.asarray(x, np.float64))
            return
        oi, ov = self._out(len(x) + 1)                  # events: each may close a bucket
        k = _events_of(np.asarray(x, np.float64), np.asarray(idx, np.int64), self._cfg, self._st, oi, ov)
        self._keep(oi[:k], ov[:k])

    def take(self, final: bool, now: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(grid indices, float64 values) ready to send; ``final`` closes the open bucket and
        sends the sample the elision holds back, ``now`` (a live flush) sends that sample too."""
        if final and self.bucket and self.state["open"]:
            oi, ov = self._out(1)
            k = _close_of(self._st, oi, ov)
            self._keep(oi[:k], ov[:k])
        idx, val = self._buffered()
        if self.shape and (len(idx) or final or now):
            oi, ov = np.empty(len(idx) + 1, np.int64), np.empty(len(idx) + 1, np.float64)
            k = _elide_of(idx, val, final, now, self._ecfg, self._est, oi, ov)
            idx, val = oi[:k], ov[:k]
        return idx, val

    def _buffered(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffered samples as (grid indices, float64 values); the buffer emptied."""
        if not self.count:
            return np.empty(0, np.int64), np.empty(0)
        if np.ndim(self.idx[0]) == 0:
            idx = _run_indices(self.idx, self.val)
        else:
            idx = self.idx[0] if len(self.idx) == 1 else np.concatenate(self.idx)
        val = np.concatenate(self.val, dtype=np.float64)
        self.idx, self.val, self.count = [], [], 0
        return idx, val


__all__ = ["BUCKET_STATE", "DECIMATION_SETTINGS", "ELIDE_LINE", "ELIDE_NONE", "ELIDE_STEPS",
           "ELISION_SETTINGS", "ELISION_STATE", "Series", "elide", "grid_ns", "minmax_events",
           "minmax_regular"]
