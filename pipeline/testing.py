"""Test helpers shared by the suites: chunk-invariance harness and a contract recording writer.

``write_recording`` writes a recording the way other bench software would, with the protobuf
runtime (not our fast codec), so the tests of the source check the contract, not ourselves.
``stand_in_chains`` runs the framework over small stand-in stages instead of the real chains.
"""

from __future__ import annotations

import dataclasses
import functools
import struct
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from mcap.writer import CompressionType, Writer

from .chunk import Chunk, EventChunk
from .graph import Pipeline
from .mcap_records import CHUNK, FOOTER, MAGIC
from .proto import BLADE_PASSAGES, FILE_DESCRIPTOR_SET, SAMPLE_CHUNK, BladePassagesMsg, SampleChunkMsg
from .stage import Item, Stage

#: DESIGN.md's example ``[torque]`` table, for tests that need a rig
TORQUE_RIG = """[torque]
tach_gearbox = "/tach1/raw"
tach_turbine = "/tach2/raw"
teeth = 40
phase_offset_rad = 0.5
inertia_turbine = 1.8
inertia_propellers = [150.0, 140.0]
gear_ratios = [5.5, 5.5]
"""


def cut(chunk: Chunk, bounds: Sequence[int]) -> list[Chunk]:
    """Cut a chunk at the given offsets (relative, sorted, duplicates give empty chunks)."""
    edges = [0, *bounds, len(chunk)]
    return [chunk.slice(chunk.start + a, chunk.start + b) for a, b in zip(edges, edges[1:])]


def random_bounds(n: int, rng: np.random.Generator, pieces: int = 20) -> list[int]:
    """Random cut points in [0, n], with repeats (so some pieces are empty)."""
    return sorted(rng.integers(0, n + 1, size=pieces).tolist())


def stand_in_chains(build: Callable[[str, Any], list[Stage]]):
    """A stand-in for :func:`pipeline.chains.registered`: the registered chains, whose stages are
    ``build(chain name, rig section)`` instead of their own (monkeypatch
    ``pipeline.chains.registered`` with it; the rig tables and displays stay the chains')."""
    from . import chains
    specs = tuple(dataclasses.replace(s, build=functools.partial(build, s.name))
                  for s in chains.registered())
    return lambda: specs


def run_cut(make_stages: Callable[[], list[Stage]], inputs: dict[str, Chunk],
            bounds: dict[str, Sequence[int]]) -> dict[str, list[Item]]:
    """Run a fresh pipeline over the inputs cut at ``bounds``, interleaving inputs in time order."""
    pipe = Pipeline(make_stages())
    pieces = []
    for name, chunk in inputs.items():
        for k, c in enumerate(cut(chunk, bounds.get(name, []))):
            pieces.append((c.start / c.rate_hz, k, name, c))
    pieces.sort(key=lambda p: (p[0], p[1], p[2]))
    out: dict[str, list[Item]] = {}
    for *_, c in pieces:
        for item in pipe.push(c):
            out.setdefault(item.signal, []).append(item)
    for item in pipe.finish():
        out.setdefault(item.signal, []).append(item)
    return out


def joined(items: list[Item]) -> dict[str, np.ndarray]:
    """One array per column (sample signals: ``samples`` and ``start``)."""
    if isinstance(items[0], EventChunk):
        return {k: np.concatenate([i.fields[k] for i in items]) for k in items[0].fields}
    pos = items[0].start
    for i in items:
        assert i.start == pos, f"{i.signal}: chunk at {i.start} does not abut {pos}"
        pos = i.stop
    return {"samples": np.concatenate([i.samples for i in items]), "start": np.array([items[0].start])}


def assert_same_outputs(a: dict[str, list[Item]], b: dict[str, list[Item]]) -> None:
    """Bit-identical signals (``np.array_equal``, NaNs equal) on every output topic."""
    a = {k: v for k, v in a.items() if any(len(i) for i in v)}
    b = {k: v for k, v in b.items() if any(len(i) for i in v)}
    assert a.keys() == b.keys(), f"topics differ: {sorted(a.keys() ^ b.keys())}"
    for topic in a:
        ja = joined([i for i in a[topic] if len(i)])
        jb = joined([i for i in b[topic] if len(i)])
        assert ja.keys() == jb.keys(), topic
        for col in ja:
            assert ja[col].dtype == jb[col].dtype, f"{topic}.{col}: dtype differs"
            assert np.array_equal(ja[col], jb[col], equal_nan=ja[col].dtype.kind == "f"), \
                f"{topic}.{col} differs with chunking"


