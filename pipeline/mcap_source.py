"""MCAP source: a bench recording read as a stream of chunks, in time order, never whole.

Each ``SampleChunk`` message becomes a :class:`Chunk` placed on its channel's sample grid, whose
index 0 is the recording origin (the earliest message time), so channels of one rate from one
clock share indices. Messages are re-cut into processing chunks of ``chunk_ms`` whose boundaries
fall on multiples of the chunk length on the global grid. ``BladePassages`` messages become
:class:`EventChunk` s.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
from mcap.reader import make_reader

from .chunk import Chunk, EventChunk, NS_PER_S, index_to_ns, ns_to_index
from .codec import CodecError, decode_passages, decode_samples
from .diagnostics import Coalescer, Diagnostic
from .errors import UserError
from .mcap_scan import McapScan, Problem, time_ordered
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK
from .quality import QualityCheck, QualityConfig

RIG_ATTACHMENT = "rig.toml"
#: messages are assumed shorter than this when seeking to ``--start``
MAX_MESSAGE_SPAN_NS = 10 * NS_PER_S
#: a message whose t0_ns is further than this from its log time is damaged
MAX_T0_SKEW_NS = NS_PER_S
#: a channel ending this much (or one message span) before the others is reported
MIN_EARLY_END_NS = NS_PER_S // 20


class RecordingError(UserError, ValueError):
    """The file is not a readable recording, or lacks what was asked of it."""


@dataclass
class ChannelState:
    topic: str
    schema: str
    rate_hz: float = 0.0
    unit: str = ""
    dtype: str = ""
    next_index: int | None = None
    messages: int = 0
    samples: int = 0
    first_index: int | None = None
    gaps: list[tuple[int, int]] = field(default_factory=list)  # (index, missing samples)
    overlaps: int = 0
    pending: list[np.ndarray] = field(default_factory=list)
    pending_start: int = 0
    max_span_ns: int = 0
    last_ns: int = 0


def _open(path: Path):
    try:
        f = open(path, "rb")
    except OSError as e:
        raise RecordingError(f"{path}: cannot open: {e.strerror}") from None
    head = f.read(8)
    if head[:5] != b"\x89MCAP":
        f.close()
        raise RecordingError(f"{path}: not an MCAP file")
    f.seek(0)
    return f


class McapSource:
    """Iterate a recording's chunks. ``topics=None`` reads every SampleChunk/BladePassages channel.

    ``start_s``/``end_s`` select a time range relative to the recording origin; ``on_gap`` is
    called ``(topic, index, missing_samples)`` for each gap found. Damage never raises once the
    file is open: each problem becomes a :class:`~pipeline.diagnostics.Diagnostic`, passed to
    ``on_problem`` and kept in :attr:`diagnostics`, and the trusted rest is delivered.
    ``quality`` (True, or the topics to check) turns on the sample checks of
    :mod:`pipeline.quality`: those channels are delivered as floats with NaN for untrusted samples.
    """

    def __init__(self, path: str | Path, topics=None, *, start_s: float | None = None,
                 end_s: float | None = None, chunk_ms: float | None = None,
                 on_gap: Callable[[str, int, int], None] | None = None,
                 on_problem: Callable[[Diagnostic], None] | None = None,
                 quality: bool | Iterable[str] = False, quality_config: QualityConfig = QualityConfig()):
        self.path = Path(path)
        self.topics = None if topics is None else list(topics)
        self.start_s, self.end_s, self.chunk_ms = start_s, end_s, chunk_ms
        self.on_gap, self.on_problem = on_gap, on_problem
        self.quality, self.quality_config = quality, quality_config
        self.channels: dict[str, ChannelState] = {}
        self.diagnostics: list[Diagnostic] = []
        self._read_summary()
        self._check_topics()

    def _read_summary(self) -> None:
        with _open(self.path) as f:
            self.summary = None
            try:
                self.summary = make_reader(f).get_summary()
            except Exception:  # no footer, or a damaged summary: read linearly
                self.summary = None
            self.available: dict[str, str] = {}
            self.origin_ns: int | None = None
            self.end_ns: int | None = None
            if self.summary is not None and self.summary.chunk_indexes:
                s = self.summary
                for ch in s.channels.values():
                    schema = s.schemas.get(ch.schema_id)
                    self.available[ch.topic] = schema.name if schema else ""
                self.origin_ns = min(c.message_start_time for c in s.chunk_indexes)
                self.end_ns = max(c.message_end_time for c in s.chunk_indexes)
                self.end_ns = max(self.end_ns, self._data_end_ns(f))
                self.attachments = self._read_attachments(f)
                self.metadata = self._read_metadata(f)
            else:
                self.summary = None
                self._scan_channels(f)

    def _data_end_ns(self, f, last_messages: int = 64) -> int:
        """End of the samples of the last messages (the summary knows only when they start)."""
        end = 0
        f.seek(0)
        try:
            for n, (schema, _, m) in enumerate(make_reader(f).iter_messages(reverse=True)):
                if n >= last_messages:
                    break
                if schema is not None and schema.name == SAMPLE_CHUNK:
                    t0, rate, _, x = decode_samples(m.data)
                    if rate > 0 and math.isfinite(rate):
                        end = max(end, t0 + round(len(x) * NS_PER_S / rate))
        except Exception:  # a damaged tail: the messages' start times will do
            pass
        return end

    def _scan_channels(self, f) -> None:
        """No usable summary (a logger that died): channels and time span by a linear scan."""
        scan = McapScan(f)
        for g in scan.linear():
            t0, t1 = g.start_ns, g.end_ns
            self.origin_ns = t0 if self.origin_ns is None else min(self.origin_ns, t0)
            self.end_ns = t1 if self.end_ns is None else max(self.end_ns, t1)
        for topic, sid in scan.channels.values():
            self.available[topic] = scan.schemas.get(sid, "")
        self.attachments, self.metadata = scan.attachments, scan.metadata

    def _read_attachments(self, f) -> dict[str, bytes]:
        f.seek(0)
        try:
            return {a.name: a.data for a in make_reader(f).iter_attachments()}
        except Exception:  # damaged index: find them by scanning
            f.seek(0)
            scan = McapScan(f)
            for _ in scan.linear():
                pass
            return scan.attachments

    def _read_metadata(self, f) -> dict[str, dict[str, str]]:
        f.seek(0)
        try:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        except Exception:
            return {}

    def _check_topics(self) -> None:
        if self.topics is None:
            return
        missing = [t for t in self.topics if t not in self.available]
        if missing:
            have = ", ".join(sorted(self.available)) or "none"
            raise RecordingError(f"{self.path}: no channel {', '.join(missing)} (it has: {have})")
        wrong = [t for t in self.topics if self.available[t] not in (SAMPLE_CHUNK, BLADE_PASSAGES)]
        if wrong:
            raise RecordingError(
                f"{self.path}: channel {wrong[0]} has schema {self.available[wrong[0]]!r}, "
                f"expected {SAMPLE_CHUNK} or {BLADE_PASSAGES}")

    @property
    def rig_text(self) -> str | None:
        data = self.attachments.get(RIG_ATTACHMENT)
        return None if data is None else data.decode("utf-8", errors="replace")

    @property
    def duration_s(self) -> float:
        if self.origin_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.origin_ns) / NS_PER_S

    def sample_topics(self) -> list[str]:
        return [t for t, s in self.available.items() if s == SAMPLE_CHUNK]

    # -- problems ------------------------------------------------------------------------
    def _report(self, d: Diagnostic) -> None:
        self.diagnostics.append(d)
        if self.on_problem is not None:
            self.on_problem(d)

    def _scan_problem(self, p: Problem) -> None:
        t = p.t_ns
        if p.kind in ("truncated", "unfinished"):
            t = self.end_ns if t is None else t
        if t is None:
            t = getattr(self, "position_ns", self.origin_ns) or 0
        self._coalesce.add(p.kind, "", t, p.duration_ns, 0, lambda n, m, d, p=p: p.detail
                           if n == 1 else f"{n} damaged records over {d:.3f} s, the last: {p.detail}")

    def _problem(self, kind: str, topic: str, t_ns: int, detail: str, duration_ns: int = 0,
                 samples: int = 0) -> None:
        """A problem merged with its neighbours of the same kind on the same topic."""
        def describe(n, m, d, detail=detail):
            return detail if n == 1 else f"{n} times over {d:.3f} s ({m} samples), the last: {detail}"
        self._coalesce.add(kind, topic, t_ns, duration_ns, samples, describe)

    # -- iteration ------------------------------------------------------------------------
    def __iter__(self) -> Iterator[Chunk | EventChunk]:
        topics = self.topics if self.topics is not None else [
            t for t, s in self.available.items() if s in (SAMPLE_CHUNK, BLADE_PASSAGES)]
        self.channels, self.diagnostics = {}, []
        self._coalesce = Coalescer(self._report)
        self._checks: dict[str, QualityCheck] = {}
        if self.origin_ns is None:
            with _open(self.path) as f:
                for _ in McapScan(f, report=self._scan_problem).linear():
                    pass
            self._coalesce.flush()
            self._report(Diagnostic("no_data", "", 0, "no message could be read"))
            return
        origin = self.origin_ns
        lo_ns = None if self.start_s is None else origin + round(self.start_s * NS_PER_S)
        hi_ns = None if self.end_s is None else origin + round(self.end_s * NS_PER_S)
        first_ns = origin if lo_ns is None else max(origin, lo_ns - MAX_MESSAGE_SPAN_NS)
        self.position_ns = origin
        wanted = set(topics)
        with _open(self.path) as f:
            scan = McapScan(f, report=self._scan_problem)
            if self.summary is not None:
                s = self.summary
                scan.schemas.update({k: v.name for k, v in s.schemas.items()})
                scan.channels.update({k: (c.topic, c.schema_id) for k, c in s.channels.items()})
                groups = scan.indexed(c for c in s.chunk_indexes
                                      if c.message_end_time >= first_ns
                                      and (hi_ns is None or c.message_start_time < hi_ns))
            else:
                groups = scan.linear()
            unknown: set[int] = set()
            for m in time_ordered(groups, on_reorder=self._reordered, on_duplicate=self._duplicate):
                if m.log_time < first_ns or (hi_ns is not None and m.log_time >= hi_ns):
                    continue
                ch = scan.channels.get(m.channel_id)
                if ch is None:
                    if m.channel_id not in unknown:
                        unknown.add(m.channel_id)
                        self._problem("bad_message", "", m.log_time, f"messages of channel id "
                                      f"{m.channel_id}, whose definition was lost: skipped")
                    continue
                topic = ch[0]
                if topic not in wanted:
                    continue
                if m.log_time > self.position_ns + self._coalesce.merge_ns:
                    self._coalesce.expire(m.log_time - MAX_MESSAGE_SPAN_NS)
                self.position_ns = max(self.position_ns, m.log_time)
                name = scan.schemas.get(ch[1], "")
                if name == SAMPLE_CHUNK:
                    yield from self._samples(topic, m.data, lo_ns, hi_ns, m.log_time)
                elif name == BLADE_PASSAGES:
                    ev = self._events(topic, m.data, lo_ns, hi_ns, m.log_time)
                    if ev is not None:
                        yield ev
        for st in self.channels.values():
            yield from self._flush(st)
        self._ends(topics, lo_ns, hi_ns)
        self._coalesce.flush()

    def _reordered(self, g, latest_ns: int) -> None:
        self._problem("reordered", "", g.start_ns, f"the chunk at byte {g.offset} ends "
                      f"{(latest_ns - g.end_ns) / NS_PER_S:.6f} s before data stored ahead of it "
                      "begin: merged back into time order", g.end_ns - g.start_ns)

    def _duplicate(self, g, original) -> None:
        self._problem("overlap", "", g.start_ns, f"the chunk at byte {g.offset} repeats the chunk at "
                      f"byte {original.offset}: skipped", g.end_ns - g.start_ns)

    def _ends(self, topics, lo_ns, hi_ns) -> None:
        """Channels that end before the others (or have no data at all)."""
        ends = {t: self._end_ns(st) for t, st in self.channels.items() if st.messages}
        for t in topics:
            if t not in ends:
                self._report(Diagnostic("no_data", t, self.origin_ns or 0,
                                        "no message in the range read"))
        sample_ends = {t: e for t, e in ends.items() if self.channels[t].schema == SAMPLE_CHUNK}
        if not sample_ends:
            return
        last = max(sample_ends.values())
        slack = max(MIN_EARLY_END_NS, max(st.max_span_ns for st in self.channels.values()))
        for t, e in sample_ends.items():
            if last - e > slack:
                self._report(Diagnostic("ended_early", t, e, f"data stop {(last - e) / NS_PER_S:.6f}"
                                        " s before the other channels' end", last - e))

    def _end_ns(self, st: ChannelState) -> int:
        if st.schema != SAMPLE_CHUNK or st.next_index is None:
            return st.last_ns
        return index_to_ns(self.origin_ns, st.next_index, st.rate_hz)

    def rates(self, topics: Iterable[str]) -> dict[str, float]:
        """The rate of each SampleChunk topic, from its first readable message."""
        want = {t for t in topics if self.available.get(t) == SAMPLE_CHUNK}
        out: dict[str, float] = {}
        if not want or self.origin_ns is None:
            return out
        with _open(self.path) as f:
            scan = McapScan(f)
            if self.summary is not None:
                scan.schemas.update({k: v.name for k, v in self.summary.schemas.items()})
                scan.channels.update({k: (c.topic, c.schema_id)
                                      for k, c in self.summary.channels.items()})
                groups = scan.indexed(self.summary.chunk_indexes)
            else:
                groups = scan.linear()
            for m in time_ordered(groups):
                topic = scan.channels.get(m.channel_id, ("", 0))[0]
                if topic in want and topic not in out:
                    try:
                        rate = decode_samples(m.data).rate_hz
                    except CodecError:
                        continue
                    if rate > 0 and math.isfinite(rate):
                        out[topic] = rate
                    if len(out) == len(want):
                        break
        return out

    def progress(self) -> float:
        """Fraction of the selected time range read so far."""
        if self.origin_ns is None or self.end_ns is None:
            return 1.0
        lo = self.origin_ns + round((self.start_s or 0) * NS_PER_S)
        hi = self.end_ns if self.end_s is None else min(self.end_ns, self.origin_ns + round(self.end_s * NS_PER_S))
        if hi <= lo:
            return 1.0
        return min(1.0, max(0.0, (getattr(self, "position_ns", lo) - lo) / (hi - lo)))

    # -- per-channel chunking (also used by pipeline.follow) ------------------------------
    def _state(self, topic: str, schema: str) -> ChannelState:
        st = self.channels.get(topic)
        if st is None:
            st = self.channels[topic] = ChannelState(topic, schema)
        return st

    def _check(self, st: ChannelState, dtype) -> QualityCheck | None:
        if not self.quality or (self.quality is not True and st.topic not in set(self.quality)):
            return None
        qc = self._checks.get(st.topic)
        if qc is None:
            qc = self._checks[st.topic] = QualityCheck(
                st.topic, st.rate_hz, dtype, self.origin_ns, self._coalesce, self.quality_config)
        return qc

    def _samples(self, topic: str, data: bytes, lo_ns, hi_ns, log_time: int | None = None
                 ) -> Iterator[Chunk]:
        """Place one SampleChunk message on its channel's grid; yield the chunks it completes."""
        if not hasattr(self, "_coalesce"):
            self._coalesce, self._checks = Coalescer(self._report), {}
        at = self.origin_ns if log_time is None else log_time
        try:
            t0, rate, unit, x = decode_samples(data)
        except CodecError as e:
            self._problem("bad_message", topic, at, f"not a valid SampleChunk ({e}): skipped")
            return
        if not (rate > 0 and math.isfinite(rate)):
            self._problem("bad_message", topic, at, f"rate_hz {rate}: skipped")
            return
        if log_time is not None and abs(t0 - log_time) > MAX_T0_SKEW_NS:
            self._problem("bad_message", topic, at, f"t0_ns {t0} is {(t0 - log_time) / NS_PER_S:g} s "
                          "away from the message's log time: skipped")
            return
        st = self._state(topic, SAMPLE_CHUNK)
        if st.messages and rate != st.rate_hz:
            span = round(len(x) * NS_PER_S / rate)
            self._problem("rate_change", topic, t0, f"rate {rate:g} Hz instead of {st.rate_hz:g} Hz:"
                          " skipped", span, len(x))
            return
        st.rate_hz, st.unit, st.dtype = rate, unit, x.dtype.str
        st.messages += 1
        st.max_span_ns = max(st.max_span_ns, round(len(x) * NS_PER_S / rate))
        start = ns_to_index(self.origin_ns, t0, rate)
        if st.next_index is not None and start != st.next_index:
            if start > st.next_index:
                missing = start - st.next_index
                st.gaps.append((st.next_index, missing))
                if self.on_gap:
                    self.on_gap(topic, st.next_index, missing)
                t_gap = index_to_ns(self.origin_ns, st.next_index, rate)
                self._problem("gap", topic, t_gap, f"{missing} samples ({missing / rate:.6f} s) "
                              "missing", index_to_ns(self.origin_ns, start, rate) - t_gap, missing)
                yield from self._flush(st)
            else:  # overlap: keep what was already read
                st.overlaps += 1
                cut = min(len(x), st.next_index - start)
                self._problem("overlap", topic, t0, f"{cut} samples repeat time already read: "
                              "dropped", round(cut * NS_PER_S / rate), cut)
                x, start = x[cut:], start + cut
        if lo_ns is not None:
            lo = math.ceil((lo_ns - self.origin_ns) * rate / NS_PER_S - 1e-9)
            if start < lo:
                x, start = x[max(0, min(len(x), lo - start)):], max(start, lo)
        if hi_ns is not None:
            hi = math.ceil((hi_ns - self.origin_ns) * rate / NS_PER_S - 1e-9)
            x = x[:max(0, hi - start)]
        st.samples += len(x)
        if st.first_index is None and len(x):
            st.first_index = start
        if st.next_index is None:
            st.pending_start = start
        st.next_index = max(start + len(x), st.next_index or 0)
        if len(x):
            qc = self._check(st, x.dtype)
            if qc is not None:
                start, x = qc.push(start, x)
            if not st.pending:
                st.pending_start = start
            if len(x):
                st.pending.append(x)
        yield from self._cut(st)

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
            yield self._chunk(st, k, _take(st.pending, edges, k, nxt))
            k = nxt
        st.pending = _views(st.pending, edges, cut, end)
        st.pending_start = cut

    def _flush(self, st: ChannelState) -> Iterator[Chunk]:
        """Release everything held for ``st`` (at a gap, and at the end)."""
        qc = self._checks.get(st.topic) if hasattr(self, "_checks") else None
        if qc is not None:
            start, x = qc.flush()
            if len(x):
                if not st.pending:
                    st.pending_start = start
                st.pending.append(x)
        yield from self._cut(st, final=True)

    def _chunk(self, st: ChannelState, start: int, x: np.ndarray) -> Chunk:
        return Chunk(st.topic, start, st.rate_hz, x, st.unit, self.origin_ns)

    def _events(self, topic: str, data: bytes, lo_ns, hi_ns, log_time: int | None = None
                ) -> EventChunk | None:
        try:
            cols = decode_passages(data)
        except CodecError as e:
            self._problem("bad_message", topic, self.origin_ns if log_time is None else log_time,
                          f"not a valid BladePassages ({e}): skipped")
            return None
        st = self._state(topic, BLADE_PASSAGES)
        st.messages += 1
        t = cols.get("t_ns", np.empty(0, np.int64))
        keep = np.ones(len(t), bool)
        if lo_ns is not None:
            keep &= t >= lo_ns
        if hi_ns is not None:
            keep &= t < hi_ns
        cols = {k: v[keep] for k, v in cols.items()}
        n = int(keep.sum())
        st.samples += n
        if n:
            st.last_ns = max(st.last_ns, int(cols["t_ns"][-1]))
        # events carry ns times; index them on a 1 GHz grid so index == t_ns - origin
        cols["index"] = cols.get("t_ns", np.empty(0, np.int64)) - self.origin_ns
        stop = int(cols["index"][-1]) + 1 if n else 0
        return EventChunk(topic, cols, float(NS_PER_S), stop, "BladePassages", self.origin_ns)


