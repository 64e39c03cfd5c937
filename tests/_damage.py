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
