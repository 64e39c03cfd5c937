"""The rerun sink's batching: every-sample series kept as runs, per-blade lines split once per
flush, and the batch bounds (several flushes give the rows a single one gives)."""

import numpy as np
import pytest

from pipeline import Chunk, EventChunk
from pipeline.decimation import Series
from rerun_helpers import rrd_column, rrd_rows

pytest.importorskip("rerun")


def test_every_sample_runs_keep_their_indices_and_values_exactly():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(1000).astype(np.float32)
    codes = rng.integers(-2**31, 2**31 - 1, 1000).astype(np.int32)
    for data in (x, codes):
        s = Series("/r", 1000.0, 0)
        for a, b in ((0, 10), (10, 11), (11, 400), (650, 1000)):    # abutting runs, then a gap
            s.add_run(a, data[a:b])
        idx, val = s.take(False)
        want = np.r_[0:400, 650:1000]
        assert idx.dtype == np.int64 and np.array_equal(idx, want)
        assert val.dtype == np.float64 and np.array_equal(val, data[want].astype(np.float64))
        s.add_run(1000, data[:5])
        idx, val = s.take(True)
        assert np.array_equal(idx, np.arange(1000, 1005)) and np.array_equal(val, data[:5])


def _sink(path, **kw):
    from pipeline.rerun_sink import RerunSink
    from pipeline.rerun_viewer import RerunTargets, open_recording
    rec, _ = open_recording(RerunTargets(save=path))
    return RerunSink(rec, **kw)


@pytest.mark.parametrize("batch_s", [0.05, 100.0])
def test_blade_lines_across_flushes_equal_a_numpy_split(tmp_path, batch_s):
    rng = np.random.default_rng(2)
    blades, n, period_ns = 7, 3000, 1_000_000
    t = np.arange(n, dtype=np.int64) * period_ns
    blade = (np.arange(n) % blades).astype(np.int32)
    blade[:20] = -1                                           # not yet numbered: left out
    value = rng.standard_normal(n)
    rrd = tmp_path / "b.rrd"
    sink = _sink(rrd, batch_s=batch_s, budget=0)
    cuts = [0, *sorted(rng.integers(1, n, 25).tolist()), n]
    for a, b in zip(cuts, cuts[1:]):
        sink.write(EventChunk("/clearance/p1/passages", {
            "index": t[a:b], "blade": blade[a:b], "revolution": np.arange(a, b) // blades,
            "clearance_mm": value[a:b]}, 1e9, int(t[b - 1]) + 1))
    sink.close()
    rows = rrd_rows(rrd)
    lines = sorted(e for e in rows if "/clearance/blade_" in e)
    assert lines == [f"/clearance/p1/clearance/blade_{b:02d}" for b in range(blades)]
    for b in range(blades):
        tt, vv = rrd_column(rrd, f"/clearance/p1/clearance/blade_{b:02d}")
        m = blade == b
        assert np.array_equal(tt, t[m]) and np.array_equal(vv, value[m])
    assert rows["/clearance/p1/clearance_map"] >= (2 if batch_s < 1 else 1)


def test_a_large_batch_is_flushed_by_its_sample_bound(tmp_path):
    rrd = tmp_path / "p.rrd"
    sink = _sink(rrd, batch_s=1e6, budget=0, max_pending=5000)
    flushes = []
    flush = sink.flush
    sink.flush = lambda **kw: (flushes.append(sink._pending), flush(**kw))
    x = np.arange(20_000, dtype=np.float64)
    for k in range(20):
        sink.write(Chunk("/s", 1000 * k, 1000.0, x[1000 * k: 1000 * (k + 1)]))
    sink.close()
    assert len(flushes) == 5 and all(p <= 5000 for p in flushes)   # 4 by the bound, 1 at close
    tt, vv = rrd_column(rrd, "/s")
    assert np.array_equal(vv, x) and np.array_equal(tt, np.arange(20_000) * 1_000_000)


def test_a_sink_thread_sends_behind_and_the_rrd_is_the_same(tmp_path):
    import threading

    from pipeline.threads import SinkThread
    x = np.random.default_rng(4).standard_normal(50_000)
    got = {}
    for name in ("inline", "behind"):
        rrd = tmp_path / f"{name}.rrd"
        sink = _sink(rrd, batch_s=0.5)
        senders = set()
        send = sink.rec.send_columns
        sink.rec.send_columns = lambda *a, **k: (senders.add(threading.get_ident()), send(*a, **k))
        out = SinkThread(sink) if name == "behind" else sink
        for k in range(50):
            out.write(Chunk("/fast", 1000 * k, 10_000.0, x[1000 * k: 1000 * (k + 1)]))
            out.write(Chunk("/slow", 10 * k, 100.0, x[10 * k: 10 * (k + 1)]))
        out.close()
        assert (senders == {threading.get_ident()}) == (name == "inline")    # sent in the thread
        got[name] = {e: rrd_column(rrd, e) for e in ("/fast", "/slow")}
    assert not sink._behind._thread.is_alive()
    for e in ("/fast", "/slow"):
        assert all(np.array_equal(a, b) for a, b in zip(got["inline"][e], got["behind"][e]))
    assert len(got["behind"]["/fast"][0]) <= 5000 * 5 < len(x)              # decimated: 5 s at 5000/s
