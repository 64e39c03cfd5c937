"""Reading an MCAP file record by record, surviving damage.

The ``mcap`` library's readers stop at the first damaged byte. Bench files are messy (a logger
that died leaves no summary and maybe half a record; a disk error leaves garbage inside a
chunk), so :class:`McapScan` reads the records itself: every chunk is decompressed and checked
against its CRC on its own, a damaged record is reported and skipped, and after garbage bytes
the reader resynchronises on the next well-formed chunk. Messages come out in groups (one per
chunk); :func:`time_ordered` merges groups stored out of time order.
"""

from __future__ import annotations

import hashlib
import heapq
import os
import struct
import zlib
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator, NamedTuple

from .mcap_records import (ATTACHMENT, CHANNEL, CHUNK, DATA_END, FOOTER, HEADER, KNOWN_OPCODES, MAGIC,
                           MESSAGE, METADATA, NAMES, RECORD_HEADER, SCHEMA, Body, Damaged, decompress,
                           parse_chunk_header)

#: chunks whose time ranges may interleave (out-of-order storage) and still come out in order
REORDER_WINDOW = 8
_RESYNC_BLOCK = 1 << 20
#: the size of a CRC-less group's digest (BLAKE2b): a false match would drop a chunk
_DIGEST_BYTES = 16
#: what is digested of each message before its data: log time, channel id, data length
_MESSAGE_KEY = struct.Struct("<QHQ")


class Problem(NamedTuple):
    kind: str          # a key of pipeline.diagnostics.KINDS
    offset: int        # byte offset in the file
    detail: str
    t_ns: int | None   # recording time concerned, when known
    duration_ns: int = 0


class Message(NamedTuple):
    log_time: int
    channel_id: int
    data: memoryview   # into its chunk's decompressed bytes (not copied)


@dataclass
class Group:
    """The messages of one chunk (or one unchunked message), sorted by log time."""

    offset: int
    messages: list[Message]
    crc: int = 0

    @property
    def start_ns(self) -> int:
        return self.messages[0].log_time

    @property
    def end_ns(self) -> int:
        return self.messages[-1].log_time