def describe(path: str | Path) -> dict:
    """Everything ``rotorscope info`` prints: channels with rates, durations and gaps; the rig."""
    src = McapSource(path)
    if src.origin_ns is None:
        raise RecordingError(f"{src.path}: no message could be read")
    for _ in src:
        pass
    chans = []
    for topic, schema in src.available.items():
        st = src.channels.get(topic)
        row = {"topic": topic, "schema": schema, "messages": 0, "samples": 0}
        if st is not None:
            row.update(messages=st.messages, samples=st.samples, rate_hz=st.rate_hz, unit=st.unit,
                       dtype=st.dtype, gaps=st.gaps, overlaps=st.overlaps)
            if schema == SAMPLE_CHUNK and st.first_index is not None:
                row["start_s"] = st.first_index / st.rate_hz
                row["duration_s"] = (st.next_index - st.first_index) / st.rate_hz
        chans.append(row)
    return {"path": str(src.path), "origin_ns": src.origin_ns, "duration_s": src.duration_s,
            "channels": chans, "attachments": {k: len(v) for k, v in src.attachments.items()},
            "metadata": src.metadata, "rig_text": src.rig_text,
            "indexed": src.summary is not None,
            "diagnostics": [{**asdict(d), "time_s": d.time_s(src.origin_ns or 0)}
                            for d in src.diagnostics]}


__all__ = ["McapSource", "RecordingError", "describe", "RIG_ATTACHMENT"]


def _views(parts: list[np.ndarray], edges: np.ndarray, lo: int, hi: int) -> list[np.ndarray]:
    """The pieces of ``parts`` (part j covering ``edges[j]..edges[j+1]``) between ``lo`` and ``hi``."""
    out = []
    for j, a in enumerate(parts):
        a0, a1 = int(edges[j]), int(edges[j + 1])
        if a1 > lo and a0 < hi:
            out.append(a[max(lo, a0) - a0: min(hi, a1) - a0])
    return out


def _take(parts: list[np.ndarray], edges: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Samples ``lo..hi`` of ``parts`` as one array: a view when they lie in one part."""
    pieces = _views(parts, edges, lo, hi)
    return pieces[0] if len(pieces) == 1 else np.concatenate(pieces)
