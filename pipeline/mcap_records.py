"""MCAP records at the byte level: opcodes, little-endian fields, chunk headers, decompression.

The pieces :mod:`pipeline.mcap_scan` reads a damaged file with (and :mod:`pipeline.follow` a
growing one): every read is bounds-checked and raises :class:`Damaged` instead of running past
a record, so a bad length can never make the reader allocate or seek without limit. And
:class:`ChunkedWriter`, which writes what the mcap library's ``Writer`` writes, byte for byte,
with its per-message Python reduced to one ``struct`` pack.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass

from mcap.data_stream import RecordBuilder
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer, Header,
                          Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)

MAGIC = b"\x89MCAP0\r\n"
#: opcode (1 byte) and length (8 bytes) in front of every record
RECORD_HEADER = 9
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
ATTACHMENT, METADATA, DATA_END = 0x09, 0x0C, 0x0F
MESSAGE_INDEX, CHUNK_INDEX, ATTACHMENT_INDEX, STATISTICS = 0x07, 0x08, 0x0A, 0x0B
METADATA_INDEX = 0x0D
KNOWN_OPCODES = set(range(0x01, 0x10))
NAMES = {HEADER: "header", FOOTER: "footer", SCHEMA: "schema", CHANNEL: "channel",
         MESSAGE: "message", CHUNK: "chunk", 0x07: "message index", 0x08: "chunk index",
         ATTACHMENT: "attachment", 0x0A: "attachment index", 0x0B: "statistics",
         METADATA: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", DATA_END: "data end"}
#: decompressed data are read in pieces of DECOMPRESS_RATIO times the compressed data (at least
#: DECOMPRESS_PIECE), never more than the chunk header's uncompressed size (plus one byte, to tell
#: a longer stream): an honest chunk in one read, while memory follows what the data really hold,
#: whatever a damaged header or frame declares (the decompressors allocate a read's size first)
DECOMPRESS_PIECE = 1 << 20
DECOMPRESS_RATIO = 16   # bench data compress 1.1-3x; more is a bomb or damage


class Damaged(Exception):
    """A record that does not parse."""


class Body:
    """Sequential little-endian reads from a record body, raising :class:`Damaged` past its end."""

    def __init__(self, data, pos: int = 0, end: int | None = None):
        self.data, self.pos = memoryview(data), pos
        self.end = len(data) if end is None else end

    def take(self, n: int):
        if n < 0 or self.pos + n > self.end:
            raise Damaged(f"field runs past the record end ({self.pos}+{n} > {self.end})")
        v = self.data[self.pos:self.pos + n]
        self.pos += n
        return v

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        try:
            return bytes(self.take(self.u32())).decode("utf-8")
        except UnicodeDecodeError:
            raise Damaged("a string is not UTF-8") from None

    def string_map(self) -> dict[str, str]:
        n = self.u32()
        end = self.pos + n
        out = {}
        while self.pos < end:
            k = self.string()
            out[k] = self.string()
        if self.pos != end:
            raise Damaged("a map runs past its length")
        return out


def decompress(compression: str, data, size: int) -> bytes:
    """The ``size`` bytes of a chunk's ``data`` (bytes or a memoryview of them, read without a
    copy), compressed with ``compression`` ("" for none).

    Streaming, with a cap: a frame that would give more than ``size`` bytes (a decompression
    bomb, or a damaged size) stops one byte past it, so memory never exceeds what an honest
    chunk of the header's size takes; :class:`Damaged` if the length differs from ``size``.
    """
    if compression == "":
        out = bytes(data)
    elif compression in ("zstd", "lz4"):
        try:
            piece = max(DECOMPRESS_PIECE, DECOMPRESS_RATIO * len(data))
            out = _capped(_reader(compression, data), size + 1, piece)
        except Exception as e:  # each library has its own error types
            raise Damaged(f"{compression} data do not decompress ({e})") from None
    else:
        raise Damaged(f"unknown compression {compression!r}")
    what = compression or "uncompressed"
    if len(out) > size:
        raise Damaged(f"{what} data give more than the {size} bytes the chunk header says")
    if len(out) < size:
        raise Damaged(f"{what} data give {len(out)} bytes, the chunk header says {size}")
    return out


def _reader(compression: str, data: bytes):
    """``read(n)``: up to ``n`` more decompressed bytes (b"" at the end)."""
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True).read
    import lz4.frame
    d = lz4.frame.LZ4FrameDecompressor()
    state = {"data": data}

    def read(n: int) -> bytes:
        if d.eof:
            return b""
        piece = d.decompress(state["data"], max_length=n)
        state["data"] = b""
        return piece
    return read


def _capped(read, limit: int, piece_bytes: int) -> bytes:
    """At most ``limit`` bytes from ``read``, in pieces of ``piece_bytes``."""
    pieces, n = [], 0
    while n < limit:
        piece = read(min(piece_bytes, limit - n))
        if not piece:
            break
        pieces.append(piece)
        n += len(piece)
    return b"".join(pieces)


@dataclass
class ChunkHeader:
    """A chunk record's header: its messages' time span, and where its (compressed) data lie."""

    start_ns: int
    end_ns: int
    size: int
    crc: int
    compression: str
    data_pos: int
    data_len: int


def parse_chunk_header(body) -> ChunkHeader:
    """The header fields of a chunk record's body; :class:`Damaged` if they run past it."""
    b = Body(body)
    start, end, size, crc = b.u64(), b.u64(), b.u64(), b.u32()
    comp = b.string()
    n = b.u64()
    if b.pos + n > len(body):
        raise Damaged("chunk data run past the record end")
    return ChunkHeader(start, end, size, crc, comp, b.pos, n)


