"""MCAP sink: every signal it is given, written per the recording contract.

Samples are buffered per topic and written as ``SampleChunk`` messages of at least a few thousand
samples (at most ``max_samples``, and at most ``max_span_s`` of recording time). Messages end on
whole seconds of the signal's grid, and each time the recording time written passes a whole
second the MCAP chunk in progress is finished and the file flushed, so that a replay killed at
any moment leaves a file readable (linearly, see :mod:`pipeline.mcap_scan`) up to the last
second or so. Problems found in the recording go to ``/diagnostics`` as JSON messages
(:mod:`pipeline.diagnostics`). The rig and the command line travel in the file: the rig as the
``rig.toml`` attachment, the command as metadata.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from . import __version__
from .chunk import NS_PER_S, Chunk, EventChunk, index_to_ns
from .codec import encode_passages, encode_samples
from .diagnostics import DIAGNOSTIC_SCHEMA, DIAGNOSTIC_SCHEMA_NAME, DIAGNOSTICS_TOPIC, Diagnostic
from .mcap_source import RIG_ATTACHMENT
from .proto import BLADE_PASSAGES, FILE_DESCRIPTOR_SET, SAMPLE_CHUNK

#: a topic not written for this long (recording time) no longer holds back the flushes
STALE_S = 2.0
#: a SampleChunk message holds at most this many samples, and at most this much recording: the
#: second bounds what a killed replay loses
MAX_SAMPLES, MAX_SPAN_S = 65536, 1.0
#: MCAP chunks are cut at this size (bytes) between the flushes on whole seconds
CHUNK_BYTES = 1 << 20
COMPRESSION = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}


@dataclass
class _Buffer:
    channel_id: int
    parts: list = field(default_factory=list)
    start: int = 0
    count: int = 0
    rate_hz: float = 0.0
    unit: str = ""
    origin_ns: int = 0
    dtype: np.dtype | None = None
    sequence: int = 0
    end_ns: int | None = None   # end of the last samples handed in


class McapSink:
    """Write chunks and event chunks to ``path``; ``close()`` finishes the file."""

    def __init__(self, path: str | Path, *, rig_text: str | None = None, command: str | None = None,
                 source: str | None = None, topics=None, compression: str = "lz4",
                 max_samples: int = MAX_SAMPLES, max_span_s: float = MAX_SPAN_S):
        self.path = Path(path)
        self.topics = None if topics is None else set(topics)
        self.max_samples, self.max_span_s = max_samples, max_span_s
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=COMPRESSION[compression], chunk_size=CHUNK_BYTES)
        self._writer.start(profile="", library=f"rotorscope {__version__}")
        self._schema = {
            SAMPLE_CHUNK: self._writer.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET),
            BLADE_PASSAGES: self._writer.register_schema(BLADE_PASSAGES, "protobuf", FILE_DESCRIPTOR_SET),
        }
        self._buffers: dict[str, _Buffer] = {}
        self._diagnostics: int | None = None
        self._synced_s: int | None = None   # whole seconds of recording on disk
        self.written_ns: int | None = None  # latest recording time handed to the writer
        now = time.time_ns()
        meta = {"version": __version__}
        if command:
            meta["command"] = command
        if source:
            meta["source"] = source
        self._writer.add_metadata("rotorscope", meta)
        if rig_text is not None:
            self._writer.add_attachment(now, 0, RIG_ATTACHMENT, "application/toml", rig_text.encode())
        self._closed = False

    def _channel(self, topic: str, schema: str) -> int:
        return self._writer.register_channel(topic, "protobuf", self._schema[schema])

    def write(self, item: Chunk | EventChunk) -> None:
        if self.topics is not None and item.signal not in self.topics:
            return
        if isinstance(item, EventChunk):
            self._write_events(item)
            return
        b = self._buffers.get(item.signal)
        if b is None:
            b = self._buffers[item.signal] = _Buffer(self._channel(item.signal, SAMPLE_CHUNK))
        if not len(item):
            return
        dtype = item.samples.dtype
        if b.count and (item.start != b.start + b.count or dtype != b.dtype
                        or item.rate_hz != b.rate_hz or item.unit != b.unit):
            self._flush(b)
        if not b.count:
            b.start, b.rate_hz, b.unit, b.origin_ns, b.dtype = (
                item.start, item.rate_hz, item.unit, item.origin_ns, dtype)
        cap = min(self.max_samples, max(1, round(self.max_span_s * b.rate_hz)))
        x, k = item.samples, item.start
        while len(x):
            if not b.count:
                b.start = k
            limit = min(b.start + cap, _second_end(b.start, b.rate_hz))
            take = min(len(x), limit - k)
            b.parts.append(x[:take])
            b.count += take
            x, k = x[take:], k + take
            if k >= limit:
                self._flush(b)
        prev_end = b.end_ns
        b.end_ns = index_to_ns(item.origin_ns, item.stop, item.rate_hz)
        if prev_end is None or (b.end_ns - item.origin_ns) // NS_PER_S != (prev_end - item.origin_ns) // NS_PER_S:
            self._sync(b.end_ns, item.origin_ns)  # whole seconds change only when a topic crosses one

    def complete_ns(self) -> int | None:
        """Recording time up to which every sample topic being written is complete.

        Topics lag one another by the chains' latencies; one not written for ``STALE_S`` of
        recording (it ended) no longer counts.
        """
        if self.written_ns is None:
            return None
        active = [b.end_ns for b in self._buffers.values()
                  if b.end_ns is not None and b.end_ns >= self.written_ns - STALE_S * NS_PER_S]
        return min(active) if active else self.written_ns

    def _sync(self, t_ns: int, origin_ns: int) -> None:
        """Put everything on disk each time the topics being written complete a whole second
        (:meth:`complete_ns`), and at the latest when the fastest is two seconds ahead of the disk.
        """
        self.written_ns = t_ns if self.written_ns is None else max(self.written_ns, t_ns)
        s = (self.complete_ns() - origin_ns) // NS_PER_S
        if self._synced_s is None:
            self._synced_s = s
        elif s > self._synced_s or (self.written_ns - origin_ns) // NS_PER_S > self._synced_s + 1:
            self._synced_s = max(s, self._synced_s + 1)
            self._writer.flush()

    def write_diagnostic(self, d: Diagnostic, origin_ns: int | None) -> None:
        """One problem as a JSON message on ``/diagnostics`` (log time = the problem's start)."""
        if self._diagnostics is None:
            sid = self._writer.register_schema(DIAGNOSTIC_SCHEMA_NAME, "jsonschema", DIAGNOSTIC_SCHEMA)
            self._diagnostics = self._writer.register_channel(DIAGNOSTICS_TOPIC, "json", sid)
        t = max(0, d.t_ns)
        self._writer.add_message(self._diagnostics, t, d.to_json(origin_ns), t)

    def _flush(self, b: _Buffer) -> None:
        if not b.count:
            return
        x = b.parts[0] if len(b.parts) == 1 else np.concatenate(b.parts)
        t0 = index_to_ns(b.origin_ns, b.start, b.rate_hz)
        self._writer.add_message(b.channel_id, t0, encode_samples(t0, b.rate_hz, b.unit, x), t0, b.sequence)
        b.sequence += 1
        b.parts, b.count = [], 0

    def _write_events(self, ev: EventChunk) -> None:
        b = self._buffers.get(ev.signal)
        if b is None:
            b = self._buffers[ev.signal] = _Buffer(self._channel(ev.signal, BLADE_PASSAGES))
        if not len(ev):
            return
        cols = dict(ev.fields)
        cols["t_ns"] = ev.t_ns
        t0 = int(cols["t_ns"][0])
        self._writer.add_message(b.channel_id, t0, encode_passages(cols), t0, b.sequence)
        b.sequence += 1
        self._sync(int(cols["t_ns"][-1]), ev.origin_ns)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for b in self._buffers.values():
            self._flush(b)
        self._writer.finish()
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _second_end(index: int, rate_hz: float) -> int:
    """The first sample index after ``index`` that starts a whole second of the grid."""
    if float(rate_hz).is_integer():
        r = int(rate_hz)
        return (index // r + 1) * r
    return max(index + 1, math.ceil((math.floor(index / rate_hz) + 1) * rate_hz))
