"""Messages onto the global sample grid, re-cut into processing chunks: what both sources share.

A recording's ``SampleChunk`` messages are cut wherever the logger flushed. :class:`Rechunker`
decodes each one, places it on its channel's grid (index 0 is the recording origin, so channels
of one rate from one clock share indices), reports what does not fit (gaps, overlaps, rate
changes, undecodable messages, a ``t0_ns`` far from the log time), runs the sample-quality
checks of :mod:`pipeline.quality` and releases chunks whose boundaries fall on multiples of
``chunk_ms`` on the global grid. So the chunks depend on the samples only, not on how the file
was written or read: :class:`pipeline.mcap_source.McapSource` (a finished file) and
:class:`pipeline.follow.FollowSource` (a growing one) feed it their messages and yield the same.
``BladePassages`` messages become :class:`~pipeline.chunk.EventChunk` s on a 1 GHz grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from .chunk import Chunk, EventChunk, NS_PER_S, index_to_ns, ns_to_index
from .codec import CodecError, decode_passages, decode_samples
from .diagnostics import Coalescer
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK
from .quality import QualityCheck, QualityConfig

#: a message whose t0_ns is further than this from its log time is damaged
MAX_T0_SKEW_NS = NS_PER_S
#: the plausible sampling rates: bench signals are sampled at a few Hz (set-points, truth) to a
#: few MHz (eddy-current probes); a rate outside is a damaged field (1e-300 overflows the
#: recording clock, 1e15 would make a chain loop for hours)
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 100e6
#: the tolerance of the time-to-index rounding at ``--start``/``--end`` (in samples): a bound
#: that lies on a sample, up to float error, includes it
BOUND_EPS = 1e-9


def message_problem(t0_ns: int, rate_hz: float, log_time: int, origin_ns: int | None = None) -> str | None:
    """Why a decoded SampleChunk message cannot be placed on a grid (None: it can)."""
    if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:   # NaN fails too
        return f"rate_hz {rate_hz:g} is outside {MIN_RATE_HZ:g} Hz .. {MAX_RATE_HZ:g} Hz"
    if abs(t0_ns - log_time) > MAX_T0_SKEW_NS:
        return f"t0_ns {t0_ns} is {(t0_ns - log_time) / NS_PER_S:g} s away from the message's log time"
    if origin_ns is not None and t0_ns < origin_ns:
        return (f"t0_ns {t0_ns} is {(origin_ns - t0_ns) / NS_PER_S:g} s before the recording's "
                "origin (its earliest log time)")
    return None


@dataclass
class ChannelState:
    """What has been read of one channel: its grid, counts, gaps, and the samples held back."""

    topic: str
    schema: str
    rate_hz: float = 0.0
    unit: str = ""
    dtype: str = ""
    next_index: int | None = None     # grid index after the last sample read
    messages: int = 0
    samples: int = 0
    first_index: int | None = None
    gaps: list[tuple[int, int]] = field(default_factory=list)  # (index, missing samples)
    overlaps: int = 0
    pending: list[np.ndarray] = field(default_factory=list)    # read, not yet released
    pending_start: int = 0
    max_span_ns: int = 0              # the longest message
    first_ns: int | None = None       # events: the earliest passage time
    last_ns: int = 0                  # events: the latest passage time


class Rechunker:
    """Decode messages, place them on the global grid and cut processing chunks (module docstring).

    Feed it a recording's messages in time order (:meth:`samples`, :meth:`events`), then
    :meth:`flush` at the end; :attr:`channels` tells what was read of each channel.

    Parameters
    ----------
    origin_ns : int
        The recording time of sample index 0.
    problems : Coalescer
        Receives what does not fit (gaps, overlaps, rate changes, undecodable messages) and what
        the sample checks find.
    chunk_ms : float, optional
        Processing chunks of this length on the global grid; None: each message's samples as
        they come.
    quality : bool or iterable of str
        The sample checks on every channel (True) or on these: those channels come out as
        floats with NaN for untrusted samples.
    quality_config : QualityConfig
        How long a run must be to be flat or clipped.
    lo_ns, hi_ns : int, optional
        Keep only the samples and passages in this range of recording time.
    on_gap : callable, optional
        Called ``(topic, index, missing_samples)`` for each gap.
    """

    def __init__(self, origin_ns: int, problems: Coalescer, *, chunk_ms: float | None = None,
                 quality: bool | Iterable[str] = False, quality_config: QualityConfig = QualityConfig(),
                 lo_ns: int | None = None, hi_ns: int | None = None,
                 on_gap: Callable[[str, int, int], None] | None = None):
        self.origin_ns, self.problems, self.chunk_ms = origin_ns, problems, chunk_ms
        self.quality = bool(quality) if quality is True or not quality else set(quality)
        self.quality_config, self.lo_ns, self.hi_ns, self.on_gap = quality_config, lo_ns, hi_ns, on_gap
        self.channels: dict[str, ChannelState] = {}
        self._checks: dict[str, QualityCheck] = {}

    def samples(self, topic: str, data: bytes, log_time: int) -> Iterator[Chunk]:
        """Place one SampleChunk message on its channel's grid; yield the chunks it completes."""
        try:
            t0, rate, unit, x = decode_samples(data)
        except CodecError as e:
            self.problems.note("bad_message", topic, log_time, f"not a valid SampleChunk ({e}): skipped")
            return
        why = message_problem(t0, rate, log_time, self.origin_ns)
        if why is not None:
            self.problems.note("bad_message", topic, log_time, f"{why}: skipped")
            return
        st = self._state(topic, SAMPLE_CHUNK)
        if st.messages and rate != st.rate_hz:
            span = round(len(x) * NS_PER_S / rate)
            self.problems.note("rate_change", topic, t0, f"rate {rate:g} Hz instead of "
                               f"{st.rate_hz:g} Hz: skipped", span, len(x))
            return
        st.rate_hz, st.unit, st.dtype = rate, unit, x.dtype.str
        st.messages += 1
        st.max_span_ns = max(st.max_span_ns, round(len(x) * NS_PER_S / rate))
        start = ns_to_index(self.origin_ns, t0, rate)
        lo = self._lo_index(rate)
        if st.next_index is not None and start != st.next_index:
            st.next_index = max(st.next_index, lo)   # before --start nothing is missing
            if start > st.next_index:
                yield from self._gap(st, start)
            elif start < st.next_index:  # overlap: keep what was already read
                cut = min(len(x), st.next_index - start)
                if start + cut > lo:
                    st.overlaps += 1
                    self.problems.note("overlap", topic, t0, f"{cut} samples repeat time already "
                                       "read: dropped", round(cut * NS_PER_S / rate), cut)
                x, start = x[cut:], start + cut
        end = start + len(x)
        start, x = self._in_range(start, x, rate)
        st.samples += len(x)
        if st.first_index is None and len(x):
            st.first_index = start
        if st.next_index is None:
            st.pending_start = start
        st.next_index = max(end, st.next_index or 0)
        if len(x):
            qc = self._check(st, x.dtype)
            if qc is not None:
                start, x = qc.push(start, x)
            if not st.pending:
                st.pending_start = start
            if len(x):
                st.pending.append(x)
        yield from self._cut(st)

    def events(self, topic: str, data: bytes, log_time: int) -> EventChunk | None:
        """One BladePassages message as an event chunk (None if it does not decode)."""
        try:
            cols = decode_passages(data)
        except CodecError as e:
            self.problems.note("bad_message", topic, log_time, f"not a valid BladePassages ({e}): skipped")
            return None
        st = self._state(topic, BLADE_PASSAGES)
        st.messages += 1
        t = cols.get("t_ns", np.empty(0, np.int64))
        keep = np.ones(len(t), bool)
        if self.lo_ns is not None:
            keep &= t >= self.lo_ns
        if self.hi_ns is not None:
            keep &= t < self.hi_ns
        cols = {k: v[keep] for k, v in cols.items()}
        n = int(keep.sum())
        st.samples += n
        if n:
            st.last_ns = max(st.last_ns, int(cols["t_ns"][-1]))
            first = int(cols["t_ns"][0])
            st.first_ns = first if st.first_ns is None else min(st.first_ns, first)
        # events carry ns times; index them on a 1 GHz grid so index == t_ns - origin
        cols["index"] = cols.get("t_ns", np.empty(0, np.int64)) - self.origin_ns
        stop = int(cols["index"][-1]) + 1 if n else 0
        return EventChunk(topic, cols, float(NS_PER_S), stop, "BladePassages", self.origin_ns)

    def flush(self) -> Iterator[Chunk]:
        """Release everything held back, on every channel (at the end of the recording)."""
        for st in self.channels.values():
            yield from self._flush(st)

    def end_ns(self, st: ChannelState) -> int:
        """When a channel's data stop: after its last sample, or at its last passage."""
        if st.schema != SAMPLE_CHUNK or st.next_index is None:
            return st.last_ns
        return index_to_ns(self.origin_ns, st.next_index, st.rate_hz)

    # -- one channel ------------------------------------------------------------------------
    def _state(self, topic: str, schema: str) -> ChannelState:
        st = self.channels.get(topic)
        if st is None:
            st = self.channels[topic] = ChannelState(topic, schema)
        return st

    def _check(self, st: ChannelState, dtype) -> QualityCheck | None:
        if not self.quality or (self.quality is not True and st.topic not in self.quality):
            return None
        qc = self._checks.get(st.topic)
        if qc is None:
            qc = self._checks[st.topic] = QualityCheck(
                st.topic, st.rate_hz, dtype, self.origin_ns, self.problems, self.quality_config)
        return qc

    def _gap(self, st: ChannelState, start: int) -> Iterator[Chunk]:
        """Samples missing before grid index ``start``: report, and release what came before."""
        missing = start - st.next_index
        st.gaps.append((st.next_index, missing))
        if self.on_gap:
            self.on_gap(st.topic, st.next_index, missing)
        t_gap = index_to_ns(self.origin_ns, st.next_index, st.rate_hz)
        self.problems.note("gap", st.topic, t_gap, f"{missing} samples ({missing / st.rate_hz:.6f} s) "
                           "missing", index_to_ns(self.origin_ns, start, st.rate_hz) - t_gap, missing)
        yield from self._flush(st)

    def _in_range(self, start: int, x: np.ndarray, rate: float) -> tuple[int, np.ndarray]:
        """The samples of ``x`` (first at grid index ``start``) within ``lo_ns``..``hi_ns``."""
        lo = self._lo_index(rate)
        if start < lo:
            x, start = x[max(0, min(len(x), lo - start)):], max(start, lo)
        if self.hi_ns is not None:
            hi = math.ceil((self.hi_ns - self.origin_ns) * rate / NS_PER_S - BOUND_EPS)
            x = x[:max(0, hi - start)]
        return start, x

    def _lo_index(self, rate: float) -> int:
        """The first grid index at or after ``lo_ns`` (0 without one)."""
        if self.lo_ns is None:
            return 0
        return math.ceil((self.lo_ns - self.origin_ns) * rate / NS_PER_S - BOUND_EPS)

    def _chunk_len(self, rate: float) -> int:
        if self.chunk_ms is None:
            return 0
        return max(1, round(rate * self.chunk_ms / 1000.0))

    def _cut(self, st: ChannelState, final: bool = False) -> Iterator[Chunk]:
        """Release pending samples up to the last chunk boundary on the global grid (all if final)."""
        if not st.pending:
            return
        n = self._chunk_len(st.rate_hz)
        end = st.pending_start + sum(len(a) for a in st.pending)
        cut = end if (n == 0 or final) else (end // n) * n
        if cut <= st.pending_start:
            return
        edges = np.cumsum([st.pending_start] + [len(a) for a in st.pending])
        k = st.pending_start
        while k < cut:
            nxt = cut if n == 0 else min(cut, (k // n + 1) * n)
            yield Chunk(st.topic, k, st.rate_hz, _take(st.pending, edges, k, nxt), st.unit, self.origin_ns)
            k = nxt
        st.pending = _views(st.pending, edges, cut, end)
        st.pending_start = cut

    def _flush(self, st: ChannelState) -> Iterator[Chunk]:
        """Release everything held for ``st`` (at a gap, and at the end)."""
        qc = self._checks.get(st.topic)
        if qc is not None:
            start, x = qc.flush()
            if len(x):
                if not st.pending:
                    st.pending_start = start
                st.pending.append(x)
        yield from self._cut(st, final=True)


def _views(parts: list[np.ndarray], edges: np.ndarray, lo: int, hi: int) -> list[np.ndarray]:
    """The pieces of ``parts`` (part j covering ``edges[j]..edges[j+1]``) between ``lo`` and ``hi``."""
    out = []
    for j, a in enumerate(parts):
        a0, a1 = int(edges[j]), int(edges[j + 1])
        if a1 > lo and a0 < hi:
            out.append(a[max(lo, a0) - a0: min(hi, a1) - a0])
    return out


def _take(parts: list[np.ndarray], edges: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Samples ``lo..hi`` of ``parts`` as one array: a view when they lie in one part, or one
    after the other in one array (a checked channel's: :class:`pipeline.quality.QualityCheck`)."""
    pieces = _views(parts, edges, lo, hi)
    if len(pieces) == 1:
        return pieces[0]
    joined = _adjacent(pieces)
    return np.concatenate(pieces) if joined is None else joined


def _adjacent(pieces: list[np.ndarray]) -> np.ndarray | None:
    """One view of the array that holds ``pieces`` one right after the other (None: they do not)."""
    base = pieces[0].base
    if not isinstance(base, np.ndarray) or base.ndim != 1 or not base.flags.c_contiguous:
        return None
    at = pieces[0].__array_interface__["data"][0]
    first = (at - base.__array_interface__["data"][0]) // base.itemsize
    for p in pieces:
        if (p.base is not base or p.dtype != base.dtype or not p.flags.c_contiguous
                or p.__array_interface__["data"][0] != at):
            return None
        at += p.nbytes
    return base[first:first + sum(len(p) for p in pieces)]


__all__ = ["ChannelState", "MAX_RATE_HZ", "MAX_T0_SKEW_NS", "MIN_RATE_HZ", "Rechunker", "message_problem"]
