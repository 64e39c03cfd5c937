"""MCAP sink: every signal it is given, written per the recording contract.

Samples are buffered per topic and written as ``SampleChunk`` messages of at least a few thousand
samples (at most ``max_samples``, and at most ``max_span_s`` of recording time). Messages end on
whole seconds of the signal's grid, and each time the recording time written passes a whole
second the MCAP chunk in progress is finished and the file flushed, so that a replay killed at
any moment leaves a file readable (linearly, see :mod:`pipeline.mcap_scan`) up to the last
second or so; the header, the rig and the metadata are on disk from the start. Messages go into
the file in log-time order: each waits until no topic being written can still give an earlier
one (topics lag one another by the chains' latencies; an ``expect``-ed topic not begun yet, as a
smoother's output, holds them back for up to ``STALE_S`` of recording beyond the longest chunk
handed in: within a processing chunk the topics are handed in one after another). The file's
bytes do not depend on how the data were chunked: passages too go into messages of whole
seconds, messages of equal log time are ordered by topic, a channel's id and record come with
its first message, and each MCAP chunk holds whole seconds of log time (split at
``CHUNK_BYTES``), written once no topic can still give a message in them. Problems found in the
recording go to ``/diagnostics`` as JSON messages (:mod:`pipeline.diagnostics`). The rig and the
command line travel in the file: the rig as the ``rig.toml`` attachment (its times are 0, so that
the same data make the same file), the command as metadata. The file is locked while it is
written (:func:`pipeline.paths.open_output`).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .chunk import NS_PER_S, Chunk, EventChunk, index_to_ns
from .codec import encode_passages, encode_sample_parts
from .diagnostics import DIAGNOSTIC_SCHEMA, DIAGNOSTIC_SCHEMA_NAME, DIAGNOSTICS_TOPIC, Diagnostic
from .mcap_records import ChunkedWriter
from .mcap_source import RIG_ATTACHMENT
from .paths import open_output
from .proto import BLADE_PASSAGES, FILE_DESCRIPTOR_SET, SAMPLE_CHUNK
from .threads import WriterThread

#: a topic not written for this long (recording time, beyond the longest chunk handed in) no
#: longer holds back the flushes
STALE_S = 2.0
#: a SampleChunk message holds at most this many samples, and at most this much recording: the
#: second bounds what a killed replay loses
MAX_SAMPLES, MAX_SPAN_S = 65536, 1.0
#: MCAP chunks are cut at this size (bytes) between the flushes on whole seconds
CHUNK_BYTES = 1 << 20
COMPRESSION = {"none": "", "lz4": "lz4", "zstd": "zstd"}


@dataclass
class _Buffer:
    """A sample topic's message in progress."""
    topic: str
    parts: list = field(default_factory=list)
    start: int = 0
    count: int = 0
    rate_hz: float = 0.0
    unit: str = ""
    origin_ns: int = 0
    dtype: np.dtype | None = None
    sequence: int = 0
    end_ns: int | None = None   # end of the last samples (or passage) handed in
    limit: int = 0              # the index at which the message in progress ends
    cap: int = 0                # samples a message holds at most
    whole_rate: bool = False    # a whole number of samples per second: messages end on seconds

    def next_ns(self) -> int | None:
        """The earliest log time this topic can still write (None: nothing handed in yet)."""
        if self.count:
            return index_to_ns(self.origin_ns, self.start, self.rate_hz)
        return self.end_ns


@dataclass
class _Passages:
    """An event topic's message in progress: the passages of one whole second of log time."""
    topic: str
    parts: list = field(default_factory=list)   # column dicts, in time order
    count: int = 0
    t0_ns: int = 0              # log time of the message in progress (its first passage)
    limit_ns: int = 0           # the whole second at which it ends
    sequence: int = 0
    end_ns: int | None = None   # every passage before this log time has been handed in
    dtype = None                # not a sample topic: write() takes the general path

    def next_ns(self) -> int | None:
        """The earliest log time this topic can still write (None: nothing handed in yet)."""
        return self.t0_ns if self.count else self.end_ns