def assert_chunk_invariant(make_stages: Callable[[], list[Stage]], inputs: dict[str, Chunk],
                           seed: int = 0, trials: int = 3, single_samples: int = 2000) -> None:
    """Whole-stream output equals the output for random cuts, empty chunks and 1-sample chunks.

    The 1-sample run covers the first ``single_samples`` samples (kernels are per-sample, so the
    start of the stream is where chunk-boundary bugs show; the rest is covered by random cuts).
    """
    whole = run_cut(make_stages, inputs, {})
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        bounds = {n: random_bounds(len(c), rng) for n, c in inputs.items()}
        assert_same_outputs(whole, run_cut(make_stages, inputs, bounds))
    m = min(single_samples, min(len(c) for c in inputs.values()))
    heads = {n: c.slice(c.start, c.start + m) for n, c in inputs.items()}
    head_whole = run_cut(make_stages, heads, {})
    ones = {n: list(range(m + 1)) + [0, m // 2, m // 2] for n in heads}
    for n in ones:
        ones[n].sort()
    assert_same_outputs(head_whole, run_cut(make_stages, heads, ones))


def write_recording(path: str | Path, channels: dict[str, tuple[float, np.ndarray, str]], *,
                    rig_text: str | None = None, message_len: int = 1000, t0_ns: int = 0,
                    interleave: bool = True, passages: dict[str, dict[str, Iterable]] | None = None,
                    compression: CompressionType = CompressionType.ZSTD,
                    drop: dict[str, set[int]] | None = None, finish: bool = True,
                    chunk_size: int = 1024 * 768) -> None:
    """Write a contract recording with the protobuf runtime, as outside bench software would.

    ``channels``: topic -> (rate_hz, samples, unit); the samples' dtype picks the field
    (float64, float32 or int32). Messages of ``message_len`` samples, interleaved by time;
    ``drop`` names message numbers per topic to leave out (gaps).
    """
    f = open(path, "wb")
    w = Writer(f, compression=compression, chunk_size=chunk_size)
    w.start(profile="", library="contract-test-writer")
    sid = w.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET)
    msgs = []
    for topic, (rate, x, unit) in channels.items():
        cid = w.register_channel(topic, "protobuf", sid)
        field = {np.dtype(np.float64): "samples_f64", np.dtype(np.float32): "samples_f32",
                 np.dtype(np.int32): "samples_i32"}[x.dtype]
        for k in range(0, len(x), message_len):
            if k // message_len in (drop or {}).get(topic, ()):
                continue
            t = t0_ns + round(k * 1e9 / rate)
            m = SampleChunkMsg(t0_ns=t, rate_hz=rate, unit=unit)
            getattr(m, field).extend(x[k:k + message_len].tolist())
            msgs.append((t, cid, m.SerializeToString()))
    if passages:
        pid = w.register_schema(BLADE_PASSAGES, "protobuf", FILE_DESCRIPTOR_SET)
        for topic, cols in passages.items():
            cid = w.register_channel(topic, "protobuf", pid)
            m = BladePassagesMsg(**{k: list(v) for k, v in cols.items()})
            t = int(m.t_ns[0]) if len(m.t_ns) else t0_ns
            msgs.append((t, cid, m.SerializeToString()))
    if interleave:
        msgs.sort(key=lambda m: m[0])
    if rig_text is not None:
        w.add_attachment(0, 0, "rig.toml", "application/toml", rig_text.encode())
    for seq, (t, cid, data) in enumerate(msgs):
        w.add_message(cid, t, data, t, seq)
    if finish:
        w.finish()
    f.close()


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of an MCAP file's top-level records up to the footer."""
    pos, out = len(MAGIC), []
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        out.append((pos, op, n))
        pos += 9 + n
        if op == FOOTER:
            break
    return out


def chunk_ranges(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte ranges of an MCAP file's chunk records."""
    return [(p, p + 9 + n) for p, op, n in records(data) if op == CHUNK]
