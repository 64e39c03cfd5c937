"""Sample-quality checks on the source side: untrusted samples become NaN, and are reported.

Three checks, streaming per channel, exact whatever the chunking (a run of identical values is
held back until it ends or is long enough to call, so the answer never depends on where a
message or chunk boundary falls):

- **nonfinite**: NaN and ±Inf samples are delivered as NaN (an Inf never reaches a kernel).
- **flat**: a run of at least ``flat_s`` seconds (and ``flat_min_samples``) of identical values,
  a stuck sensor or a dead input, is delivered as NaN from its first sample.
- **clipped**: a saturated input. Floating-point channels: a run of at least ``clip_run``
  identical samples at the largest or smallest value the channel has reached (noise makes
  exact repeats at an extreme impossible on an analog input that is not saturated). Integer
  (ADC code) channels: a run of ``clip_run`` samples at a full-scale code (0, 2^k - 1, ±2^(k-1)
  for k = 8..32) that is also the highest (top codes) or lowest (0, -2^(k-1)) code reached —
  quantised codes repeat naturally, so only full scale at the channel's extreme counts (a dip
  flat at code 8191 on a 16-bit probe is not clipping).

A checked channel is delivered as floating point: float32 and float64 keep their type, integer
codes become float64 (exact up to 2^53). See docs/reliability.md for what the chains receive.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from . import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from .chunk import index_to_ns
from .diagnostics import Coalescer
from .settings import settings_record, state_record

# full-scale codes of k-bit converters, unsigned and signed: the top ones clip only as the
# highest code reached, the bottom ones only as the lowest
_FULL_HIGH = np.array(sorted({*(2 ** k - 1 for k in range(8, 33)), *(2 ** (k - 1) - 1 for k in range(8, 33))}),
                      dtype=np.float64)
_FULL_LOW = np.array(sorted({0, *(-(2 ** (k - 1)) for k in range(8, 33))}), dtype=np.float64)


@dataclass(frozen=True)
class QualityConfig:
    """How long a run of identical samples must be to be called flat or clipped."""

    flat_s: float = 0.005         # a stuck sensor or a dead input: identical for this long
    flat_min_samples: int = 64    # ... and for at least this many samples (slow channels)
    clip_run: int = 3             # a saturated input: this many identical samples at the extreme
    merge_s: float = 0.1          # problems of one kind closer than this are reported as one


NONFINITE, FLAT, CLIPPED = 1, 2, 3
#: a checked channel's samples are converted into buffers of about this many seconds, one push
#: after the other, so that processing chunks spanning several messages are views, not copies
BUFFER_S = 1.0
#: ... and of at least this many samples
MIN_BUFFER = 1 << 16
#: buffers kept for reuse once no chunk views them (chunks queued ahead of the chains view a few)
SPARE_BUFFERS = 4

#: the checks' settings for one channel
QUALITY_SETTINGS = np.dtype([
    ("integer", np.int64),     # 1: integer (ADC) codes, which clip only at a full-scale code
    ("flat_len", np.int64),    # identical samples that make a flat run
    ("clip_run", np.int64),    # identical samples at the extreme value that make clipping
])
#: what one channel's checks carry from one pass to the next
QUALITY_STATE = np.dtype([
    ("run_value", np.float64),   # value of a long run already released and still going on (NaN: none)
    ("run_length", np.int64),    # that run's length so far
    ("highest", np.float64),     # the highest value reached so far
    ("lowest", np.float64),      # the lowest value reached so far
])


@njit(cache=True, nogil=True)
def _full_scale(v, highest, lowest):
    """Whether integer code ``v`` is a full-scale code that is also the extreme reached."""
    for f in _FULL_HIGH:
        if v == f and v == highest:
            return True
    for f in _FULL_LOW:
        if v == f and v == lowest:
            return True
    return False


@njit(cache=True, nogil=True)
def quality_kernel(buf, held, new, final, cfg, st, flags):
    """Flag the untrusted samples of one channel's stream, one pass over ``buf``.

    Parameters
    ----------
    buf : ndarray of float, ``held + len(new)`` samples
        The ``held`` samples held back by the last pass (checked, finite), then room for the
        new ones, which are converted into it as they are checked; NaN and ±Inf become NaN.
    held : int
        How many samples at the start of ``buf`` were held back.
    new : ndarray
        The new samples (integer codes or floats).
    final : bool
        A gap or the end of the stream follows: release every sample (no run is held back).
    cfg : record of :data:`QUALITY_SETTINGS`
        The run lengths that make a run flat or clipped; whether the channel holds codes.
    st : record of :data:`QUALITY_STATE`
        Updated: the long run still going on at the end of ``buf``, the highest and lowest
        values reached.
    flags : ndarray of int8, len(buf), zero on entry
        Set to NONFINITE (NaN/Inf), FLAT or CLIPPED per sample.

    Returns
    -------
    released : int
        How many samples of ``buf`` may be released: all but a trailing run of identical values
        still shorter than ``cfg.flat_len`` (all of them if ``final``).
    first_flagged : int
        The first sample flagged (``len(buf)`` if none): most passes flag nothing.

    A run of identical values is counted as it grows (a run continues one released at the end
    of the last pass, ``st.run_value``): at ``clip_run`` samples it is called clipped if its
    value is the extreme reached (at full scale, for codes), at ``flat_len`` flat, from its
    first sample on; most samples end a short run, and pass with no branch taken. (A pass
    that ends on a NaN keeps ``st.run_value``: a long run that a NaN at a message's last sample
    interrupts goes on counting after it, as the checks did when first written.)
    """
    n = len(buf)
    first = n
    for k in range(len(new)):
        buf[held + k] = new[k]
        if not np.isfinite(buf[held + k]):
            buf[held + k] = np.nan
            flags[held + k] = NONFINITE
            first = min(first, held + k)
    flat_len, clip_run, integer = cfg.flat_len, cfg.clip_run, cfg.integer
    highest, lowest = st.highest, st.lowest
    prev, run = st.run_value, st.run_length   # the run up to sample k, its value
    clip = False                              # the run is called clipped
    v = np.nan
    for k in range(n):
        v = buf[k]
        run = run + 1 if v == prev else 1     # (never for NaN: each NaN is a run of its own)
        highest = max(highest, v)             # (numba's max and min, like Python's, keep
        lowest = min(lowest, v)               # the first argument when v is NaN)
        prev = v
        if run >= clip_run and v == v:
            if run >= flat_len:
                if run == flat_len:
                    flags[k + 1 - run:k + 1] = FLAT
                    first = min(first, k + 1 - run)
                else:
                    flags[k] = FLAT
                    first = min(first, k)
            elif run == clip_run:
                if integer:
                    clip = _full_scale(v, highest, lowest)
                else:
                    clip = v == highest or v == lowest
                if clip:
                    flags[k + 1 - run:k + 1] = CLIPPED
                    first = min(first, k + 1 - run)
            elif clip:
                flags[k] = CLIPPED
    if v == v and not final:   # the last run goes on: held back while shorter than flat_len
        if run < flat_len:   # (the extremes count it already: it comes first in the next pass)
            st.run_value, st.run_length = np.nan, 0
            st.highest, st.lowest = highest, lowest
            return n - run, first
        st.run_value, st.run_length = v, run
    st.highest, st.lowest = highest, lowest
    return n, first


@njit(cache=True, nogil=True)
def _quality_of(buf, held, new, final, cfg, st, flags):
    # QualityCheck calls the kernel through this, with its records' one-element arrays: numba
    # takes an array argument in about half the time of a record (one call per message)
    return quality_kernel(buf, held, new, final, cfg[0], st[0], flags)


class QualityCheck:
    """The checks for one channel; :meth:`push` contiguous samples, :meth:`flush` at a gap or the end.

    Parameters
    ----------
    topic : str
        The channel, as its problems name it.
    rate_hz : float
        Its sample rate (run lengths in seconds become samples).
    dtype : numpy dtype
        Its samples' type: integer codes clip only at full scale, and are delivered as float64.
    origin_ns : int
        The recording time of sample index 0 (problems carry recording times).
    coalescer : Coalescer
        Receives the problems found.
    config : QualityConfig
        How long a run must be to be flat or clipped.
    """

    def __init__(self, topic: str, rate_hz: float, dtype: np.dtype, origin_ns: int,
                 coalescer: Coalescer, config: QualityConfig = QualityConfig()):
        self.topic, self.rate_hz, self.origin_ns, self.config = topic, rate_hz, origin_ns, config
        self.coalescer = coalescer
        self.integer = np.dtype(dtype).kind in "iu"
        self.dtype = np.dtype(np.float64) if self.integer else np.dtype(dtype)
        self.flat_len = max(config.flat_min_samples, math.ceil(config.flat_s * rate_hz))
        self.merge = max(1, round(config.merge_s * rate_hz))
        # the samples converted so far lie one after the other in `_buf`; `_buf[_lo:_hi]` is the
        # last run, held back until it ends or is long enough; its first sample is `held_start`
        self._room = max(MIN_BUFFER, math.ceil(BUFFER_S * rate_hz))
        self._buf = np.empty(0, self.dtype)
        self._spares: list[np.ndarray] = []     # the buffers before, reused once nothing views them
        self._lo = self._hi = 0
        self.held_start = 0
        self.settings = settings_record(QUALITY_SETTINGS, integer=self.integer, flat_len=self.flat_len,
                                        clip_run=config.clip_run)
        self.state = state_record(QUALITY_STATE, run_value=np.nan, highest=-np.inf, lowest=np.inf)
        self._cfg, self._st = self.settings.base, self.state.base   # their one-element arrays

    def push(self, start: int, x: np.ndarray) -> tuple[int, np.ndarray]:
        """Check ``x`` (first sample at ``start``); return the samples released ``(start, array)``."""
        h = self._hi - self._lo
        if not h:
            self.held_start = start
        if self._hi + len(x) > len(self._buf):   # another buffer, the held samples first
            new = self._another(h + len(x))
            new[:h] = self._buf[self._lo:self._hi]
            self._spares = [self._buf, *self._spares][:SPARE_BUFFERS]
            self._buf, self._lo, self._hi = new, 0, h
        buf = self._buf[self._lo:self._hi + len(x)]
        self._hi += len(x)
        return self._run(buf, h, x, False)   # x converted into buf as it is checked

    def _another(self, n: int) -> np.ndarray:
        """A buffer of at least ``n`` samples: a spare one that no chunk views any more (its only
        references: the list's, and the call's), else a new one (fresh memory costs a page
        fault per 4 KiB)."""
        for k in range(len(self._spares)):
            if len(self._spares[k]) >= n and sys.getrefcount(self._spares[k]) == 2:
                return self._spares.pop(k)
        return np.empty(max(self._room, n), self.dtype)

    def flush(self) -> tuple[int, np.ndarray]:
        """Release what is held back (a gap or the end closes the last run)."""
        out = self._run(self._buf[self._lo:self._hi], self._hi - self._lo, self._buf[:0], True)
        self.state["run_value"], self.state["run_length"] = np.nan, 0
        self.coalescer.flush(self.topic)
        return out

    def _run(self, buf: np.ndarray, held: int, new: np.ndarray, final: bool) -> tuple[int, np.ndarray]:
        """Check ``buf`` (its first ``held`` samples held back, then ``new`` copied into it);
        release what may be."""
        base = self.held_start
        flags = np.zeros(len(buf), np.int8)
        n, first = _quality_of(buf, held, new, final, self._cfg, self._st, flags)
        self._lo += n
        self.held_start = base + n
        out, flags = buf[:n], flags[:n]
        if first < n:
            for code, kind, what in ((NONFINITE, "nonfinite", "NaN/Inf"),
                                     (FLAT, "flat", "identical samples"),
                                     (CLIPPED, "clipped", "samples at the extreme value")):
                mask = flags == code
                if mask.any():
                    self._report_runs(kind, base, mask, what, None if code == NONFINITE else out)
            out[flags >= FLAT] = np.nan
        return base, out

    def _report_runs(self, kind: str, base: int, mask: np.ndarray, what: str, values=None) -> None:
        """Report the runs of ``mask`` (merged when closer than ``merge_s``)."""
        edges = np.diff(np.r_[0, mask.view(np.int8), 0])
        s, e = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        split = np.flatnonzero(s[1:] - e[:-1] > self.merge) + 1
        for gs, ge in zip(np.split(s, split), np.split(e, split)):
            a, b = int(gs[0]), int(ge[-1])
            n = int(np.sum(ge - gs))
            t0 = index_to_ns(self.origin_ns, base + a, self.rate_hz)
            dur = index_to_ns(self.origin_ns, base + b, self.rate_hz) - t0
            v = "" if values is None else f" (value {float(values[a]):g})"
            self.coalescer.add(kind, self.topic, t0, dur, n, lambda k, m, d, what=what, v=v:
                               f"{m} {what}{v} over {d:.6f} s: delivered as NaN")


__all__ = ["QUALITY_SETTINGS", "QUALITY_STATE", "QualityCheck", "QualityConfig", "quality_kernel"]
