"""Sample-quality checks: NaN/Inf runs, flat and clipped sensors become NaN, reported once each."""

import numpy as np
import pytest

from _damage import write
from pipeline.mcap_source import McapSource

RATE = 10_000.0


def damaged_signal():
    rng = np.random.default_rng(7)
    n = np.arange(30_000)
    amp = np.where((n >= 20_000) & (n < 25_000), 1.2, 0.5)   # loud for 0.5 s: saturates at +-0.8
    x = amp * np.sin(2 * np.pi * 500 * n / RATE) + 0.01 * rng.standard_normal(30_000)
    x = np.clip(x, -0.8, 0.8)
    bad = np.zeros(len(x), bool)
    x[2000:2030] = np.nan
    x[2100:2105] = np.inf
    bad[2000:2030] = bad[2100:2105] = True
    x[9000:9600] = 0.125                      # stuck for 60 ms (flat: >= 5 ms)
    bad[9000:9600] = True
    x[9700:9720] = 0.3                        # 2 ms of identical values: not flat
    clip = np.s_[20_000:25_000]
    seg = x[clip]
    # only runs of >= 3 samples at the extreme are called clipped
    runs = np.zeros(len(seg), bool)
    for sign in (1, -1):
        at = seg == sign * 0.8
        edges = np.flatnonzero(np.diff(np.r_[0, at.view(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a >= 3:
                runs[a:b] = True
    bad[clip] |= runs
    return x, bad


@pytest.mark.parametrize("chunk_ms", [None, 1.3, 100])
def test_bad_samples_become_nan_whatever_the_chunking(tmp_path, chunk_ms):
    x, bad = damaged_signal()
    write(tmp_path / "q.mcap", {"/t": (RATE, x), "/opr": (RATE, np.where(np.arange(len(x)) % 100 < 5, 5.0, 0.0))},
          message_len=777)
    src = McapSource(tmp_path / "q.mcap", chunk_ms=chunk_ms, quality=["/t"])
    got = {}
    for c in src:
        if chunk_ms:
            n = max(1, round(c.rate_hz * chunk_ms / 1000))
            assert c.start // n == (c.stop - 1) // n       # held-back runs keep the grid
        got.setdefault(c.signal, []).append(c)
    assert all(a.stop == b.start for a, b in zip(got["/t"], got["/t"][1:]))
    y = np.concatenate([c.samples for c in got["/t"]])
    assert y.dtype == np.float64 and len(y) == len(x)
    assert np.array_equal(np.isnan(y), bad)
    assert np.array_equal(y[~bad], x[~bad])
    assert not np.isnan(np.concatenate([c.samples for c in got["/opr"]])).any()  # not checked
    k = [(d.kind, d.topic, round(d.time_s(src.origin_ns), 4), d.samples) for d in src.diagnostics]
    assert k[0] == ("nonfinite", "/t", 0.2, 35)
    assert k[1] == ("flat", "/t", 0.9, 600)
    assert k[2][:3] == ("clipped", "/t", pytest.approx(2.0, abs=0.002)) and k[2][3] == int(bad[20_000:25_000].sum())
    assert len(k) == 3                      # one line per stretch, not per clipped peak


def test_integer_codes_clip_only_at_full_scale(tmp_path):
    rng = np.random.default_rng(1)
    code = (30_000 + 3 * rng.standard_normal(20_000)).round().astype(np.int32)  # repeats naturally
    code[5000:5010] = 65535
    write(tmp_path / "c.mcap", {"/ecs1/code": (RATE, code)}, message_len=1000)
    src = McapSource(tmp_path / "c.mcap", quality=True)
    y = np.concatenate([c.samples for c in src])
    assert y.dtype == np.float64
    assert np.flatnonzero(np.isnan(y)).tolist() == list(range(5000, 5010))
    assert [(d.kind, d.samples) for d in src.diagnostics] == [("clipped", 10)]


def test_a_flat_stretch_at_a_power_of_two_code_below_the_baseline_is_not_clipping(tmp_path):
    rng = np.random.default_rng(2)
    code = (30_000 + 3 * rng.standard_normal(20_000)).round().astype(np.int32)
    code[5000:5004] = 8191  # 2^13 - 1 inside a 16-bit probe's range: a deep dip, not saturation
    write(tmp_path / "c.mcap", {"/ecs1/code": (RATE, code)}, message_len=1000)
    src = McapSource(tmp_path / "c.mcap", quality=True)
    y = np.concatenate([c.samples for c in src])
    assert not np.isnan(y).any() and src.diagnostics == []


def test_without_quality_samples_pass_untouched(tmp_path):
    x, _ = damaged_signal()
    write(tmp_path / "q.mcap", {"/t": (RATE, x)})
    src = McapSource(tmp_path / "q.mcap")
    y = np.concatenate([c.samples for c in src])
    assert np.array_equal(y, x, equal_nan=True) and src.diagnostics == []


from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(st.integers(1, 5000), st.sampled_from([None, 0.7, 13, 250]))
def test_marking_does_not_depend_on_message_or_chunk_length(tmp_path, message_len, chunk_ms):
    x, bad = damaged_signal()
    write(tmp_path / "h.mcap", {"/t": (RATE, x)}, message_len=message_len, chunk_size=1 << 16)
    src = McapSource(tmp_path / "h.mcap", chunk_ms=chunk_ms, quality=True)
    y = np.concatenate([c.samples for c in src])
    assert np.array_equal(np.isnan(y), bad)
    assert [(d.kind, d.t_ns, d.samples) for d in src.diagnostics] == REFERENCE


def _reference():
    import tempfile
    from pathlib import Path
    x, _ = damaged_signal()
    with tempfile.TemporaryDirectory() as d:
        write(Path(d) / "r.mcap", {"/t": (RATE, x)}, message_len=len(x))
        src = McapSource(Path(d) / "r.mcap", quality=True)
        list(src)
    return [(d.kind, d.t_ns, d.samples) for d in src.diagnostics]


REFERENCE = _reference()


# -- the fused kernel against a plain run-by-run reference -------------------------------------

def _plain_pass(buf, flags, final, flat_len, clip_run, integer, st):
    """One pass of the checks as first written, run by run in plain Python (``buf`` converted,
    non-finite samples already NaN and flagged): the number of samples released."""
    from pipeline.quality import CLIPPED, FLAT, _FULL_HIGH, _FULL_LOW
    n, i = len(buf), 0
    highest, lowest = st["highest"], st["lowest"]
    while i < n:
        v, j = buf[i], i + 1
        while j < n and buf[j] == v:
            j += 1
        if v != v:
            i = j
            continue
        total = j - i + (st["run_length"] if i == 0 and v == st["run_value"] else 0)
        if j == n and not final:
            if total < flat_len:
                st.update(run_value=np.nan, run_length=0, highest=highest, lowest=lowest)
                return i
            st.update(run_value=v, run_length=total)
        highest, lowest = max(highest, v), min(lowest, v)
        if total >= flat_len:
            flags[i:j] = FLAT
        elif total >= clip_run and (v in (_FULL_HIGH if v == highest else ()) or v in (_FULL_LOW if v == lowest else ())
                                    if integer else v in (highest, lowest)):
            flags[i:j] = CLIPPED
        i = j
    st.update(highest=highest, lowest=lowest)
    return n


def _plain_checks(messages, dtype, flat_len, clip_run):
    """Every message's samples through :func:`_plain_pass`, held-back runs carried over; the
    released samples with NaN for the untrusted ones, and their flags."""
    from pipeline.quality import FLAT, NONFINITE
    integer = np.dtype(dtype).kind == "i"
    st = dict(run_value=np.nan, run_length=0, highest=-np.inf, lowest=np.inf)
    held = np.empty(0, np.float64 if integer else dtype)
    held_flags = np.empty(0, np.int8)
    out, out_flags = [], []
    for m in [*messages, None]:
        new = np.empty(0, held.dtype) if m is None else m.astype(held.dtype)
        f = np.zeros(len(new), np.int8)
        f[~np.isfinite(new)] = NONFINITE
        new[~np.isfinite(new)] = np.nan
        buf, flags = np.concatenate([held, new]), np.concatenate([held_flags, f])
        n = _plain_pass(buf, flags, m is None, flat_len, clip_run, integer, st)
        buf[:n][flags[:n] >= FLAT] = np.nan
        out.append(buf[:n]), out_flags.append(flags[:n])
        held, held_flags = buf[n:], np.zeros(len(buf) - n, np.int8)
    return np.concatenate(out), np.concatenate(out_flags)


@pytest.mark.parametrize("dtype", [np.int32, np.float32, np.float64])
@pytest.mark.parametrize("seed", range(6))
def test_the_fused_kernel_marks_as_the_plain_checks(dtype, seed):
    """Conversion, NaN/Inf, flat and clipped runs in one pass over each message, as the plain
    run-by-run checks mark them: runs across message ends, held back and continued, at new
    extremes and full scale, NaN and Inf at message ends after a flat run."""
    from pipeline.quality import CLIPPED, FLAT, NONFINITE, QualityCheck, QualityConfig

    class Counts(dict):   # the samples reported, per kind of problem
        def add(self, kind, topic, t_ns, duration_ns, samples, text):
            self[kind] = self.get(kind, 0) + samples

        def flush(self, topic=None):
            pass
    rng = np.random.default_rng(seed)
    n = 6000
    x = np.round(100 + 2 * rng.standard_normal(n)).astype(np.float64)   # natural short repeats
    for _ in range(40):   # runs of every length, at the extremes, at full scale, flat
        a, k = rng.integers(0, n - 200), int(rng.choice([2, 3, 4, 7, 39, 40, 41, 120]))
        x[a:a + k] = rng.choice([x.max() + rng.integers(0, 3), x.min(), 65535, 0, 101])
    cuts = np.sort(rng.choice(np.arange(1, n), 60, replace=False))
    if dtype != np.int32:
        for c in cuts[::4]:    # non-finite samples, some at a message's last sample
            x[c - 1 - rng.integers(0, 2)] = rng.choice([np.nan, np.inf, -np.inf])
    messages = np.split(x.astype(dtype), cuts)
    flat_len, clip_run = 40, 3
    want, want_flags = _plain_checks(messages, dtype, flat_len, clip_run)
    reported = Counts()
    qc = QualityCheck("/t", 8000.0, np.dtype(dtype), 0, reported,
                      QualityConfig(flat_s=0.0, flat_min_samples=flat_len, clip_run=clip_run))
    got, start = [], 0
    for m in messages:
        got.append(qc.push(start, m)[1].copy())
        start += len(m)
    got.append(qc.flush()[1])
    got = np.concatenate(got)
    assert got.dtype == want.dtype and len(got) == n
    assert np.array_equal(got, want, equal_nan=True)
    kinds = {"nonfinite": NONFINITE, "flat": FLAT, "clipped": CLIPPED}
    assert reported == {k: int(np.sum(want_flags == c)) for k, c in kinds.items() if np.any(want_flags == c)}
    assert {"flat", "clipped"} <= reported.keys() and ("nonfinite" in reported) == (dtype != np.int32)
