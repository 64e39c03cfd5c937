"""Fuzz: the MCAP source on mutated recordings ends with data and diagnostics, or RecordingError.

A fixed number of bit flips, garbage runs, truncations and chunk duplications of two small
recordings (a fixed seed, so every run checks the same files). Nothing else may escape, and
every sample delivered lies on its channel's grid in increasing, non-overlapping order. A longer
campaign with a time budget: ``python -m benchmarks.fuzz --seconds 600``.
"""

import struct

import numpy as np

from benchmarks.fuzz import campaign, seed_recordings
from pipeline.mcap_source import McapSource
from pipeline.testing import records

MUTATIONS = 4000   # the 3537th met the index escape of issue 19 before it was fixed


def test_fuzz_mutated_recordings(tmp_path):
    runs, seen = campaign(tmp_path, np.random.default_rng(2024), count=MUTATIONS)
    print(f"{runs} mutated recordings: {seen}")
    assert runs == MUTATIONS
    assert {"corrupt", "truncated", "gap"} <= set(seen)


def test_an_index_pointing_past_any_file_system_is_a_diagnostic(tmp_path):
    """The escape CI met: a chunk index whose offset (2·10¹⁴) no file system can seek to."""
    data = bytearray(seed_recordings(tmp_path)[0])
    index = [p for p, op, n in records(bytes(data)) if op == 0x08]   # chunk index records
    struct.pack_into("<Q", data, index[0] + 9 + 16, 214261355555796)  # its chunk_start_offset
    p = tmp_path / "far.mcap"
    p.write_bytes(bytes(data))
    src = McapSource(p, chunk_ms=50)
    list(src)
    assert "corrupt" in {d.kind for d in src.diagnostics}
