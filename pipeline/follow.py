"""Live playback: following a recording that is still being written, and pacing at recording speed.

:class:`FollowSource` reads a bench logger's growing MCAP record by record, waiting for each new
one, until the data section ends (the logger wrote its summary and footer) or the file stops
growing for ``timeout_s``. Decoding and re-cutting into processing chunks on the global grid are
those of a finished file (:class:`pipeline.rechunk.Rechunker`, which
:class:`pipeline.mcap_source.McapSource` uses too), so a followed recording yields exactly the
chunks of the finished file. The origin (sample index 0) is the earliest message time of the
first chunk record (or the first message outside chunks): equal to the finished file's origin
whenever the logger writes in time order, as loggers do.

:func:`paced` delays a chunk stream so that it runs no faster than the recording.
"""

from __future__ import annotations

import os
import time
from io import BytesIO
from pathlib import Path
from typing import Callable, Iterable, Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk as McapChunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from .chunk import Chunk, EventChunk
from .diagnostics import Coalescer, Diagnostic
from .mcap_records import MAGIC, RECORD_HEADER, Damaged, decompress, parse_chunk_header
from .mcap_source import McapSource, RecordingError, RecordingReader
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK
from .rechunk import Rechunker
from .replay_options import FOLLOW_TIMEOUT_S
#: how often a growing file is looked at for new records (a live viewer sees them this late)
POLL_S = 0.05
#: how often ``wait_for_data`` looks for the first message
DATA_POLL_S = 0.2


