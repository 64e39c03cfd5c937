"""What a recording's summary tells, checked: channels, time span, attachments and metadata.

A finished file's summary is read with the ``mcap`` library (no chunk is decompressed by it);
its chunk index is checked against the chunk records it names. The summary knows when the last
messages start, not how many samples they hold, so the data's end is read from the chunks that
hold each channel's last message. A file without a usable summary (a logger that died, a damaged
index) is read linearly with :class:`pipeline.mcap_scan.McapScan`, only as far as planning asks
(:class:`Head`); the replay's pass takes over what was read and goes on with the same scan, so
such a file is read once.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Iterator

from mcap.reader import make_reader

from .chunk import NS_PER_S
from .codec import CodecError, decode_samples
from .mcap_records import CHUNK, RECORD_HEADER
from .mcap_scan import REORDER_WINDOW, Group, McapScan, Message, Problem
from .proto import SAMPLE_CHUNK
from .rechunk import message_problem

#: the data's end is taken from at most this many chunks: for each channel the one that holds
#: its last message
END_CHUNKS = 16
#: a summary-less file's origin is the earliest message of at least this many groups (chunks):
#: those stored out of time order within the source's merge window
HEAD_GROUPS = REORDER_WINDOW
#: the records a summary-less file's planning reads are kept for the replay's pass up to this
#: many bytes of messages; planning that reads further keeps none, and the pass reads anew
HEAD_BYTES = 64 << 20


def open_recording(path):
    """``path`` opened for reading (every read of a recording goes through here)."""
    return open(path, "rb")


@dataclass
class SummaryInfo:
    summary: object | None                  # the mcap library's Summary, None when scanned
    available: dict[str, str] = field(default_factory=dict)   # topic -> schema name
    origin_ns: int | None = None            # the earliest message time
    end_ns: int | None = None               # the end of the last samples (so far, with a head)
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    index_problem: str | None = None        # why the summary's chunk index was not used
    head: Head | None = None                # the linear scan of a file without a summary

    @property
    def end_known(self) -> bool:
        """Whether :attr:`end_ns` is the data's end (a summary's, or a scan's to the file end)."""
        return self.head is None or self.head.done


class Head:
    """A summary-less recording read linearly only as far as planning asks (:meth:`until`).

    The groups read are kept, with the problems and the definitions met among them, in file
    order; the replay's pass takes them over (:meth:`take`) and goes on with the same scan. As
    groups come, ``info`` learns the channels, attachments, metadata, the origin (from the
    first :data:`HEAD_GROUPS` groups on, fixed when the pass takes over) and the data's end.
    """

    def __init__(self, path, info: SummaryInfo):
        self.info, self.path, self._f = info, path, open_recording(path)
        self.scan = McapScan(self._f, report=self._keep, log=self._keep)
        info.attachments, info.metadata = self.scan.attachments, self.scan.metadata
        self._groups = self.scan.linear()
        self.kept: list | None = []   # groups, problems and definitions read (None: none kept)
        self.read = 0                 # groups read
        self.done = False             # read to the file's end
        self.taken = False
        self._bytes = 0
        self._defined = True          # a definition since `available` was updated

    def _keep(self, item) -> None:
        self._defined |= isinstance(item, tuple)
        if self.kept is not None:
            self.kept.append(item)

    def until(self, enough: Callable[[], bool]) -> None:
        """Read on until ``enough()`` (and :data:`HEAD_GROUPS` groups are read), or the end."""
        while not (self.done or self.taken) and (self.read < HEAD_GROUPS or not enough()):
            g = next(self._groups, None)
            if g is None:
                self._end()
                break
            self.read += 1
            self._learn(g, self.scan)
            if self.kept is not None:
                self.kept.append(g)
                self._bytes += sum(len(m.data) for m in g.messages)
                if self._bytes > HEAD_BYTES:
                    self.kept = None

    def groups(self) -> Iterator[Group]:
        """The kept groups, read on as they are asked for (planning: the first message rates)."""
        k = 0
        while self.kept is not None:
            while k < len(self.kept):
                if isinstance(self.kept[k], Group):
                    yield self.kept[k]
                k += 1
            if self.done or self.taken:
                return
            n = self.read
            self.until(lambda: self.read > n)

    def take(self, report: Callable[[Problem], None]) -> tuple[McapScan, Iterator[Group]]:
        """A pass over the file: its scan, and every group in file order (problems to
        ``report``): the kept ones and the rest of this scan, or, with none kept (taken already,
        or more than :data:`HEAD_BYTES` read), a new scan from the start."""
        kept, self.kept, self.taken = self.kept, None, True
        if kept is not None:
            return self.scan, self._replayed(kept, report)
        self._f.close()
        scan = McapScan(open_recording(self.path), report=report, log=self._keep)
        return scan, self._learned(scan, scan.linear())

    def _replayed(self, kept: list, report) -> Iterator[Group]:
        scan = self.scan
        scan.schemas, scan.channels = {}, {}   # learned again in the file's order
        for item in kept:
            if isinstance(item, Group):
                yield item
            elif isinstance(item, Problem):
                report(item)
            else:
                scan.define(*item)
        scan.report = report
        yield from self._learned(scan, self._groups)

    def _learned(self, scan: McapScan, groups: Iterator[Group]) -> Iterator[Group]:
        for g in groups:
            self._learn(g, scan)
            yield g
        scan.f.close()
        self.done = True

    def _learn(self, g: Group, scan: McapScan) -> None:
        info = self.info
        end = max([g.end_ns, *(e for m in g.messages if (e := sample_end_ns(scan, m)) is not None)])
        if not self.taken:
            info.origin_ns = g.start_ns if info.origin_ns is None else min(info.origin_ns, g.start_ns)
        info.end_ns = end if info.end_ns is None else max(info.end_ns, end)
        if self._defined:
            self._defined = False
            for topic, sid in scan.channels.values():
                info.available[topic] = scan.schemas.get(sid, "")

    def _end(self) -> None:
        self.done = True
        self._f.close()


