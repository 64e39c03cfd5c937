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
  for k = 8..32) — quantised codes repeat naturally, so only a full-scale code counts.

A checked channel is delivered as floating point: float32 and float64 keep their type, integer
codes become float64 (exact up to 2^53). See docs/reliability.md for what the chains receive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .chunk import index_to_ns
from .diagnostics import Coalescer

_FULL_SCALE = np.array(sorted({0, *(2 ** k - 1 for k in range(8, 33)),
                               *(-(2 ** (k - 1)) for k in range(8, 33)),
                               *(2 ** (k - 1) - 1 for k in range(8, 33))}), dtype=np.float64)


@dataclass(frozen=True)
class QualityConfig:
    flat_s: float = 0.005
    flat_min_samples: int = 64
    clip_run: int = 3
    merge_s: float = 0.1   # problems of one kind closer than this are reported as one


class QualityCheck:
    """The checks for one channel; :meth:`push` contiguous samples, :meth:`flush` at a gap or the end."""

    def __init__(self, topic: str, rate_hz: float, dtype: np.dtype, origin_ns: int,
                 coalescer: Coalescer, config: QualityConfig = QualityConfig()):
        self.topic, self.rate_hz, self.origin_ns, self.config = topic, rate_hz, origin_ns, config
        self.coalescer = coalescer
        self.integer = np.dtype(dtype).kind in "iu"
        self.dtype = np.dtype(np.float64) if self.integer else np.dtype(dtype)
        self.flat_len = max(config.flat_min_samples, math.ceil(config.flat_s * rate_hz))
        self.merge = max(1, round(config.merge_s * rate_hz))
        self.held = np.empty(0, self.dtype)
        self.held_start = 0
        self.run_value = np.nan   # value of a long run already released (still going on)
        self.run_released = 0
        self.hi, self.lo = -np.inf, np.inf

    def push(self, start: int, x: np.ndarray) -> tuple[int, np.ndarray]:
        """Check ``x`` (first sample at ``start``); return the samples released ``(start, array)``."""
        x = np.array(x, dtype=self.dtype)
        bad = ~np.isfinite(x)
        if bad.any():
            x[bad] = np.nan
            self._report_runs("nonfinite", start, bad, "NaN/Inf")
        if not len(self.held):
            self.held_start = start
        buf = np.concatenate([self.held, x]) if len(self.held) else x
        base = self.held_start
        if not len(buf):
            return base, buf
        starts = np.flatnonzero(buf[1:] != buf[:-1]) + 1
        starts = np.r_[0, starts]
        lengths = np.diff(np.r_[starts, len(buf)])
        total = lengths.copy()
        if buf[0] == self.run_value:
            total[0] += self.run_released
        if total[-1] >= self.flat_len:      # a long run at the end: call it now, keep its value
            n_eval = len(starts)
            self.run_value, self.run_released = buf[-1], int(total[-1])
            self.held = np.empty(0, self.dtype)
        else:                                # hold the last run back until it ends
            n_eval = len(starts) - 1
            self.run_value, self.run_released = np.nan, 0
            self.held = buf[starts[-1]:].copy()
            self.held_start = base + int(starts[-1])
        released = int(starts[n_eval]) if n_eval < len(starts) else len(buf)
        out = buf[:released]
        self._mark(base, out, starts[:n_eval], lengths[:n_eval], total[:n_eval])
        return base, out

    def flush(self) -> tuple[int, np.ndarray]:
        """Release what is held back (a gap or the end closes the last run)."""
        out, base = self.held, self.held_start
        self.held = np.empty(0, self.dtype)
        self.held_start = base + len(out)
        if len(out):
            starts, lengths = np.array([0]), np.array([len(out)])
            self._mark(base, out, starts, lengths, lengths)
        self.run_value, self.run_released = np.nan, 0
        self.coalescer.flush(self.topic)
        return base, out

    def _mark(self, base: int, buf: np.ndarray, starts, lengths, total) -> None:
        if not len(buf):
            return
        values = buf[starts]
        finite = np.isfinite(values)
        flat = finite & (total >= self.flat_len)
        if self.integer:
            clip = finite & ~flat & (total >= self.config.clip_run) & np.isin(values, _FULL_SCALE)
        else:
            hi = np.fmax.accumulate(np.r_[self.hi, buf])[1:]
            lo = np.fmin.accumulate(np.r_[self.lo, buf])[1:]
            last = starts + lengths - 1
            clip = (finite & ~flat & (total >= self.config.clip_run)
                    & ((values == hi[last]) | (values == lo[last])))
        with np.errstate(invalid="ignore"):
            if len(buf) and np.isfinite(buf).any():
                self.hi, self.lo = max(self.hi, np.nanmax(buf)), min(self.lo, np.nanmin(buf))
        for kind, sel, what in (("flat", flat, "identical samples"),
                                ("clipped", clip, "samples at the extreme value")):
            if sel.any():
                mask = np.repeat(sel, lengths)
                self._report_runs(kind, base, mask, what, values=np.repeat(values, lengths))
                buf[mask] = np.nan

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
            v = "" if values is None else f" (value {values[a]:g})"
            self.coalescer.add(kind, self.topic, t0, dur, n, lambda k, m, d, what=what, v=v:
                               f"{m} {what}{v} over {d:.6f} s: delivered as NaN")


__all__ = ["QualityCheck", "QualityConfig"]