def wait_for_file(path: Path, timeout_s: float, poll_s: float = POLL_S) -> None:
    """Wait until ``path`` exists and starts with the MCAP magic (a logger may not have begun)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with open(path, "rb") as f:
                head = f.read(len(MAGIC))
            if head == MAGIC:
                return
            if len(head) == len(MAGIC) or not MAGIC.startswith(head):
                raise RecordingError(f"{path}: not an MCAP file")
        except FileNotFoundError:
            pass
        if time.monotonic() > deadline:
            raise RecordingError(f"{path}: no MCAP recording appeared within {timeout_s:g} s")
        time.sleep(poll_s)


class FollowSource(RecordingReader):
    """Iterate the chunks of a growing recording as they are written (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The recording; it may not exist yet (waited for up to ``timeout_s``).
    topics : iterable of str, optional
        The channels to follow; None: every SampleChunk/BladePassages channel. A requested
        channel that never appears is a :class:`RecordingError` when the recording ends.
    chunk_ms, on_gap, on_problem, quality
        As for :class:`pipeline.mcap_source.McapSource`.
    timeout_s : float
        Stop after this long without growth (a logger that died).
    poll_s : float
        How often the file is looked at for new records.
    stop : callable, optional
        Following ends early when it returns True (checked between records).
    """

    def __init__(self, path: str | Path, topics=None, *, chunk_ms: float | None = None,
                 on_gap: Callable[[str, int, int], None] | None = None,
                 on_problem: Callable[[Diagnostic], None] | None = None,
                 quality: bool | Iterable[str] = False, timeout_s: float = FOLLOW_TIMEOUT_S,
                 poll_s: float = POLL_S, stop: Callable[[], bool] | None = None):
        super().__init__(path, topics, on_problem)
        self.chunk_ms, self.on_gap, self.quality = chunk_ms, on_gap, quality
        self.timeout_s, self.poll_s, self.stop = timeout_s, poll_s, stop
        self.position_ns = 0
        self.finished = False      # the data section ended (summary/footer follow)
        self.timed_out = False
        self._problems = Coalescer(self._report)
        self._grid: Rechunker | None = None   # from the first message on, when the origin is known
        self._offset = 0
        self._size = 0

    def progress(self) -> float:
        """Fraction of the bytes written so far that have been read."""
        return 1.0 if not self._size else min(1.0, self._offset / self._size)

    def __iter__(self) -> Iterator[Chunk | EventChunk]:
        wait_for_file(self.path, self.timeout_s, self.poll_s)
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        wanted = None if self.topics is None else set(self.topics)
        with open(self.path, "rb") as f:
            self._offset = len(MAGIC)
            last_growth = time.monotonic()
            while not self.finished:
                if self.stop is not None and self.stop():
                    break
                records = self._read_complete(f)
                if not records:
                    if time.monotonic() - last_growth > self.timeout_s:
                        self.timed_out = True
                        break
                    time.sleep(self.poll_s)
                    continue
                last_growth = time.monotonic()
                for rec in records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        schema = schemas.get(rec.schema_id, "")
                        channels[rec.id] = (rec.topic, schema)
                        self.available[rec.topic] = schema
                    elif isinstance(rec, Attachment):
                        self.attachments[rec.name] = rec.data
                    elif isinstance(rec, Message):
                        if self.origin_ns is None:
                            self.origin_ns = rec.log_time
                        topic, schema = channels.get(rec.channel_id, ("", ""))
                        if wanted is not None and topic not in wanted:
                            continue
                        self.position_ns = max(self.position_ns, rec.log_time)
                        self.end_ns = self.position_ns
                        if schema == SAMPLE_CHUNK:
                            yield from self._rechunker().samples(topic, rec.data, rec.log_time)
                        elif schema == BLADE_PASSAGES:
                            ev = self._rechunker().events(topic, rec.data, rec.log_time)
                            if ev is not None:
                                yield ev
        if self._grid is not None:
            yield from self._grid.flush()
        self._problems.flush()
        if wanted is not None and (self.finished or self.timed_out):
            missing = sorted(wanted - set(self.available))
            if missing:
                have = ", ".join(sorted(self.available)) or "none"
                raise RecordingError(f"{self.path}: no channel {', '.join(missing)} (it has: {have})")

    def _rechunker(self) -> Rechunker:
        """The grid, set up at the first message (the origin is known by then)."""
        if self._grid is None:
            self._grid = Rechunker(self.origin_ns, self._problems, chunk_ms=self.chunk_ms,
                                   quality=self.quality, on_gap=self.on_gap)
            self.channels = self._grid.channels
        return self._grid

    def _read_complete(self, f) -> list:
        """Parse every record written completely since the last call (a partial tail waits)."""
        self._size = os.fstat(f.fileno()).st_size
        if self._size < self._offset:
            raise RecordingError(f"{self.path}: the file shrank while being followed")
        out = []
        while self._offset + RECORD_HEADER <= self._size:
            f.seek(self._offset)
            head = f.read(RECORD_HEADER)
            opcode, length = head[0], int.from_bytes(head[1:], "little")
            end = self._offset + RECORD_HEADER + length
            if end > self._size:
                break
            body = f.read(length)
            if len(body) < length:
                break
            self._offset = end
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                self.finished = True
                break
            out.extend(self._parse(opcode, body))
        return out

    def _chunk(self, body: bytes) -> list:
        """A chunk's records, decompressed with the cap of :func:`pipeline.mcap_records.decompress`
        (a damaged chunk is a ``corrupt`` problem and gives none)."""
        try:
            h = parse_chunk_header(body)
            data = decompress(h.compression, memoryview(body)[h.data_pos:h.data_pos + h.data_len], h.size)
        except Damaged as e:
            self._problems.note("corrupt", "", self.position_ns, f"the chunk ending at byte "
                                f"{self._offset} is damaged ({e}): its messages are skipped")
            return []
        return breakup_chunk(McapChunk("", data, h.end_ns, h.start_ns, 0, len(data)))

    def _parse(self, opcode: int, body: bytes) -> list:
        stream = ReadDataStream(BytesIO(body))
        if opcode == Opcode.CHUNK:
            records = self._chunk(body)
            times = [r.log_time for r in records if isinstance(r, Message)]
            if self.origin_ns is None and times:
                self.origin_ns = min(times)
            return records
        if opcode == Opcode.MESSAGE:
            return [Message.read(stream, len(body))]
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        if opcode == Opcode.ATTACHMENT:
            return [Attachment.read(stream)]
        return []


def _end_s(item: Chunk | EventChunk) -> float:
    return item.stop / item.rate_hz


def paced(items: Iterable[Chunk | EventChunk], speed: float = 1.0,
          sleep: Callable[[float], None] = time.sleep,
          clock: Callable[[], float] = time.monotonic) -> Iterator[Chunk | EventChunk]:
    """Yield ``items`` no faster than ``speed`` × the recording (by each chunk's end time)."""
    t_first = wall0 = None
    for item in items:
        t = _end_s(item)
        if t_first is None:
            t_first, wall0 = t, clock()
        ahead = (t - t_first) / speed - (clock() - wall0)
        if ahead > 0:
            sleep(ahead)
        yield item


def wait_for_data(path: Path, timeout_s: float, poll_s: float = DATA_POLL_S) -> McapSource:
    """Wait until a (growing) recording holds its first message; return a source over it."""
    wait_for_file(path, timeout_s)
    deadline = time.monotonic() + timeout_s
    while True:
        src = McapSource(path)
        if src.origin_ns is not None:
            return src
        if time.monotonic() > deadline:
            raise RecordingError(f"{path}: no message was written within {timeout_s:g} s")
        time.sleep(poll_s)


__all__ = ["FollowSource", "paced", "wait_for_data", "wait_for_file"]
