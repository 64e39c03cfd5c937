"""Decompression bombs cannot blow up memory, and honest chunks of any ratio are read (issue 19,
item 2). Memory is bounded by what the data really hold (streaming decompression, capped at the
chunk header's size), not by a compression ratio.

The peak memory of ``replay`` and ``info`` is measured on the child process
(``getrusage(RUSAGE_CHILDREN)``) and must stay within 2 × the recording's largest honest chunk
+ 300 MB.
"""

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from _damage import chunks, with_bomb
from pipeline.mcap_source import McapSource
from pipeline.proto import FILE_DESCRIPTOR_SET, SAMPLE_CHUNK, SampleChunkMsg

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "recordings" / "torque_demo.mcap"
BOMB_BYTES = 768 << 20        # what each bomb's frame declares and really holds
MEMORY_SLACK = 300e6          # the allowance on top of 2 x the largest honest chunk


def largest_chunk(data: bytes) -> int:
    """The largest uncompressed size a chunk header of ``data`` declares."""
    return max(struct.unpack_from("<Q", data, a + 9 + 16)[0] for a, _ in chunks(data))


#: runs a command as its child and prints the child's peak RSS (kB) last on stderr: a small
#: process in between, because Linux counts in a child's peak the memory of the process it was
#: forked from (the test runner's, hundreds of MB)
MEASURE = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
           "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr); "
           "sys.exit(r.returncode)")


def peak_rss(argv, cwd) -> tuple[int, str, int]:
    """Exit status, stderr and the peak resident memory (bytes) of ``rotorscope ARGV``."""
    r = subprocess.run([sys.executable, "-c", MEASURE, sys.executable, "-m", "pipeline", *map(str, argv)],
                       cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=600)
    *err, peak = r.stderr.rstrip("\n").split("\n")
    return r.returncode, "\n".join(err), int(peak) * 1024


@pytest.fixture(scope="module", params=["zstd", "lz4"])
def bombed(request, tmp_path_factory):
    data = DEMO.read_bytes()
    d = tmp_path_factory.mktemp("bomb")
    # numba's cache warm first: compiling the kernels takes more memory than any replay (374 MB
    # against 183 on a cold cache), and the bound is about the replay's
    subprocess.run([sys.executable, "-m", "pipeline", "replay", DEMO, "--out", d / "warm.mcap", "--quiet",
                    "--end", "0.5"], cwd=d, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    path = d / f"{request.param}_bomb.mcap"
    path.write_bytes(with_bomb(data, request.param, BOMB_BYTES))
    print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB on disk, a frame of {BOMB_BYTES >> 20} MiB")
    return path, largest_chunk(data)


@pytest.mark.parametrize("command", ["replay", "info"])
def test_a_bomb_is_a_damaged_chunk_and_memory_stays_bounded(bombed, command, tmp_path):
    path, honest = bombed
    argv = ["replay", path, "--out", tmp_path / "r.mcap", "--quiet"] if command == "replay" else ["info", path]
    code, err, peak = peak_rss(argv, tmp_path)
    bound = 2 * honest + MEMORY_SLACK
    print(f"{command} {path.name}: peak RSS {peak / 1e6:.0f} MB (bound {bound / 1e6:.0f} MB)")
    assert code == 0 and "Traceback" not in err, err
    if command == "replay":
        assert "corrupt" in err and "more than" in err, err
    assert peak <= bound


def standstill(path: Path, chunk_bytes: int) -> int:
    """A shaft at standstill: a constant tachometer in one chunk of about ``chunk_bytes``, written
    by the official mcap writer (it compresses it about 1900-fold); the samples written."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=4 * chunk_bytes)
        w.start()
        cid = w.register_channel("/tach1/raw", "protobuf",
                                 w.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET))
        n, t = 0, 0
        while n * 8 < chunk_bytes:
            m = SampleChunkMsg(t0_ns=t, rate_hz=100_000.0, unit="V")
            m.samples_f64.extend(np.zeros(10_000).tolist())
            w.add_message(cid, t, m.SerializeToString(), t)
            n, t = n + 10_000, t + 100_000_000
        w.finish()
    return n


def test_an_honest_chunk_that_compresses_over_1000_fold_is_read(tmp_path):
    path = tmp_path / "standstill.mcap"
    n = standstill(path, 2 << 20)
    data = path.read_bytes()
    (a, b), = chunks(data)
    assert largest_chunk(data) >= 2 << 20 and (b - a) < (2 << 20) // 1000
    src = McapSource(path)
    got = sum(len(c) for c in src)
    assert src.diagnostics == [] and got == n
