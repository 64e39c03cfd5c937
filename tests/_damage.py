"""Builders of damaged recordings for the reliability tests (bytes surgery on valid files)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from pipeline.testing import chunk_ranges as chunks, records  # noqa: F401  (re-exported)
from pipeline.proto import FILE_DESCRIPTOR_SET, SAMPLE_CHUNK, SampleChunkMsg

DATA_END = 0x0F


def write(path: Path, channels: dict, *, message_len: int = 500, chunk_size: int = 5000,
          rig_text: str | None = None, rates: dict | None = None) -> bytes:
    """A contract recording in many small LZ4 chunks with CRCs; ``rates``: topic -> {msg#: rate}."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4, chunk_size=chunk_size)
        w.start()
        sid = w.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET)
        msgs = []
        for topic, (rate, x) in channels.items():
            cid = w.register_channel(topic, "protobuf", sid)
            field = {np.dtype(np.float64): "samples_f64", np.dtype(np.float32): "samples_f32",
                     np.dtype(np.int32): "samples_i32"}[x.dtype]
            t = 0
            for j, k in enumerate(range(0, len(x), message_len)):
                r = (rates or {}).get(topic, {}).get(j, rate)
                m = SampleChunkMsg(t0_ns=t, rate_hz=r, unit="V")
                getattr(m, field).extend(x[k:k + message_len].tolist())
                msgs.append((t, cid, m.SerializeToString()))
                t += round(len(x[k:k + message_len]) * 1e9 / r)
        msgs.sort(key=lambda m: m[0])
        if rig_text is not None:
            w.add_attachment(0, 0, "rig.toml", "application/toml", rig_text.encode())
        for seq, (t, cid, data) in enumerate(msgs):
            w.add_message(cid, t, data, t, seq)
        w.finish()
    return path.read_bytes()


def data_end(data: bytes) -> int:
    """Offset of the data-end record: cutting there leaves a file with no summary nor footer."""
    return next(p for p, op, n in records(data) if op == DATA_END)


def chunk_record(start_ns: int, end_ns: int, size: int, crc: int, compression: bytes, data: bytes) -> bytes:
    """A chunk record (opcode, length, body) with the given header fields and compressed data."""
    body = (struct.pack("<QQQI", start_ns, end_ns, size, crc) + struct.pack("<I", len(compression))
            + compression + struct.pack("<Q", len(data)) + data)
    return bytes([0x06]) + struct.pack("<Q", len(body)) + body


def bomb(compression: str, size: int) -> bytes:
    """``size`` zero bytes compressed as one frame that declares its size (built in pieces)."""
    piece = bytes(1 << 20)
    if compression == "zstd":
        import zstandard
        c = zstandard.ZstdCompressor(level=1).compressobj(size=size)
        return b"".join([*(c.compress(piece) for _ in range(size // len(piece))), c.flush()])
    import lz4.frame
    c = lz4.frame.LZ4FrameCompressor()
    return b"".join([c.begin(size), *(c.compress(piece) for _ in range(size // len(piece))), c.flush()])


def with_bomb(data: bytes, compression: str, size: int) -> bytes:
    """``data`` cut at its data end (read linearly) with its last chunk's data replaced by a
    decompression bomb of ``size`` bytes; the chunk header keeps its honest uncompressed size."""
    cut = data[:data_end(data)]
    a, b = chunks(cut)[-1]
    start, end, honest, crc = struct.unpack_from("<QQQI", cut, a + 9)
    record = chunk_record(start, end, honest, crc, compression.encode(), bomb(compression, size))
    return cut[:a] + record + cut[b:]


def sample_chunk(t0_ns: int, rate_hz: float, x) -> bytes:
    m = SampleChunkMsg(t0_ns=t0_ns, rate_hz=rate_hz, unit="V")
    m.samples_f64.extend(list(x))
    return m.SerializeToString()


def write_messages(path: Path, messages: list[tuple[str, int, bytes]], *, rig_text: str | None = None,
                   encodings: dict | None = None) -> None:
    """A recording of the given (topic, log time, payload) messages, as they are; ``encodings``
    names a topic's message encoding when it is not protobuf (its schema stays SampleChunk)."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4, chunk_size=5000)
        w.start()
        sid = w.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET)
        ids: dict[str, int] = {}
        if rig_text is not None:
            w.add_attachment(0, 0, "rig.toml", "application/toml", rig_text.encode())
        for seq, (topic, t, data) in enumerate(messages):
            if topic not in ids:
                ids[topic] = w.register_channel(topic, (encodings or {}).get(topic, "protobuf"), sid)
            w.add_message(ids[topic], t, data, t, seq)
        w.finish()