class McapSink:
    """Write chunks and event chunks to ``path``; ``close()`` finishes the file."""

    def __init__(self, path: str | Path, *, rig_text: str | None = None, command: str | None = None,
                 source: str | None = None, topics=None, compression: str = "lz4",
                 max_samples: int = MAX_SAMPLES, max_span_s: float = MAX_SPAN_S, expect=(),
                 background: bool = False):
        """``topics``: write only these; ``expect``: the topics the sink will be given (a chain's
        outputs), so that one whose first samples come late (a smoother's lag) is waited for,
        up to ``STALE_S`` of recording, before later messages are written; ``background``: the
        compression and the file writes in a thread of their own (:class:`pipeline.threads.WriterThread`,
        the same bytes)."""
        self.path = Path(path)
        self.topics = None if topics is None else set(topics)
        self.expect = set(expect)
        self._first_ns: int | None = None    # log time of the first data handed in
        self.max_samples, self.max_span_s = max_samples, max_span_s
        self._file = open_output(self.path)
        self._writer = ChunkedWriter(self._file, COMPRESSION[compression], CHUNK_BYTES)
        self._writer.start(profile="", library=f"rotorscope {__version__}")
        self._schema = {
            SAMPLE_CHUNK: self._writer.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET),
            BLADE_PASSAGES: self._writer.register_schema(BLADE_PASSAGES, "protobuf", FILE_DESCRIPTOR_SET),
        }
        self._buffers: dict[str, _Buffer | _Passages] = {}
        self._sampled: list[_Buffer] = []   # the sample topics' buffers that have had samples
        self._channels: dict[str, int] = {}   # topic: channel id, given at its first message
        self._origin_ns: int | None = None    # recording time of sample index 0
        self._synced_s: tuple[int, int] | None = None   # seconds complete, written: last release
        self.written_ns: int | None = None  # latest recording time handed to the writer
        self._chunk_s = 0.0                 # the longest chunk of samples handed in (recording s)
        self._held: list[tuple[int, str, int, bytes]] = []   # waiting: (log time, topic, sequence, data)
        meta = {"version": __version__}
        if command:
            meta["command"] = command
        if source:
            meta["source"] = source
        self._writer.add_metadata("rotorscope", meta)
        if rig_text is not None:
            self._writer.add_attachment(0, 0, RIG_ATTACHMENT, "application/toml", rig_text.encode())
        self._writer.flush()   # a replay killed at once still leaves a file that says what it was
        if background:   # from here on (the header is on disk)
            self._writer = WriterThread(self._writer)
        self._closed = False

    def _channel(self, topic: str) -> int:
        """The topic's channel id, registered (its record in the chunk in progress) at its first
        message, so that ids and records do not depend on the order topics were handed in."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channels[topic] = len(self._channels) + 1
            b = self._buffers.get(topic)
            if topic == DIAGNOSTICS_TOPIC and b is None:
                sid = self._writer.register_schema(DIAGNOSTIC_SCHEMA_NAME, "jsonschema", DIAGNOSTIC_SCHEMA)
                self._writer.add_channel(cid, topic, "json", sid)
            else:
                schema = BLADE_PASSAGES if isinstance(b, _Passages) else SAMPLE_CHUNK
                self._writer.add_channel(cid, topic, "protobuf", self._schema[schema])
        return cid

    def write(self, item: Chunk | EventChunk) -> None:
        b = self._buffers.get(item.signal)
        if b is not None and b.dtype is not None:   # the common case: more of a sample topic
            x = item.samples
            if len(x) > self._chunk_s * item.rate_hz:
                self._chunk_s = len(x) / item.rate_hz
            start, n = item.start, len(x)
            if (n and x.dtype == b.dtype and item.rate_hz == b.rate_hz and item.unit == b.unit
                    and item.origin_ns == b.origin_ns):
                if not b.count:   # a message begins
                    b.start = start
                    b.limit = min(start + b.cap, _second_end(start, b.rate_hz))
                stop = start + n
                if start == b.start + b.count and stop <= b.limit:
                    b.parts.append(x)
                    b.count += n
                    if stop == b.limit:
                        self._flush(b)
                        self._ended(b, item, stop)
                    elif b.whole_rate:   # within the message, so within its second: no sync due
                        b.end_ns = index_to_ns(b.origin_ns, stop, b.rate_hz)
                    else:
                        self._ended(b, item, stop)
                    return
        self._write(item)

    def _write(self, item: Chunk | EventChunk) -> None:
        if self.topics is not None and item.signal not in self.topics:
            return
        if isinstance(item, EventChunk):
            self._write_events(item)
            return
        b = self._buffers.get(item.signal)
        if b is None:
            b = self._buffers[item.signal] = _Buffer(item.signal)
        if not len(item):
            return
        self._chunk_s = max(self._chunk_s, len(item) / item.rate_hz)
        if self._first_ns is None:
            self._first_ns = item.t0_ns
        dtype = item.samples.dtype
        if b.count and (item.start != b.start + b.count or dtype != b.dtype
                        or item.rate_hz != b.rate_hz or item.unit != b.unit):
            self._flush(b)
        if b.dtype is None:
            self._sampled.append(b)
        if not b.count:
            b.start, b.rate_hz, b.unit, b.origin_ns, b.dtype = (
                item.start, item.rate_hz, item.unit, item.origin_ns, dtype)
            b.whole_rate = float(b.rate_hz).is_integer()
            b.cap = min(self.max_samples, max(1, round(self.max_span_s * b.rate_hz)))
        x, k = item.samples, item.start
        while len(x):
            if not b.count:
                b.start = k
            b.limit = limit = min(b.start + b.cap, _second_end(b.start, b.rate_hz))
            take = min(len(x), limit - k)
            b.parts.append(x[:take])
            b.count += take
            x, k = x[take:], k + take
            if k >= limit:
                self._flush(b)
        self._ended(b, item, item.stop)

    def _ended(self, b: _Buffer, item: Chunk, stop: int) -> None:
        """``item``'s topic (buffer ``b``) now ends at index ``stop``: sync when that crosses a
        whole second."""
        prev_end = b.end_ns
        b.end_ns = index_to_ns(item.origin_ns, stop, item.rate_hz)
        if prev_end is None or (b.end_ns - item.origin_ns) // NS_PER_S != (prev_end - item.origin_ns) // NS_PER_S:
            self._sync(b.end_ns, item.origin_ns)  # whole seconds change only when a topic crosses one

    def complete_ns(self) -> int | None:
        """Recording time up to which every sample topic being written is complete.

        Topics lag one another by the chains' latencies; one not written for ``STALE_S`` of
        recording (it ended) no longer counts.
        """
        if self.written_ns is None:
            return None
        stale = self._stale_ns()
        active = [e for b in self._sampled if (e := b.end_ns) is not None and e >= stale]
        return min(active) if active else self.written_ns

    def _sync(self, t_ns: int, origin_ns: int) -> None:
        """Put on disk what can go (:meth:`_release`) each time the topics being written complete
        a whole second (:meth:`complete_ns`) and each time the fastest passes one: the slowest
        topics of a processing chunk are handed in after the fastest, so the second they complete
        is often known only after the fastest has crossed into the next.
        """
        self.written_ns = t_ns if self.written_ns is None else max(self.written_ns, t_ns)
        if self._origin_ns is None:
            self._origin_ns = origin_ns
        seconds = ((self.complete_ns() - origin_ns) // NS_PER_S,
                   (self.written_ns - origin_ns) // NS_PER_S)
        if self._synced_s is None:
            self._synced_s = seconds
        elif seconds[0] > self._synced_s[0] or seconds[1] > self._synced_s[1]:
            self._synced_s = (max(seconds[0], self._synced_s[0]), seconds[1])
            self._release()

    def write_diagnostic(self, d: Diagnostic, origin_ns: int | None) -> None:
        """One problem as a JSON message on ``/diagnostics`` (log time = the problem's start)."""
        self._hold(DIAGNOSTICS_TOPIC, max(0, d.t_ns), d.to_json(origin_ns), 0)

    def _flush(self, b: _Buffer) -> None:
        if not b.count:
            return
        t0 = index_to_ns(b.origin_ns, b.start, b.rate_hz)
        self._hold(b.topic, t0, encode_sample_parts(t0, b.rate_hz, b.unit, b.parts), b.sequence)
        b.sequence += 1
        b.parts, b.count = [], 0

    def _hold(self, topic: str, log_time: int, data: bytes, sequence: int) -> None:
        heapq.heappush(self._held, (log_time, topic, sequence, data))

    def _stale_ns(self) -> float:
        """A topic whose data end before this recording time has ended (or has not begun): the
        latest time handed in, less ``STALE_S`` and the longest chunk (the skew between topics
        within one processing chunk, which the sink is handed one topic after another)."""
        return (self.written_ns or 0) - (STALE_S + self._chunk_s) * NS_PER_S

    def _watermark(self) -> int | None:
        """The log time up to which no topic being written can still give a message (None: any)."""
        stale = self._stale_ns()
        nexts = [n for b in self._buffers.values()
                 if (n := b.next_ns()) is not None and (b.end_ns or 0) >= stale]
        waiting = any((b := self._buffers.get(t)) is None or b.next_ns() is None for t in self.expect)
        if waiting and self._first_ns is not None and self._first_ns >= stale:
            nexts.append(self._first_ns)    # an expected topic has not begun: it may begin there
        if nexts:
            return min(nexts)
        return -1 if self._buffers else None   # topics registered but none has data yet: hold

    def _release(self, everything: bool = False) -> None:
        """Write the held messages of each whole second of log time that no topic being written
        can still reach, and finish its MCAP chunk: at each sync and at the end; not per message
        (the watermark's scan of every topic cost more than the rest of the sink). A second's
        messages are all in hand when it is written, so what goes into each chunk, and in which
        order, does not depend on when this runs. A topic that has ended (``STALE_S``) gives its
        message in progress now, as its next one would come only at the end."""
        stale = self._stale_ns()
        for b in self._buffers.values():
            if b.count and (b.end_ns or 0) < stale:
                self._flush_any(b)
        upto = None if everything else self._watermark()
        origin = self._origin_ns or 0
        while self._held:
            end = _second_end_ns(self._held[0][0], origin)
            if upto is not None and end > upto:
                return
            while self._held and self._held[0][0] < end:
                t, topic, seq, data = heapq.heappop(self._held)
                self._writer.add_message(self._channel(topic), t, data, t, seq)
            self._writer.flush()

    def _write_events(self, ev: EventChunk) -> None:
        """Passages into messages of whole seconds of log time (at most ``max_samples`` each);
        a message ends once the chunk's watermark ``stop`` passes its second."""
        b = self._buffers.get(ev.signal)
        if b is None:
            b = self._buffers[ev.signal] = _Passages(ev.signal)
        stop_ns = index_to_ns(ev.origin_ns, ev.stop, ev.rate_hz)
        n = len(ev)
        if n:
            cols = dict(ev.fields)
            t = cols["t_ns"] = ev.t_ns
            if self._first_ns is None:
                self._first_ns = int(t[0])
            if b.count and cols.keys() != b.parts[0].keys():   # other columns: another message
                self._flush_passages(b)
            i = 0
            while i < n:
                if not b.count:
                    b.t0_ns = int(t[i])
                    b.limit_ns = _second_end_ns(b.t0_ns, ev.origin_ns)
                j = min(int(np.searchsorted(t, b.limit_ns)), i + self.max_samples - b.count)
                b.parts.append({k: v[i:j] for k, v in cols.items()})
                b.count += j - i
                i = j
                if i < n or b.count == self.max_samples:
                    self._flush_passages(b)
        if b.count and stop_ns >= b.limit_ns:
            self._flush_passages(b)
        b.end_ns = max(stop_ns, int(t[-1]) + 1) if n else max(stop_ns, b.end_ns or stop_ns)
        if n:
            self._sync(int(t[-1]), ev.origin_ns)

    def _flush_any(self, b: _Buffer | _Passages) -> None:
        (self._flush_passages if isinstance(b, _Passages) else self._flush)(b)

    def _flush_passages(self, b: _Passages) -> None:
        if not b.count:
            return
        cols = {k: np.concatenate([p[k] for p in b.parts]) for k in b.parts[0]}
        self._hold(b.topic, b.t0_ns, encode_passages(cols), b.sequence)
        b.sequence += 1
        b.parts, b.count = [], 0

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            for b in self._buffers.values():
                self._flush_any(b)
            self._release(everything=True)
            for topic in sorted(self._buffers):   # the topics handed in with no message
                self._channel(topic)
            self._writer.finish()
        finally:
            if isinstance(self._writer, WriterThread):
                self._writer.join()
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _second_end_ns(t_ns: int, origin_ns: int) -> int:
    """The first recording time after ``t_ns`` that starts a whole second from ``origin_ns``."""
    return origin_ns + ((t_ns - origin_ns) // NS_PER_S + 1) * NS_PER_S


def _second_end(index: int, rate_hz: float) -> int:
    """The first sample index after ``index`` that starts a whole second of the grid."""
    if float(rate_hz).is_integer():
        r = int(rate_hz)
        return (index // r + 1) * r
    return max(index + 1, math.ceil((math.floor(index / rate_hz) + 1) * rate_hz))
