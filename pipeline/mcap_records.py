"""MCAP records at the byte level: opcodes, little-endian fields, chunk headers, decompression.

The pieces :mod:`pipeline.mcap_scan` reads a damaged file with (and :mod:`pipeline.follow` a
growing one): every read is bounds-checked and raises :class:`Damaged` instead of running past
a record, so a bad length can never make the reader allocate or seek without limit.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

MAGIC = b"\x89MCAP0\r\n"
#: opcode (1 byte) and length (8 bytes) in front of every record
RECORD_HEADER = 9
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
ATTACHMENT, METADATA, DATA_END = 0x09, 0x0C, 0x0F
KNOWN_OPCODES = set(range(0x01, 0x10))
NAMES = {HEADER: "header", FOOTER: "footer", SCHEMA: "schema", CHANNEL: "channel",
         MESSAGE: "message", CHUNK: "chunk", 0x07: "message index", 0x08: "chunk index",
         ATTACHMENT: "attachment", 0x0A: "attachment index", 0x0B: "statistics",
         METADATA: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", DATA_END: "data end"}
#: decompressed data are read in pieces of up to this size (a chunk of a bench file in one), never
#: more than the chunk header's uncompressed size (plus one byte, to tell a longer stream): memory
#: follows what the data really hold, whatever the compressed frame declares
DECOMPRESS_PIECE = 1 << 26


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


def decompress(compression: str, data: bytes, size: int) -> bytes:
    """The ``size`` bytes of a chunk's ``data``, compressed with ``compression`` ("" for none).

    Streaming, with a cap: a frame that would give more than ``size`` bytes (a decompression
    bomb, or a damaged size) stops one byte past it, so memory never exceeds what an honest
    chunk of the header's size takes; :class:`Damaged` if the length differs from ``size``.
    """
    if compression == "":
        out = bytes(data)
    elif compression in ("zstd", "lz4"):
        try:
            out = _capped(_reader(compression, bytes(data)), size + 1)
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


def _capped(read, limit: int) -> bytes:
    """At most ``limit`` bytes from ``read``, in pieces of :data:`DECOMPRESS_PIECE`."""
    pieces, n = [], 0
    while n < limit:
        piece = read(min(DECOMPRESS_PIECE, limit - n))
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


__all__ = ["Body", "CHUNK", "ChunkHeader", "Damaged", "MAGIC", "NAMES", "RECORD_HEADER", "decompress",
           "parse_chunk_header"]
