"""What a recording's summary tells, checked: channels, time span, attachments and metadata.

A finished file's summary is read with the ``mcap`` library (no chunk is decompressed by it);
its chunk index is checked against the chunk records it names, and a file without a usable
summary (a logger that died, a damaged index) is scanned linearly instead with
:class:`pipeline.mcap_scan.McapScan`. The summary knows when the last messages start, not how
many samples they hold, so the data's end is read from the chunks that hold each channel's last
message.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from mcap.reader import make_reader

from .chunk import NS_PER_S
from .codec import CodecError, decode_samples
from .mcap_records import CHUNK, RECORD_HEADER
from .mcap_scan import McapScan, Message
from .proto import SAMPLE_CHUNK
from .rechunk import message_problem

#: the data's end is taken from at most this many chunks: for each channel the one that holds
#: its last message
END_CHUNKS = 16


@dataclass
class SummaryInfo:
    summary: object | None                  # the mcap library's Summary, None when scanned
    available: dict[str, str] = field(default_factory=dict)   # topic -> schema name
    origin_ns: int | None = None            # the earliest message time
    end_ns: int | None = None               # the end of the last samples
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    index_problem: str | None = None        # why the summary's chunk index was not used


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
    """No usable summary: channels and time span (to the end of the last samples) by a scan."""
    info = SummaryInfo(None, index_problem=index_problem)
    f.seek(0)
    scan = McapScan(f)
    for g in scan.linear():
        end = max([g.end_ns, *(e for m in g.messages if (e := sample_end_ns(scan, m)) is not None)])
        info.origin_ns = g.start_ns if info.origin_ns is None else min(info.origin_ns, g.start_ns)
        info.end_ns = end if info.end_ns is None else max(info.end_ns, end)
    for topic, sid in scan.channels.values():
        info.available[topic] = scan.schemas.get(sid, "")
    info.attachments, info.metadata = scan.attachments, scan.metadata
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


__all__ = ["END_CHUNKS", "SummaryInfo", "read_summary", "sample_end_ns"]
