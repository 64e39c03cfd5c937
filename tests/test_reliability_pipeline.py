"""A chain input that stops early: the other input is not held in memory for the rest of the file."""

import numpy as np

from pipeline import Chunk
from pipeline.graph import Aligner


def test_aligner_drops_samples_whose_partner_stopped():
    al = Aligner(("/a", "/b"), max_lag_s=1.0)
    rate, n = 1000.0, 100
    out = []
    for k in range(0, 60_000, n):        # /b stops at 5 s, /a goes on for 60 s
        out += al.push(Chunk("/a", k, rate, np.arange(k, k + n, dtype=float)))
        if k < 5000:
            out += al.push(Chunk("/b", k, rate, np.arange(k, k + n, dtype=float)))
        held = sum(len(c) for c in al.pending["/a"])
        assert held <= 1000 + n
    assert sum(len(a) for a, b in out) == 5000
    # /b comes back after a long gap: pairing resumes there
    out = al.push(Chunk("/b", 59_500, rate, np.arange(59_500, 59_600, dtype=float)))
    assert [(a.start, len(a)) for a, b in out] == [(59_500, 100)]


def test_aligner_keeps_partners_within_the_lag():
    al = Aligner(("/a", "/b"), max_lag_s=1.0)
    rate = 1000.0
    for k in range(0, 900, 100):
        assert al.push(Chunk("/a", k, rate, np.ones(100))) == []
    out = al.push(Chunk("/b", 0, rate, np.ones(900)))
    assert sum(len(a) for a, b in out) == 900
