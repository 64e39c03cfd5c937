"""Fuzz campaign of the MCAP source: mutated recordings end in data and diagnostics, or one
``RecordingError`` line; nothing else may escape.

``python -m benchmarks.fuzz [--seconds S | --count N] [--seed K]`` mutates two small
recordings (bit flips, garbage runs, truncations, duplicated and dropped chunks) and reads each
result through :class:`~pipeline.mcap_source.McapSource` with the sample checks on. The suite
runs a fixed number of mutations (``tests/test_fuzz_source.py``); a campaign here runs for a
time budget and prints the diagnostics it met and the first mutation that escaped, if any.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType

from pipeline.mcap_source import McapSource, RecordingError
from pipeline.testing import chunk_ranges, write_recording


def seed_recordings(folder: Path) -> list[bytes]:
    """Two small recordings to mutate: float64 + float32 in LZ4 chunks; int32 codes and passages."""
    x = np.random.default_rng(2024).standard_normal(6000)
    a, b = folder / "a.mcap", folder / "b.mcap"
    write_recording(a, {"/a": (1000.0, x, "V"), "/b": (1000.0, x.astype(np.float32), "V")},
                    message_len=250, chunk_size=3000, compression=CompressionType.LZ4)
    write_recording(b, {"/c": (500.0, (x * 100).astype(np.int32), "code")}, message_len=300,
                    passages={"/p": {"t_ns": [1, 2, 3], "blade": [0, 1, 2]}})
    return [a.read_bytes(), b.read_bytes()]


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One random damage of ``data``: bit flips, a garbage run, a cut, a chunk copied or dropped."""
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
        cs = chunk_ranges(data)
        a, e = cs[rng.integers(len(cs))]
        at = cs[rng.integers(len(cs))][0]
        b = b[:at] + data[a:e] + b[at:]
    else:
        cs = chunk_ranges(data)
        a, e = cs[rng.integers(len(cs))]
        b = b[:a] + b[e:]
    return bytes(b)


def check(path: Path) -> list[str]:
    """Read ``path`` whole; the diagnostics' kinds (or ``RecordingError``). Asserts that every
    sample chunk follows the last one of its channel and that an error is one line."""
    try:
        src = McapSource(path, chunk_ms=50, quality=True)
        pos: dict[str, int] = {}
        for c in src:
            if hasattr(c, "samples"):
                assert c.start >= pos.get(c.signal, c.start), f"{c.signal} goes back in time"
                pos[c.signal] = c.stop
        return [d.kind for d in src.diagnostics]
    except RecordingError as e:
        assert "\n" not in str(e), "a RecordingError of several lines"
        return ["RecordingError"]


def campaign(folder: Path, rng: np.random.Generator, *, count: int | None = None,
             seconds: float | None = None) -> tuple[int, dict[str, int]]:
    """Mutate and check ``count`` recordings, or as many as fit in ``seconds``.

    Returns (mutations run, how often each diagnostic kind was met); an escape propagates.
    """
    seeds = seed_recordings(folder)
    t_end = None if seconds is None else time.monotonic() + seconds
    seen: dict[str, int] = {}
    runs = 0
    while (count is None or runs < count) and (t_end is None or time.monotonic() < t_end):
        p = folder / "m.mcap"
        p.write_bytes(mutate(seeds[runs % len(seeds)], rng))
        for k in check(p):
            seen[k] = seen.get(k, 0) + 1
        runs += 1
    return runs, seen


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="time budget (default 60 s)")
    ap.add_argument("--count", type=int, help="a fixed number of mutations instead of a budget")
    ap.add_argument("--seed", type=int, default=1, help="random seed of the mutations")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        try:
            runs, seen = campaign(Path(d), np.random.default_rng(a.seed), count=a.count,
                                  seconds=None if a.count else a.seconds)
        except Exception:
            traceback.print_exc()
            shutil.copyfile(Path(d) / "m.mcap", "fuzz_escape.mcap")
            print("an escape: the mutated recording is kept as fuzz_escape.mcap")
            return 1
    print(f"{runs} mutated recordings, none escaped; diagnostics met: {dict(sorted(seen.items()))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
