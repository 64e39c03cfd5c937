"""The MCAP codec: our numpy fast path against the protobuf runtime, both directions."""

from __future__ import annotations

import numpy as np

from pipeline.codec import decode_samples, encode_samples
from pipeline.proto import SampleChunkMsg

from .timing import Row, best_time


def run(n: int = 1_000_000) -> list[Row]:
    rows = []
    for dtype, field in ((np.float32, "samples_f32"), (np.int32, "samples_i32"), (np.float64, "samples_f64")):
        x = (np.random.default_rng(0).standard_normal(n) * 1000).astype(dtype)
        data = encode_samples(123, 1e5, "V", x)
        name = f"codec {np.dtype(dtype).name}"
        vname = name + " (zero-copy view)"

        def runtime_encode():
            m = SampleChunkMsg(t0_ns=123, rate_hz=1e5, unit="V")
            getattr(m, field).extend(x)
            return m.SerializeToString()

        def runtime_decode():
            m = SampleChunkMsg()
            m.ParseFromString(data)
            return np.asarray(getattr(m, field), dtype=dtype)

        rows += [
            Row("encode", name, "rotorscope", n, best_time(lambda: encode_samples(123, 1e5, "V", x))),
            Row("encode", name, "protobuf", n, best_time(runtime_encode, repeat=2)),
            Row("decode", vname, "rotorscope", n, best_time(lambda: decode_samples(data))),
            Row("decode", vname, "protobuf", n, best_time(runtime_decode, repeat=2)),
        ]
    return rows