#: a message record up to its data: opcode, length, channel id, sequence, log and publish time
_MESSAGE = struct.Struct("<BQHIQQ")
#: a chunk record up to its compression's name: opcode, length, start and end time, size, CRC
_CHUNK = struct.Struct("<BQQQQI")


class ChunkedWriter:
    """The bytes of the mcap library's ``Writer`` (1.6; chunked, every index, the statistics,
    summary offsets and CRCs, no data-section CRC), for its calls the sink makes.

    The library builds each message as a record object written field by field into a stream;
    here a message is one packed header beside its data, the chunk a join of those, its message
    indexes one pack per channel. The rarer records are the library's own record types.
    ``compression``: "", "lz4" or "zstd".
    """

    def __init__(self, stream, compression: str = "lz4", chunk_size: int = 1 << 20):
        self._stream, self._compression, self._chunk_size = stream, compression, chunk_size
        self._pos = stream.tell()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)   # messages per channel id
        self._messages = self._chunks = self._attachments = self._metadata = 0
        self._start = self._end = 0                              # the file's message log times
        self._buffer = bytearray(chunk_size)   # the chunk's records, kept from chunk to chunk
        self._new_chunk()

    def _new_chunk(self) -> None:
        self._size = self._n = self._chunk_start = self._chunk_end = 0
        self._index: dict[int, list[int]] = {}   # per channel: log time, offset, log time, ...

    def _out(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)

    def _in_chunk(self, record) -> None:
        b = RecordBuilder()
        record.write(b)
        self._put(b.end())
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _put(self, data: bytes) -> None:
        """Append to the chunk's records, in the buffer (a new one each time would be fresh
        memory from the system: page faults that cost more than the writing)."""
        end = self._size + len(data)
        if end > len(self._buffer):
            self._buffer += bytes(end + len(self._buffer) // 2 - len(self._buffer))
        self._buffer[self._size:end] = data
        self._size = end

    def start(self, profile: str = "", library: str = "") -> None:
        self._out(MAGIC)
        self._record(Header(profile, library))

    def _record(self, record) -> int:
        """Write a record outside the chunks; return its length."""
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        self._out(data)
        return len(data)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._in_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel_id = len(self._channels) + 1
        self.add_channel(channel_id, topic, message_encoding, schema_id)
        return channel_id

    def add_channel(self, channel_id: int, topic: str, message_encoding: str, schema_id: int) -> None:
        """A channel whose id the caller chose (unused so far), its record in the chunk in progress."""
        channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata={})
        self._channels.append(channel)
        self._in_chunk(channel)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        if self._messages:
            self._start, self._end = min(self._start, log_time), max(self._end, log_time)
        else:
            self._start = self._end = log_time
        self._messages += 1
        self._counts[channel_id] += 1
        if self._n:
            self._chunk_start = min(self._chunk_start, log_time)
            self._chunk_end = max(self._chunk_end, log_time)
        else:
            self._chunk_start = self._chunk_end = log_time
        self._n += 1
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index += (log_time, self._size)
        self._put(_MESSAGE.pack(MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time))
        self._put(data)
        if self._size > self._chunk_size:
            self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._pos
        self._metadata += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._record(
            Metadata(name=name, metadata=data)), name=name))

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        offset = self._pos
        self._attachments += 1
        length = self._record(Attachment(create_time=create_time, log_time=log_time, name=name,
                                         media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=length, create_time=create_time, log_time=log_time,
            data_size=len(data), name=name, media_type=media_type))

    def _finish_chunk(self) -> None:
        """The chunk in progress and its message indexes (none without a message: the schemas
        and channels in it wait for the next)."""
        if not self._n:
            return
        self._chunks += 1
        with memoryview(self._buffer)[:self._size] as data:   # released: the buffer may grow again
            if self._compression == "lz4":
                import lz4.frame
                packed = lz4.frame.compress(data)
            elif self._compression == "zstd":
                import zstandard
                packed = zstandard.compress(data)
            else:
                packed = data
            comp = self._compression.encode()
            chunk_offset = self._pos
            self._out(_CHUNK.pack(CHUNK, 40 + len(comp) + len(packed), self._chunk_start,
                                  self._chunk_end, len(data), zlib.crc32(data))
                      + struct.pack(f"<I{len(comp)}sQ", len(comp), comp, len(packed)))
            self._out(packed)
            chunk_length = self._pos - chunk_offset
            offsets, pieces, at = {}, [], self._pos
            for cid, entries in self._index.items():
                offsets[cid] = at
                pieces.append(struct.pack(f"<BQHI{len(entries)}Q", MESSAGE_INDEX, 6 + 8 * len(entries),
                                          cid, 8 * len(entries), *entries))
                at += len(pieces[-1])
            self._out(b"".join(pieces))
            self._chunk_indexes.append(ChunkIndex(
                message_start_time=self._chunk_start, message_end_time=self._chunk_end,
                chunk_start_offset=chunk_offset, chunk_length=chunk_length,
                message_index_offsets=offsets, message_index_length=at - chunk_offset - chunk_length,
                compression=self._compression, compressed_size=len(packed), uncompressed_size=len(data)))
        self._new_chunk()

    def flush(self) -> None:
        """Finish the chunk in progress (if it holds a message) and flush the stream."""
        self._finish_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer (the stream stays open)."""
        self._finish_chunk()
        self._record(DataEnd(0))
        summary_start = self._pos
        b = RecordBuilder()
        stats = Statistics(
            message_count=self._messages, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=self._attachments,
            metadata_count=self._metadata, chunk_count=self._chunks,
            message_start_time=self._start, message_end_time=self._end,
            channel_message_counts=self._counts)
        groups = []
        for opcode, records in ((SCHEMA, self._schemas), (CHANNEL, self._channels),
                                (STATISTICS, [stats]), (CHUNK_INDEX, self._chunk_indexes),
                                (ATTACHMENT_INDEX, self._attachment_indexes),
                                (METADATA_INDEX, self._metadata_indexes)):
            start = b.count
            for r in records:
                r.write(b)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                        group_length=b.count - start))
        offsets_start = summary_start + b.count
        for g in groups:
            g.write(b)
        summary = b.end()
        crc = zlib.crc32(struct.pack("<BQQQ", FOOTER, 20, summary_start if summary else 0,
                                     offsets_start), zlib.crc32(summary))
        self._out(summary)
        self._record(Footer(summary_start=summary_start if summary else 0,
                            summary_offset_start=offsets_start, summary_crc=crc))
        self._out(MAGIC)


__all__ = ["ChunkedWriter", "Body", "CHUNK", "ChunkHeader", "Damaged", "MAGIC", "NAMES", "RECORD_HEADER", "decompress",
           "parse_chunk_header"]
