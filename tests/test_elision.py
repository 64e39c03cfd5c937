"""Lossless elision of the samples a drawn line does not need (pipeline.elision.elide): the
same sent samples whatever the cuts and flushes, every original sample given back exactly by
the kept ones (linear interpolation for lines, step-after for steps), and the cases that must
be kept kept."""

from fractions import Fraction

import numpy as np
import pytest

from pipeline import Chunk, EventChunk
from pipeline.decimation import Series
from pipeline.elision import ELIDE_LINE, ELIDE_NONE, ELIDE_STEPS


def signal(rng, n=20_000):
    """Flat runs, exact ramps (dyadic steps), noise, NaNs, signed zeros and infinities, mixed."""
    parts = []
    while sum(map(len, parts)) < n:
        kind, m = rng.integers(0, 6), int(rng.integers(1, 60))
        if kind == 0:
            parts.append(np.full(m, float(rng.integers(-3, 4))))
        elif kind == 1:
            parts.append(rng.integers(-100, 100) * 0.5 + np.arange(m) * 2.0 ** -int(rng.integers(0, 8)))
        elif kind == 2:
            parts.append(rng.standard_normal(m))
        elif kind == 3:
            parts.append(rng.choice([np.nan, 0.0, -0.0, np.inf, 1.0], m))
        elif kind == 4:   # a ramp whose computed steps agree but are not exact: not collinear
            parts.append(np.array([1e-20, 1.0, 2.0, 3.0, 3.0 + 1e-16, 3.0]))
        else:
            parts.append(np.round(rng.standard_normal(m), 1))   # repeats now and then
    return np.concatenate(parts)[:n]


def send(x, starts, shape, cuts=(), flushes=(), bucket=0, now=False):
    """What a Series sends of runs of ``x`` at grid indices ``starts`` (one per sample), cut
    at ``cuts`` and taken at the cuts in ``flushes`` (``now``: as for a live viewer)."""
    s = Series("/s", 1000.0, bucket, shape)
    out = []
    edges = [0, *cuts, len(x)]
    for k, (a, b) in enumerate(zip(edges, edges[1:])):
        # abutting grid indices go in one run, a jump in the indices starts another
        jumps = [a, *(a + np.flatnonzero(np.diff(starts[a:b]) != 1) + 1).tolist(), b]
        for c, d in zip(jumps, jumps[1:]):
            if d > c:
                s.add_run(int(starts[c]), x[c:d])
        if k in flushes:
            out.append(s.take(False, now))
            if now and b > a:   # a live viewer sees the line up to the latest sample
                assert out[-1][0][-1] == starts[b - 1]
    out.append(s.take(True))
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def bits(v):
    return np.asarray(v, np.float64).view(np.int64)


def grid(rng, n):
    """Grid indices with a few jumps (gaps in the series)."""
    return np.cumsum(np.where(rng.random(n) < 0.002, rng.integers(2, 50, n), 1)) - 1


@pytest.mark.parametrize("shape", [ELIDE_LINE, ELIDE_STEPS])
def test_any_cuts_and_flushes_send_the_same_samples(shape):
    rng = np.random.default_rng(17)
    x = signal(rng)
    idx = grid(rng, len(x))
    for bucket in (0, 7):
        whole = send(x, idx, shape, bucket=bucket)
        assert len(whole[0]) < (0.9 if not bucket else 1) * len(send(x, idx, ELIDE_NONE, bucket=bucket)[0])
        for _ in range(4):
            cuts = sorted(set(rng.integers(1, len(x), 60).tolist()))
            got = send(x, idx, shape, cuts, set(rng.integers(0, len(cuts) + 1, 20).tolist()), bucket)
            assert np.array_equal(got[0], whole[0]) and np.array_equal(bits(got[1]), bits(whole[1]))
        for k in (1, 2, 3):   # one-sample chunks, each flushed: the held sample crosses every take
            got = send(x[:300], idx[:300], shape, list(range(1, 300)), set(range(0, 300, k)), bucket)
            want = send(x[:300], idx[:300], shape, bucket=bucket)
            assert np.array_equal(got[0], want[0]) and np.array_equal(bits(got[1]), bits(want[1]))


