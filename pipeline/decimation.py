"""Min/max decimation for display: the extremes of each bucket of the global sample grid.

A series faster than the display budget is cut into buckets of ``bucket`` grid steps
(``index // bucket``, on the global grid, so buckets do not depend on chunking) and each bucket
shows its minimum and maximum, in time order. The open bucket is carried in a state record, so
a stream cut anywhere gives the same output. NaNs are ignored (a bucket of NaNs shows its first
sample).

:class:`Series` buffers one logged series between two sends of the rerun sink, and leaves out
what its drawn line does not need (:mod:`pipeline.elision`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from .chunk import NS_PER_S, indices_to_ns
from .elision import ELIDE_NONE, ELISION_SETTINGS, ELISION_STATE, elide_of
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
        drawn line does not need (:func:`pipeline.elision.elide`, after the decimation); :data:`ELIDE_NONE`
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
            k = elide_of(idx, val, final, now, self._ecfg, self._est, oi, ov)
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


__all__ = ["BUCKET_STATE", "DECIMATION_SETTINGS", "Series", "grid_ns", "minmax_events", "minmax_regular"]