@dataclass
class McapScan:
    """Schemas, channels, attachments and metadata met so far, and the message groups.

    ``report(problem)`` receives every damaged or missing part (None: ignore them);
    ``log(definition)`` each schema and channel definition met, ``(kind, id, value)`` for
    :meth:`define` (a pass taking over records read before: :class:`pipeline.mcap_summary.Head`).
    """

    f: object
    report: Callable[[Problem], None] | None = None
    schemas: dict[int, str] = field(default_factory=dict)        # id -> schema name
    channels: dict[int, tuple[str, int]] = field(default_factory=dict)  # id -> (topic, schema id)
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    last_ns: int | None = None  # latest message time read so far
    log: Callable[[tuple], None] | None = None

    def __post_init__(self):
        self.size = os.fstat(self.f.fileno()).st_size

    def _problem(self, kind, offset, detail, t_ns=None, duration_ns=0) -> None:
        if t_ns is None:
            t_ns = self.last_ns
        if self.report is not None:
            self.report(Problem(kind, offset, detail, t_ns, duration_ns))

    def _read(self, pos: int, n: int) -> bytes:
        """Up to ``n`` bytes at ``pos``; nothing for an offset outside the file (a damaged index
        or length may point anywhere, even past what the file system can seek to)."""
        if not 0 <= pos < self.size or n <= 0:
            return b""
        self.f.seek(pos)
        return self.f.read(min(n, self.size - pos))

    # -- the data section, linearly -------------------------------------------------------
    def linear(self) -> Iterator[Group]:
        """Every group in file order, from the first record to the footer or the file's end."""
        pos = len(MAGIC)
        while True:
            if pos + RECORD_HEADER > self.size:
                if pos < self.size:
                    self._problem("truncated", pos, f"the file ends {self.size - pos} bytes into a "
                                  "record header; the rest of the recording is missing")
                else:
                    self._problem("unfinished", pos, "no summary and no footer: the writer did "
                                  "not finish; read linearly to the last whole record")
                return
            opcode, length = struct.unpack("<BQ", self._read(pos, RECORD_HEADER))
            if opcode not in KNOWN_OPCODES or opcode == HEADER and pos != len(MAGIC):
                nxt = self._resync(pos + 1)
                self._problem("corrupt", pos, f"garbage bytes {pos}..{nxt if nxt else self.size} "
                              "(no valid record): skipped")
                if nxt is None:
                    return
                pos = nxt
                continue
            end = pos + RECORD_HEADER + length
            if end > self.size:
                nxt = self._resync(pos + 1)
                if nxt is None:
                    self._problem("truncated", pos, f"the file ends inside a {NAMES[opcode]} record "
                                  f"(byte {pos}, {end - self.size} bytes missing); the recording "
                                  "is read up to there", self._chunk_start(pos))
                    return
                self._problem("corrupt", pos, f"a {NAMES[opcode]} record at byte {pos} claims "
                              f"{length} bytes: skipped up to byte {nxt}")
                pos = nxt
                continue
            if opcode in (FOOTER, DATA_END):
                return
            body = self._read(pos + RECORD_HEADER, length)
            group = self._record(opcode, body, pos)
            if group is not None:
                yield self._seen(group)
            pos = end

    def _seen(self, g: Group) -> Group:
        self.last_ns = g.end_ns if self.last_ns is None else max(self.last_ns, g.end_ns)
        return g

    def _chunk_start(self, pos: int) -> int | None:
        """The start time of a (possibly cut) chunk record at ``pos``, when its header is whole."""
        head = self._read(pos, RECORD_HEADER + 24)
        if len(head) == RECORD_HEADER + 24 and head[0] == CHUNK:
            return struct.unpack_from("<Q", head, RECORD_HEADER)[0]
        return None

    def _record(self, opcode: int, body: bytes, pos: int) -> Group | None:
        try:
            if opcode == CHUNK:
                return self._chunk(body, pos)
            if opcode in (SCHEMA, CHANNEL):
                self._definition(opcode, Body(body))
            elif opcode == MESSAGE:
                m = self._message(Body(body))
                return Group(pos, [m])
            elif opcode == ATTACHMENT:
                self._attachment(body)
            elif opcode == METADATA:
                b = Body(body)
                name = b.string()
                self.metadata[name] = b.string_map()
        except Damaged as e:
            self._problem("corrupt", pos, f"a {NAMES[opcode]} record at byte {pos} is damaged "
                          f"({e}): skipped")
        return None

    def _definition(self, opcode: int, b: Body) -> None:
        if opcode == SCHEMA:
            key = b.u16()
            definition = ("schemas", key, b.string())
        else:
            key, sid = b.u16(), b.u16()
            definition = ("channels", key, (b.string(), sid))
        self.define(*definition)
        if self.log is not None:
            self.log(definition)

    def define(self, kind: str, key: int, value) -> None:
        """Schema ``key`` is named ``value`` (``kind`` "schemas"), or channel ``key`` is
        ``value`` = (topic, schema id) ("channels")."""
        getattr(self, kind)[key] = value

    def _message(self, b: Body) -> Message:
        cid, _seq, log_time, _pub = struct.unpack("<HIQQ", b.take(22))
        return Message(log_time, cid, b.take(b.end - b.pos))

    def _attachment(self, body: bytes) -> None:
        b = Body(body)
        b.u64(), b.u64()
        name = b.string()
        b.string()
        data = b.take(b.u64())
        crc_pos = b.pos
        crc = b.u32()
        if crc and zlib.crc32(body[:crc_pos]) != crc:
            raise Damaged("attachment fails its CRC")
        self.attachments[name] = bytes(data)

    def _chunk(self, body: bytes, pos: int) -> Group | None:
        h = None
        try:
            h = parse_chunk_header(body)
            data = decompress(h.compression, memoryview(body)[h.data_pos:h.data_pos + h.data_len], h.size)
            if h.crc and zlib.crc32(data) != h.crc:
                raise Damaged("its CRC does not match")
            return self._chunk_records(data, pos, h.crc)
        except Damaged as e:
            when = ""
            if h is not None and h.end_ns >= h.start_ns:
                when = f", messages {h.start_ns}..{h.end_ns} ns"
            self._problem("corrupt", pos, f"chunk at byte {pos}{when} is damaged ({e}): its "
                          "messages are skipped", None if h is None else h.start_ns,
                          0 if h is None else max(0, h.end_ns - h.start_ns))
            return None

    def _chunk_records(self, data: bytes, pos: int, crc: int) -> Group | None:
        mv = memoryview(data)
        k, n = 0, len(data)
        messages: list[Message] = []
        while k < n:
            if k + RECORD_HEADER > n:
                raise Damaged("a record header runs past the chunk end")
            opcode, length = struct.unpack_from("<BQ", mv, k)
            if k + RECORD_HEADER + length > n:
                raise Damaged(f"a {NAMES.get(opcode, 'record')} runs past the chunk end")
            b = Body(mv, k + RECORD_HEADER, k + RECORD_HEADER + length)
            if opcode == MESSAGE:
                messages.append(self._message(b))
            elif opcode in (SCHEMA, CHANNEL):
                self._definition(opcode, b)
            k += RECORD_HEADER + length
        if not messages:
            return None
        messages.sort(key=lambda m: m.log_time)
        return Group(pos, messages, crc)

    def _resync(self, pos: int) -> int | None:
        """The offset of the next well-formed chunk (or data-end) record at or after ``pos``."""
        while pos < self.size:
            block = self._read(pos, _RESYNC_BLOCK)
            k = _next_tag(block, 0)
            while k >= 0:
                if self._plausible(pos + k):
                    return pos + k
                k = _next_tag(block, k + 1)
            pos += _RESYNC_BLOCK
        return None

    def _plausible(self, pos: int) -> bool:
        """A chunk record whose lengths agree and whose compression is known, or a data end."""
        head = self._read(pos, RECORD_HEADER + 48)
        if len(head) < RECORD_HEADER:
            return False
        opcode, length = struct.unpack_from("<BQ", head)
        if opcode == DATA_END:
            return length == 4 and pos + 13 <= self.size
        if len(head) < RECORD_HEADER + 40 or pos + RECORD_HEADER + length > self.size:
            return False
        comp_len = struct.unpack_from("<I", head, RECORD_HEADER + 28)[0]
        if comp_len not in (0, 3, 4):
            return False
        comp = head[RECORD_HEADER + 32:RECORD_HEADER + 32 + comp_len]
        if comp not in (b"", b"lz4", b"zstd"):
            return False
        data_len = struct.unpack_from("<Q", head, RECORD_HEADER + 32 + comp_len)[0]
        return 40 + comp_len + data_len == length

    # -- the chunks an index points to -----------------------------------------------------
    def indexed(self, chunk_indexes: Iterable) -> Iterator[Group]:
        """The chunks of a summary's chunk index, in order of their start time."""
        for ci in sorted(chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)):
            pos = ci.chunk_start_offset
            head = self._read(pos, RECORD_HEADER)
            ok = len(head) == RECORD_HEADER and head[0] == CHUNK
            length = struct.unpack_from("<Q", head, 1)[0] if ok else 0
            if not ok or pos + RECORD_HEADER + length > self.size:
                self._problem("corrupt", pos, f"the index points to no chunk at byte {pos}: its "
                              "messages are skipped", ci.message_start_time,
                              ci.message_end_time - ci.message_start_time)
                continue
            g = self._chunk(self._read(pos + RECORD_HEADER, length), pos)
            if g is not None:
                yield self._seen(g)