def reconstruct_line(kept_i, kept_v, idx):
    """Each of ``idx`` from the kept samples by linear interpolation, exactly (rationals),
    rounded once; a kept index gives its own value, a flat segment its ends' value."""
    out = np.empty(len(idx))
    pos = np.searchsorted(kept_i, idx)
    for j, (i, p) in enumerate(zip(idx, pos)):
        if p < len(kept_i) and kept_i[p] == i:
            out[j] = kept_v[p]
            continue
        (i0, v0), (i1, v1) = (kept_i[p - 1], kept_v[p - 1]), (kept_i[p], kept_v[p])
        if bits(v0) == bits(v1):   # a flat line is its value (-0.0 too, which rationals lose)
            out[j] = v0
            continue
        f0, f1 = Fraction(v0), Fraction(v1)
        out[j] = float(f0 + (f1 - f0) * Fraction(int(i - i0), int(i1 - i0)))
    return out


def test_kept_line_samples_give_back_every_sample_exactly():
    rng = np.random.default_rng(5)
    x = signal(rng, 8000)
    idx = grid(rng, len(x))
    ki, kv = send(x, idx, ELIDE_LINE, sorted(rng.integers(1, len(x), 30).tolist()), {3, 9})
    assert len(ki) < 0.9 * len(x)
    assert np.isin(ki, idx).all() and np.all(np.diff(ki) > 0)
    assert np.array_equal(bits(reconstruct_line(ki, kv, idx)), bits(x))     # NaN where NaN too
    nan = np.flatnonzero(np.isnan(x))
    around = np.unique(np.clip(np.r_[nan - 1, nan, nan + 1], 0, len(x) - 1))
    assert np.isin(idx[around], ki).all()                    # every NaN and its neighbours kept
    assert ki[0] == idx[0] and ki[-1] == idx[-1]


def test_kept_step_samples_give_back_every_sample_step_after():
    rng = np.random.default_rng(6)
    x = signal(rng, 8000)
    idx = grid(rng, len(x))
    ki, kv = send(x, idx, ELIDE_STEPS, sorted(rng.integers(1, len(x), 30).tolist()), {2, 11})
    assert len(ki) < 0.8 * len(x)
    held = kv[np.searchsorted(ki, idx, side="right") - 1]    # the value a step-after line shows
    assert np.array_equal(bits(held), bits(x))
    assert ki[-1] == idx[-1]


@pytest.mark.parametrize("shape", [ELIDE_LINE, ELIDE_STEPS])
def test_live_flushes_send_the_latest_sample_and_still_give_back_every_sample(shape):
    rng = np.random.default_rng(8)
    x = signal(rng, 6000)
    idx = grid(rng, len(x))
    cuts = sorted(set(rng.integers(1, len(x), 80).tolist()))
    ki, kv = send(x, idx, shape, cuts, set(range(0, len(cuts) + 1, 2)), now=True)
    assert np.all(np.diff(ki) > 0) and len(ki) < len(send(x, idx, ELIDE_NONE)[0])
    if shape == ELIDE_LINE:
        assert np.array_equal(bits(reconstruct_line(ki, kv, idx)), bits(x))
    else:
        assert np.array_equal(bits(kv[np.searchsorted(ki, idx, side="right") - 1]), bits(x))
    flat = np.full(1000, 3.0)   # a flat line drawn up to each live flush, then to its end
    ki, _ = send(flat, np.arange(1000), shape, [250, 500, 750], {0, 1, 2}, now=True)
    assert ki.tolist() == [0, 249, 499, 749, 999]