def read_summary(f) -> SummaryInfo:
    """The summary of the open recording ``f`` (a linear scan without a usable one)."""
    try:
        summary = make_reader(f).get_summary()
    except Exception:  # no footer, or a damaged summary: read linearly
        summary = None
    if summary is None or not summary.chunk_indexes:
        return _scanned(f, None)
    problem = _bad_index(f, summary)
    if problem:
        return _scanned(f, problem)
    info = SummaryInfo(summary)
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        info.available[ch.topic] = schema.name if schema else ""
    info.origin_ns = min(c.message_start_time for c in summary.chunk_indexes)
    info.end_ns = max(max(c.message_end_time for c in summary.chunk_indexes), _data_end_ns(f, summary))
    info.attachments = _attachments(f)
    info.metadata = _metadata(f)
    return info


def sample_end_ns(scan: McapScan, m: Message) -> int | None:
    """When the samples of a SampleChunk message end (None: not one, or not placeable)."""
    ch = scan.channels.get(m.channel_id)
    if ch is None or scan.schemas.get(ch[1]) != SAMPLE_CHUNK:
        return None
    try:
        t0, rate, _, x = decode_samples(m.data)
    except CodecError:
        return None
    if message_problem(t0, rate, m.log_time) is not None:
        return None
    return t0 + round(len(x) * NS_PER_S / rate)


def _bad_index(f, summary) -> str | None:
    """Why the summary's chunk index cannot be trusted (an entry that points to no chunk record
    of its length), or None."""
    size = os.fstat(f.fileno()).st_size
    for ci in summary.chunk_indexes:
        pos = ci.chunk_start_offset
        head = b""
        if 0 <= pos < size:
            f.seek(pos)
            head = f.read(RECORD_HEADER)
        ok = len(head) == RECORD_HEADER and head[0] == CHUNK
        length = int.from_bytes(head[1:], "little") if ok else 0
        if not ok or RECORD_HEADER + length != ci.chunk_length or pos + ci.chunk_length > size:
            return (f"the summary's chunk index is damaged (its entry for the chunk of "
                    f"{ci.message_start_time} ns points to no chunk at byte {pos}): the file "
                    "is read linearly instead")
    return None


def _data_end_ns(f, summary) -> int:
    """The end of the samples of each channel's last message (:data:`END_CHUNKS` chunks at most)."""
    last: dict[int | None, object] = {}
    for ci in summary.chunk_indexes:
        for cid in ci.message_index_offsets or {None: 0}:
            if cid not in last or ci.message_end_time > last[cid].message_end_time:
                last[cid] = ci
    chosen = sorted({c.chunk_start_offset: c for c in last.values()}.values(),
                    key=lambda c: c.message_end_time)[-END_CHUNKS:]
    scan = McapScan(f)
    scan.schemas.update({k: v.name for k, v in summary.schemas.items()})
    scan.channels.update({k: (c.topic, c.schema_id) for k, c in summary.channels.items()})
    ends = [sample_end_ns(scan, m) for g in scan.indexed(chosen) for m in g.messages]
    return max([e for e in ends if e is not None], default=0)


def _scanned(f, index_problem: str | None) -> SummaryInfo:
    """No usable summary: channels and time span from the file's first groups (:class:`Head`)."""
    info = SummaryInfo(None, index_problem=index_problem)
    info.head = Head(f.name, info)
    info.head.until(lambda: True)
    return info


def _attachments(f) -> dict[str, bytes]:
    f.seek(0)
    try:
        return {a.name: a.data for a in make_reader(f).iter_attachments()}
    except Exception:  # damaged index: find them by scanning
        f.seek(0)
        scan = McapScan(f)
        for _ in scan.linear():
            pass
        return scan.attachments


def _metadata(f) -> dict[str, dict[str, str]]:
    f.seek(0)
    try:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    except Exception:
        return {}


__all__ = ["END_CHUNKS", "HEAD_BYTES", "HEAD_GROUPS", "Head", "SummaryInfo", "open_recording", "read_summary",
           "sample_end_ns"]