def _next_tag(block: bytes, k: int) -> int:
    """The next position at or after ``k`` holding a chunk or data-end opcode (-1: none)."""
    hits = [i for i in (block.find(b"\x06", k), block.find(b"\x0f", k)) if i >= 0]
    return min(hits) if hits else -1


class Fingerprint(NamedTuple):
    """What duplicate detection keeps of a group: no message data, so no chunk stays alive."""

    offset: int
    start_ns: int
    end_ns: int
    count: int
    crc: int
    digest: bytes   # of the messages, for a group without a CRC (b"" with one)


def fingerprint(g: Group) -> Fingerprint:
    """``g``'s :class:`Fingerprint` (its messages digested only when it has no CRC)."""
    return Fingerprint(g.offset, g.start_ns, g.end_ns, len(g.messages), g.crc,
                       b"" if g.crc else _digest(g))


def _digest(g: Group) -> bytes:
    h = hashlib.blake2b(digest_size=_DIGEST_BYTES)
    for m in g.messages:
        h.update(_MESSAGE_KEY.pack(m.log_time, m.channel_id, len(m.data)))
        h.update(m.data)
    return h.digest()


def time_ordered(groups: Iterable[Group], window: int = REORDER_WINDOW,
                 on_reorder: Callable[[Group, int, bool], None] | None = None,
                 on_duplicate: Callable[[Group, Fingerprint], None] | None = None,
                 ordered: bool = False) -> Iterator[Message]:
    """Messages of ``groups`` in log-time order, for groups displaced by fewer than ``window``.

    A group whose bytes repeat one of the last ``window`` groups (same times, count and CRC, or
    without a CRC the same messages) is a duplicated chunk: ``on_duplicate(group, original)``
    (the original's :class:`Fingerprint`) and it is dropped. A group lying wholly before the
    start of a group stored ahead of it is ``on_reorder(group, latest_start_ns, late)`` (overlapping
    time ranges, as interleaving writers make, are normal and not reported); ``late``: it starts
    before messages already given out, so its messages come out of time order (displaced beyond
    the window, or an index that lied on the ``ordered`` path); it is reported then too.

    Messages are held until no later group can precede them: before the earliest start of the
    last ``window`` groups; with ``ordered`` (groups said to come in start-time order, as a
    summary's chunk index sorts them) before the latest start, so about one chunk is held,
    until a group starts before that (an index that lies): from then on the full window.
    """
    heap: list[tuple[int, int, Message]] = []
    recent: deque[Fingerprint] = deque(maxlen=window)
    serial = 0
    latest = None   # the latest group start so far
    given = None    # the log time of the last message given out
    for g in groups:
        dup = next((r for r in recent if _same(r, g)), None)
        if dup is not None:
            if on_duplicate:
                on_duplicate(g, dup)
            continue
        if latest is not None and g.start_ns < latest:
            ordered = False
            late = given is not None and g.start_ns < given
            if (g.end_ns < latest or late) and on_reorder:
                on_reorder(g, latest, late)
        latest = g.start_ns if latest is None else max(latest, g.start_ns)
        recent.append(fingerprint(g))
        for m in g.messages:
            heapq.heappush(heap, (m.log_time, serial, m))
            serial += 1
        watermark = latest if ordered else min(r.start_ns for r in recent)
        while heap and heap[0][0] < watermark:
            given = heap[0][0]
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def _same(r: Fingerprint, g: Group) -> bool:
    """Whether group ``g`` repeats the group fingerprinted ``r`` (a CRC-less group and one with
    a CRC are compared by their messages only when the earlier one had none)."""
    if r.count != len(g.messages) or r.start_ns != g.start_ns or r.end_ns != g.end_ns:
        return False
    if r.crc and g.crc:
        return r.crc == g.crc
    return bool(r.digest) and r.digest == _digest(g)


__all__ = ["Fingerprint", "Group", "McapScan", "Message", "Problem", "REORDER_WINDOW", "fingerprint",
           "time_ordered"]