@pytest.mark.parametrize("x, kept", [
    ([0.0, 1.0, 2.0, 4.0, 6.0], [0, 2, 4]),                 # a slope change is kept
    ([5.0, 5.0, 5.0, 5.0], [0, 3]),                         # a flat run: its first and last
    ([1.0, 1.0, np.nan, 1.0, 1.0], [0, 1, 2, 3, 4]),        # a NaN and its neighbours
    ([1e-20, 1.0, 2.0], [0, 1, 2]),                         # steps agree only after rounding
    ([0.0, -0.0, 0.0], [0, 1, 2]),                          # -0.0 is not 0.0 bit for bit
    ([-1.0, -0.0, 1.0], [0, 1, 2]),                         # ... nor on a slope
    ([np.inf, np.inf, np.inf], [0, 1, 2]),                  # not finite: kept
    ([3.0, 3.0, 3.0, 3.0, 3.5], [0, 3, 4]),                 # the series' last sample
])
def test_what_a_line_must_keep(x, kept):
    ki, _ = send(np.array(x), np.arange(len(x)), ELIDE_LINE)
    assert ki.tolist() == kept


def test_unequal_index_steps_break_a_ramp_not_a_flat_run():
    ramp, flat = np.array([0.0, 1.0, 2.0, 3.0]), np.array([2.0, 2.0, 2.0, 2.0])
    idx = np.array([0, 1, 2, 10])
    assert send(ramp, idx, ELIDE_LINE)[0].tolist() == [0, 2, 10]    # 2 -> 10 is not the slope
    assert send(flat, idx, ELIDE_LINE)[0].tolist() == [0, 10]       # a flat line is flat anyway


def test_steps_keep_each_change_and_the_end():
    x = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0])
    assert send(x, np.arange(7), ELIDE_STEPS)[0].tolist() == [0, 2, 5, 6]
    assert send(x, np.arange(7), ELIDE_LINE)[0].tolist() == [0, 1, 2, 4, 5, 6]
    assert send(x, np.arange(7), ELIDE_NONE)[0].tolist() == list(range(7))


def test_a_flat_decimated_signal_collapses_to_its_ends():
    x = np.full(100_000, 7.0)
    idx, val = send(x, np.arange(len(x)), ELIDE_LINE, list(range(1000, 100_000, 1000)),
                    set(range(0, 100, 7)), bucket=40)
    assert idx.tolist() == [0, 99_960] and val.tolist() == [7.0, 7.0]   # the last bucket's first


def _sink(path, **kw):
    from pipeline.rerun_sink import RerunSink
    from pipeline.rerun_viewer import RerunTargets, open_recording
    rec, _ = open_recording(RerunTargets(save=path))
    return RerunSink(rec, **kw)


@pytest.mark.parametrize("budget", [5000.0, 0.0])
def test_the_sink_elides_lines_and_steps_not_points_nor_at_budget_zero(tmp_path, budget):
    pytest.importorskip("rerun")
    from rerun_helpers import rrd_column, rrd_rows
    n = 3000
    level = np.r_[np.full(1000, 2.0), np.arange(1000) * 0.25, np.full(1000, 1.0)]
    lock = (np.arange(n) >= 1500).astype(np.float64)
    t = np.arange(n, dtype=np.int64) * 1_000_000
    rrd = tmp_path / "e.rrd"
    sink = _sink(rrd, budget=budget, batch_s=0.7)
    for a in range(0, n, 250):
        sink.write(Chunk("/torque/level", a, 1000.0, level[a:a + 250]))
        sink.write(Chunk("/torque/lock", a, 1000.0, lock[a:a + 250]))
        sink.write(EventChunk("/clearance/p1/blade_extremes", {
            "index": t[a:a + 250], "code_blade": np.full(250, 4.0)}, 1e9, int(t[a + 249]) + 1))
    sink.close()
    rows = rrd_rows(rrd)
    assert rows["/clearance/p1/blade_extremes/code_blade"] == n    # points: each is drawn
    if not budget:
        assert rows["/torque/level"] == rows["/torque/lock"] == n  # every sample, as asked
        return
    ns, v = rrd_column(rrd, "/torque/level")
    assert (ns // 1_000_000).tolist() == [0, 999, 1000, 1999, 2000, 2999]
    assert np.array_equal(np.interp(np.arange(n), ns // 1_000_000, v), level)
    ns, v = rrd_column(rrd, "/torque/lock")
    assert (ns // 1_000_000).tolist() == [0, 1500, 2999] and v.tolist() == [0.0, 1.0, 1.0]
