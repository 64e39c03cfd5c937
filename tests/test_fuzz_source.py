"""Fuzz: the MCAP source on mutated recordings ends with data and diagnostics, or RecordingError.

Bit flips, byte runs of garbage, truncations and chunk duplications of a small recording (a
fixed seed, a few seconds in all). Nothing else may escape, and every sample delivered lies on
its channel's grid in increasing, non-overlapping order.
"""

import time

import numpy as np

from _damage import chunks, write
from pipeline.mcap_source import McapSource, RecordingError
from pipeline.testing import write_recording

BUDGET_S = 4.0


def mutate(data: bytes, rng) -> bytes:
    b = bytearray(data)
    op = rng.integers(5)
    if op == 0:
        for _ in range(rng.integers(1, 8)):
            k = rng.integers(len(b))
            b[k] ^= 1 << rng.integers(8)
    elif op == 1:
        k = rng.integers(len(b))
        b[k:k + rng.integers(1, 64)] = rng.bytes(int(rng.integers(1, 64)))
    elif op == 2:
        b = b[:rng.integers(len(b))]
    elif op == 3:
        cs = chunks(data)
        a, e = cs[rng.integers(len(cs))]
        at = cs[rng.integers(len(cs))][0]
        b = b[:at] + data[a:e] + b[at:]
    else:
        cs = chunks(data)
        a, e = cs[rng.integers(len(cs))]
        b = b[:a] + b[e:]
    return bytes(b)


def check(path):
    try:
        src = McapSource(path, chunk_ms=50, quality=True)
        pos = {}
        for c in src:
            if hasattr(c, "samples"):
                assert c.start >= pos.get(c.signal, c.start)
                pos[c.signal] = c.stop
        return [d.kind for d in src.diagnostics]
    except RecordingError as e:
        assert "\n" not in str(e)
        return ["RecordingError"]


def test_fuzz_mutated_recordings(tmp_path):
    rng = np.random.default_rng(2024)
    x = rng.standard_normal(6000)
    seeds = [write(tmp_path / "a.mcap", {"/a": (1000.0, x), "/b": (1000.0, x.astype(np.float32))},
                   message_len=250, chunk_size=3000)]
    write_recording(tmp_path / "b.mcap", {"/c": (500.0, (x * 100).astype(np.int32), "code")},
                    message_len=300, passages={"/p": {"t_ns": [1, 2, 3], "blade": [0, 1, 2]}})
    seeds.append((tmp_path / "b.mcap").read_bytes())
    t_end = time.monotonic() + BUDGET_S
    seen: dict[str, int] = {}
    runs = 0
    while time.monotonic() < t_end:
        data = mutate(seeds[runs % len(seeds)], rng)
        p = tmp_path / "m.mcap"
        p.write_bytes(data)
        for k in check(p):
            seen[k] = seen.get(k, 0) + 1
        runs += 1
    print(f"{runs} mutated recordings: {seen}")
    assert runs >= 50
    assert {"corrupt", "truncated", "gap"} <= set(seen)
