"""MCAP source: a bench recording read as a stream of chunks, in time order, never whole.

Each ``SampleChunk`` message becomes a :class:`Chunk` placed on its channel's sample grid, whose
index 0 is the recording origin (the earliest message time), so channels of one rate from one
clock share indices. Messages are re-cut into processing chunks of ``chunk_ms`` whose boundaries
fall on multiples of the chunk length on the global grid. ``BladePassages`` messages become
:class:`EventChunk` s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from .chunk import Chunk, EventChunk, NS_PER_S, ns_to_index
from .codec import CodecError, decode_passages, decode_samples
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK

RIG_ATTACHMENT = "rig.toml"
#: messages are assumed shorter than this when seeking to ``--start``
MAX_MESSAGE_SPAN_NS = 10 * NS_PER_S


class RecordingError(ValueError):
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
    called ``(topic, index, missing_samples)`` for each gap found.
    """

    def __init__(self, path: str | Path, topics=None, *, start_s: float | None = None,
                 end_s: float | None = None, chunk_ms: float | None = None,
                 on_gap: Callable[[str, int, int], None] | None = None):
        self.path = Path(path)
        self.topics = None if topics is None else list(topics)
        self.start_s, self.end_s, self.chunk_ms = start_s, end_s, chunk_ms
        self.on_gap = on_gap
        self.channels: dict[str, ChannelState] = {}
        self._read_summary()

    def _read_summary(self) -> None:
        with _open(self.path) as f:
            try:
                reader = make_reader(f)
                self.summary = reader.get_summary()
            except (McapError, ValueError, EOFError, OSError) as e:
                self.summary = None
                self._summary_error = str(e)
            self.attachments = self._read_attachments(f)
            self.metadata = self._read_metadata(f)
        self.available: dict[str, str] = {}
        self.origin_ns: int | None = None
        self.end_ns: int | None = None
        if self.summary is not None:
            s = self.summary
            for ch in s.channels.values():
                schema = s.schemas.get(ch.schema_id)
                self.available[ch.topic] = schema.name if schema else ""
            if s.statistics and s.statistics.message_count:
                self.origin_ns = s.statistics.message_start_time
                self.end_ns = s.statistics.message_end_time
        else:
            self._scan_channels()
        if self.topics is not None:
            missing = [t for t in self.topics if t not in self.available]
            if missing:
                have = ", ".join(sorted(self.available)) or "none"
                raise RecordingError(f"{self.path}: no channel {', '.join(missing)} (it has: {have})")
            wrong = [t for t in self.topics if self.available[t] not in (SAMPLE_CHUNK, BLADE_PASSAGES)]
            if wrong:
                raise RecordingError(
                    f"{self.path}: channel {wrong[0]} has schema {self.available[wrong[0]]!r}, "
                    f"expected {SAMPLE_CHUNK} or {BLADE_PASSAGES}")

    def _scan_channels(self) -> None:
        """No summary (a logger that died): find the channels and the time span by a linear scan."""
        from mcap.stream_reader import StreamReader
        from mcap.records import Channel, Message, Schema
        schemas: dict[int, str] = {}
        with _open(self.path) as f:
            try:
                for rec in StreamReader(f, skip_magic=False).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        self.available[rec.topic] = schemas.get(rec.schema_id, "")
                    elif isinstance(rec, Message):
                        t = rec.log_time
                        self.origin_ns = t if self.origin_ns is None else min(self.origin_ns, t)
                        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)
            except (McapError, ValueError, EOFError, OSError, Exception):
                pass  # a truncated tail: what came before it is the recording

    def _read_attachments(self, f) -> dict[str, bytes]:
        out: dict[str, bytes] = {}
        f.seek(0)
        try:
            reader = make_reader(f)
            for a in reader.iter_attachments():
                out[a.name] = a.data
        except Exception:  # damaged index: find them by scanning
            from mcap.records import Attachment
            from mcap.stream_reader import StreamReader
            f.seek(0)
            try:
                for rec in StreamReader(f, skip_magic=False).records:
                    if isinstance(rec, Attachment):
                        out[rec.name] = rec.data
            except Exception:
                pass
        return out

    def _read_metadata(self, f) -> dict[str, dict[str, str]]:
        f.seek(0)
        try:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        except Exception:
            return {}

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

    def __iter__(self) -> Iterator[Chunk | EventChunk]:
        topics = self.topics if self.topics is not None else [
            t for t, s in self.available.items() if s in (SAMPLE_CHUNK, BLADE_PASSAGES)]
        if self.origin_ns is None:
            return
        origin = self.origin_ns
        lo_ns = None if self.start_s is None else origin + round(self.start_s * NS_PER_S)
        hi_ns = None if self.end_s is None else origin + round(self.end_s * NS_PER_S)
        self.position_ns = origin
        with _open(self.path) as f:
            reader = make_reader(f)
            kwargs = {}
            if lo_ns is not None:
                kwargs["starting_at"] = max(origin, lo_ns - MAX_MESSAGE_SPAN_NS)
            if hi_ns is not None:
                kwargs["ending_before"] = hi_ns
            in_order = self.summary is not None and bool(self.summary.chunk_indexes)
            for schema, channel, message in reader.iter_messages(
                    topics=topics, log_time_order=in_order, **kwargs):
                self.position_ns = max(self.position_ns, message.log_time)
                name = schema.name if schema else ""
                if name == SAMPLE_CHUNK:
                    yield from self._samples(channel.topic, message.data, lo_ns, hi_ns)
                elif name == BLADE_PASSAGES:
                    ev = self._events(channel.topic, message.data, lo_ns, hi_ns)
                    if ev is not None:
                        yield ev
            for st in self.channels.values():
                yield from self._flush(st)

    def progress(self) -> float:
        """Fraction of the selected time range read so far."""
        if self.origin_ns is None or self.end_ns is None:
            return 1.0
        lo = self.origin_ns + round((self.start_s or 0) * NS_PER_S)
        hi = self.end_ns if self.end_s is None else min(self.end_ns, self.origin_ns + round(self.end_s * NS_PER_S))
        if hi <= lo:
            return 1.0
        return min(1.0, max(0.0, (getattr(self, "position_ns", lo) - lo) / (hi - lo)))

    def _state(self, topic: str, schema: str) -> ChannelState:
        st = self.channels.get(topic)
        if st is None:
            st = self.channels[topic] = ChannelState(topic, schema)
        return st

    def _samples(self, topic: str, data: bytes, lo_ns, hi_ns) -> Iterator[Chunk]:
        try:
            t0, rate, unit, x = decode_samples(data)
        except CodecError as e:
            raise RecordingError(f"{self.path}: {topic}: bad SampleChunk: {e}") from None
        if not (rate > 0 and math.isfinite(rate)):
            raise RecordingError(f"{self.path}: {topic}: rate_hz must be positive, got {rate}")
        st = self._state(topic, SAMPLE_CHUNK)
        if st.messages and rate != st.rate_hz:
            raise RecordingError(f"{self.path}: {topic}: rate changes from {st.rate_hz} to {rate} Hz")
        st.rate_hz, st.unit, st.dtype = rate, unit, x.dtype.str
        st.messages += 1
        start = ns_to_index(self.origin_ns, t0, rate)
        if st.next_index is not None and start != st.next_index:
            if start > st.next_index:
                st.gaps.append((st.next_index, start - st.next_index))
                if self.on_gap:
                    self.on_gap(topic, st.next_index, start - st.next_index)
                yield from self._flush(st)
            else:  # overlap: keep what was already read
                st.overlaps += 1
                cut = min(len(x), st.next_index - start)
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
        if st.next_index is None or not st.pending:
            st.pending_start = start
        st.next_index = max(start + len(x), st.next_index or 0)
        if len(x):
            st.pending.append(x)
        yield from self._cut(st)

    def _chunk_len(self, rate: float) -> int:
        if self.chunk_ms is None:
            return 0
        return max(1, round(rate * self.chunk_ms / 1000.0))

    def _cut(self, st: ChannelState) -> Iterator[Chunk]:
        """Release pending samples up to the last chunk boundary on the global grid."""
        n = self._chunk_len(st.rate_hz)
        if n == 0:
            yield from self._flush(st)
            return
        end = st.pending_start + sum(len(a) for a in st.pending)
        cut = (end // n) * n
        if cut <= st.pending_start:
            return
        buf = st.pending[0] if len(st.pending) == 1 else np.concatenate(st.pending)
        k = st.pending_start
        while k < cut:
            nxt = min(cut, (k // n + 1) * n)
            yield self._chunk(st, k, buf[k - st.pending_start: nxt - st.pending_start])
            k = nxt
        rest = buf[cut - st.pending_start:]
        st.pending = [rest] if len(rest) else []
        st.pending_start = cut

    def _flush(self, st: ChannelState) -> Iterator[Chunk]:
        if st.pending:
            buf = st.pending[0] if len(st.pending) == 1 else np.concatenate(st.pending)
            yield self._chunk(st, st.pending_start, buf)
            st.pending_start += len(buf)
            st.pending = []

    def _chunk(self, st: ChannelState, start: int, x: np.ndarray) -> Chunk:
        return Chunk(st.topic, start, st.rate_hz, x, st.unit, self.origin_ns)

    def _events(self, topic: str, data: bytes, lo_ns, hi_ns) -> EventChunk | None:
        try:
            cols = decode_passages(data)
        except CodecError as e:
            raise RecordingError(f"{self.path}: {topic}: bad BladePassages: {e}") from None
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
        # events carry ns times; index them on a 1 GHz grid so index == t_ns - origin
        cols["index"] = cols.get("t_ns", np.empty(0, np.int64)) - self.origin_ns
        stop = int(cols["index"][-1]) + 1 if n else 0
        return EventChunk(topic, cols, float(NS_PER_S), stop, "BladePassages", self.origin_ns)


def describe(path: str | Path) -> dict:
    """Everything ``rotorscope info`` prints: channels with rates, durations and gaps; the rig."""
    src = McapSource(path)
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
            "indexed": src.summary is not None}


__all__ = ["McapSource", "RecordingError", "describe", "RIG_ATTACHMENT"]
