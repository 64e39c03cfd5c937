"""Damaged recordings: the source delivers exactly the trusted data and reports each problem."""

import weakref
from pathlib import Path

import numpy as np
import pytest

from _damage import chunks, data_end, write
from pipeline import mcap_scan
from pipeline.mcap_scan import Group, Message, time_ordered
from pipeline.mcap_source import McapSource

DEMO = Path(__file__).resolve().parents[1] / "recordings" / "clearance_demo.mcap"
RATE = 1000.0
N = 20_000          # 20 s per channel, messages of 500 samples (0.5 s), ~one message pair per chunk


@pytest.fixture
def rec(tmp_path):
    rng = np.random.default_rng(3)
    x = rng.standard_normal(N)
    data = write(tmp_path / "ok.mcap", {"/a": (RATE, x), "/b": (RATE, x.astype(np.float32))})
    return tmp_path, x, data


def read(path, **kw):
    """Every chunk by topic; each lies within one ``chunk_ms`` cell of the global grid, in order."""
    chunk_ms = kw.pop("chunk_ms", 100)
    src = McapSource(path, chunk_ms=chunk_ms, **kw)
    got = {}
    for c in src:
        if chunk_ms:
            n = max(1, round(c.rate_hz * chunk_ms / 1000))
            assert c.start // n == (c.stop - 1) // n, (c.signal, c.start, c.stop)
        prev = got.setdefault(c.signal, [])
        assert not prev or c.start >= prev[-1].stop
        prev.append(c)
    return src, got


def samples(cs):
    return np.concatenate([c.samples for c in cs])


def starts_at(cs):
    """Where the chunk list jumps (a gap): the start of each chunk that does not abut."""
    return [b.start for a, b in zip(cs, cs[1:]) if b.start != a.stop]


def kinds(src):
    return [(d.kind, d.topic, round(d.time_s(src.origin_ns), 6)) for d in src.diagnostics]


def chunk_at(data, t_s):
    """The chunk holding the messages that start at ``t_s`` (0.5 s per chunk)."""
    return chunks(data)[int(t_s / 0.5)]


def test_intact_recording_has_no_diagnostics(rec):
    d, x, data = rec
    src, got = read(d / "ok.mcap")
    assert src.diagnostics == [] and np.array_equal(samples(got["/a"]), x)


def test_truncated_inside_a_chunk(rec):
    d, x, data = rec
    a, b = chunk_at(data, 5.0)
    (d / "t.mcap").write_bytes(data[:(a + b) // 2])
    src, got = read(d / "t.mcap")
    assert src.summary is None
    assert kinds(src) == [("truncated", "", 5.0)]
    assert np.array_equal(samples(got["/a"]), x[:5000])
    assert np.array_equal(samples(got["/b"]), x[:5000].astype(np.float32))


def test_unfinished_file_is_read_linearly_to_the_end(rec):
    d, x, data = rec
    (d / "u.mcap").write_bytes(data[:data_end(data)])
    src, got = read(d / "u.mcap")
    assert kinds(src) == [("unfinished", "", 19.5)]
    assert np.array_equal(samples(got["/a"]), x)


@pytest.mark.parametrize("indexed", [True, False])
def test_corrupt_chunk_is_skipped_as_a_gap(rec, indexed):
    d, x, data = rec
    a, b = chunk_at(data, 2.0)
    bad = bytearray(data)
    bad[a + 60] ^= 0xFF            # inside the compressed data
    bad = bytes(bad) if indexed else bytes(bad[:data_end(data)])
    (d / "c.mcap").write_bytes(bad)
    seen = []
    src, got = read(d / "c.mcap", on_gap=lambda *g: seen.append(g))
    k = kinds(src)
    assert k[0] == ("corrupt", "", 2.0) and "chunk at byte" in src.diagnostics[0].detail
    assert sorted(k[1:3]) == [("gap", "/a", 2.0), ("gap", "/b", 2.0)]
    assert k[3:] == ([] if indexed else [("unfinished", "", 19.5)])
    assert sorted(seen) == [("/a", 2000, 500), ("/b", 2000, 500)]
    for topic in ("/a", "/b"):
        cs = got[topic]
        assert starts_at(cs) == [2500]
        assert np.array_equal(samples(cs), np.r_[x[:2000], x[2500:]].astype(cs[0].samples.dtype))


def test_garbage_over_a_record_header_resynchronises(rec):
    d, x, data = rec
    a, b = chunk_at(data, 2.0)
    bad = bytearray(data[:data_end(data)])
    bad[a:a + 9] = b"\xee" * 9
    (d / "g.mcap").write_bytes(bytes(bad))
    src, got = read(d / "g.mcap")
    k = kinds(src)
    assert k[0][0] == "corrupt" and "garbage bytes" in src.diagnostics[0].detail
    assert ("gap", "/a", 2.0) in k and ("gap", "/b", 2.0) in k
    assert np.array_equal(samples(got["/a"]), np.r_[x[:2000], x[2500:]])


def test_duplicated_chunk_is_dropped(rec):
    d, x, data = rec
    a, b = chunk_at(data, 3.0)
    dup = data[:b] + data[a:b] + data[b:data_end(data)]
    (d / "d.mcap").write_bytes(dup)
    src, got = read(d / "d.mcap")
    assert kinds(src) == [("overlap", "", 3.0), ("unfinished", "", 19.5)]
    assert "repeats the chunk" in src.diagnostics[0].detail
    assert np.array_equal(samples(got["/a"]), x) and starts_at(got["/a"]) == []


@pytest.mark.parametrize("indexed", [True, False])
def test_out_of_order_chunks_come_out_in_time_order(tmp_path, rec, indexed):
    d, x, data = rec
    (a1, b1), (a2, b2) = chunk_at(data, 3.0), chunk_at(data, 3.5)
    swapped = data[:a1] + data[a2:b2] + data[a1:b1] + data[b2:data_end(data)]
    (d / "s.mcap").write_bytes(swapped)
    src, got = read(d / "s.mcap")
    assert kinds(src) == [("reordered", "", 3.0), ("unfinished", "", 19.5)]
    assert np.array_equal(samples(got["/a"]), x) and np.array_equal(samples(got["/b"]),
                                                                     x.astype(np.float32))


def test_missing_messages_are_gaps_with_time_and_length(tmp_path):
    from pipeline.testing import write_recording
    x = np.arange(10_000, dtype=np.float64)
    write_recording(tmp_path / "gap.mcap", {"/a": (1000.0, x, "V"), "/b": (1000.0, x, "V")},
                    message_len=1000, drop={"/a": {3, 4}})
    src, got = read(tmp_path / "gap.mcap")
    (g,) = src.diagnostics
    assert (g.kind, g.topic, g.time_s(src.origin_ns), g.samples, g.duration_ns) == \
        ("gap", "/a", 3.0, 2000, 2_000_000_000)
    assert starts_at(got["/a"]) == [5000]


def test_channel_that_stops_early(tmp_path):
    x = np.random.default_rng(0).standard_normal(N)
    write(tmp_path / "e.mcap", {"/a": (RATE, x), "/b": (RATE, x[:12_000])})
    src, got = read(tmp_path / "e.mcap")
    (e,) = src.diagnostics
    assert (e.kind, e.topic, e.time_s(src.origin_ns)) == ("ended_early", "/b", 12.0)
    assert "8.000000 s before" in e.detail
    assert got["/b"][-1].stop == 12_000 and got["/a"][-1].stop == N


def test_rate_change_mid_file_drops_those_messages(tmp_path):
    x = np.random.default_rng(0).standard_normal(N)
    # messages 10..13 of /a claim 2000 Hz (0.25 s each): they are dropped, the rest is a gap
    write(tmp_path / "r.mcap", {"/a": (RATE, x), "/b": (RATE, x)},
          rates={"/a": {10: 2000.0, 11: 2000.0, 12: 2000.0, 13: 2000.0}})
    src, got = read(tmp_path / "r.mcap")
    k = kinds(src)
    # the 4 messages covered 1 s instead of 2, so /a also ends 1 s before /b
    assert k == [("rate_change", "/a", 5.0), ("gap", "/a", 5.0), ("ended_early", "/a", 19.0)]
    rc = src.diagnostics[0]
    assert rc.samples == 2000 and "2000 Hz instead of 1000 Hz" in rc.detail
    assert src.diagnostics[1].samples == 1000          # 5.0 .. 6.0 s on the 1000 Hz grid
    cs = got["/a"]
    assert starts_at(cs) == [6000]
    assert np.array_equal(samples(cs), np.r_[x[:5000], x[7000:]])
    assert np.array_equal(samples(got["/b"]), x)


def write_messages(path, messages, *, finish=True):
    """Each (topic, rate, t0_ns, samples) message in its own chunk, in the order given."""
    from mcap.writer import CompressionType, Writer
    from pipeline.proto import FILE_DESCRIPTOR_SET, SAMPLE_CHUNK, SampleChunkMsg
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4, chunk_size=1)
        w.start()
        sid = w.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET)
        ids = {}
        for topic, rate, t0, x in messages:
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "protobuf", sid)
            m = SampleChunkMsg(t0_ns=t0, rate_hz=rate, unit="V")
            m.samples_f64.extend(x.tolist())
            w.add_message(ids[topic], t0, m.SerializeToString(), t0)
        if finish:
            w.finish()


from hypothesis import HealthCheck, event, given, settings, strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(st.data())
def test_source_delivers_exactly_the_messages_kept(tmp_path, data):
    """Random message lengths, dropped messages (gaps), duplicated and locally shuffled chunks,
    finished or not: each channel gets exactly its kept samples, a jump at each dropped run."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    topics = {"/a": 1000.0, "/b": 500.0}
    kept_x, msgs, dropped_runs = {}, [], {}
    for topic, rate in topics.items():
        n_msgs = data.draw(st.integers(3, 12))
        lengths = data.draw(st.lists(st.integers(1, 300), min_size=n_msgs, max_size=n_msgs))
        drop = {k for k in range(1, n_msgs - 1) if data.draw(st.booleans()) and rng.random() < 0.4}
        x = rng.standard_normal(sum(lengths))
        edges = np.r_[0, np.cumsum(lengths)]
        keep = np.ones(len(x), bool)
        runs = 0
        for k in range(n_msgs):
            a, b = int(edges[k]), int(edges[k + 1])
            if k in drop:
                keep[a:b] = False
                runs += (k - 1) not in drop
                continue
            msgs.append((topic, rate, round(a * 1e9 / rate), x[a:b]))
        kept_x[topic], dropped_runs[topic] = x[keep], runs
    msgs.sort(key=lambda m: m[2])
    order = list(range(len(msgs)))
    for k in range(0, len(order) - 1, 2):          # swap neighbours: out-of-order chunks
        if data.draw(st.booleans()):
            order[k], order[k + 1] = order[k + 1], order[k]
    stored = []
    for k in order:
        stored.append(msgs[k])
        if data.draw(st.booleans()) and rng.random() < 0.2:
            stored.append(msgs[k])                  # a duplicated chunk
    finish = data.draw(st.booleans())
    event(f"dropped runs: {sum(dropped_runs.values()) > 0}, duplicates: {len(stored) > len(msgs)}, "
          f"swapped: {order != sorted(order)}")
    write_messages(tmp_path / "p.mcap", stored, finish=finish)
    src, got = read(tmp_path / "p.mcap", chunk_ms=data.draw(st.sampled_from([None, 7, 100])))
    for topic in topics:
        cs = got[topic]
        assert np.array_equal(samples(cs), kept_x[topic])
        assert len(starts_at(cs)) == dropped_runs[topic]
    gaps = {t: sum(1 for d in src.diagnostics if d.kind == "gap" and d.topic == t) for t in topics}
    assert sum(gaps.values()) >= 1 if any(dropped_runs.values()) else sum(gaps.values()) == 0
    assert {d.kind for d in src.diagnostics} <= {"gap", "overlap", "reordered", "unfinished", "ended_early"}


def everything(src):
    """Every chunk (its signal, place and samples) and every diagnostic of one pass of ``src``."""
    out = [(c.signal, c.start, c.samples.tobytes()) for c in src]
    return out, [(d.kind, d.topic, d.t_ns, d.detail) for d in src.diagnostics]


@pytest.mark.parametrize("head_bytes", [None, 1000])
def test_a_pass_taking_over_what_planning_read_is_a_fresh_pass(tmp_path, monkeypatch, head_bytes):
    """A summary-less file's records read for planning (its first chunks, on to the first
    message of a channel that starts late), with their problems, are taken over by the first
    pass: it gives what a pass reading the file anew gives (the second one), damage and all; so
    does a head too big to keep (``HEAD_BYTES``)."""
    import pipeline.mcap_summary as summary
    if head_bytes is not None:
        monkeypatch.setattr(summary, "HEAD_BYTES", head_bytes)
    x = np.random.default_rng(5).standard_normal(20_000)
    msgs = [("/a", RATE, k * 10**9 // 2, x[k * 500:(k + 1) * 500]) for k in range(40)]
    msgs += [("/b", RATE, k * 10**9 // 2, x[k * 500:(k + 1) * 500]) for k in range(12, 40)]
    write_messages(tmp_path / "w.mcap", sorted(msgs, key=lambda m: m[2]), finish=False)
    data = (tmp_path / "w.mcap").read_bytes()
    cs = chunks(data)
    (a1, b1), (a2, b2) = cs[6], cs[7]
    bad = bytearray(data[:a1] + data[a2:b2] + data[a1:b1] + data[b2:])   # reordered
    bad[cs[3][0] + 60] ^= 0xFF                                           # corrupt
    (tmp_path / "d.mcap").write_bytes(bytes(bad))
    src = McapSource(tmp_path / "d.mcap", chunk_ms=100)
    assert src.summary is None and not src.end_known and "/b" not in src.available
    assert src.rates(["/a", "/b"]) == {"/a": RATE, "/b": RATE}
    first = everything(src)
    assert src.end_known and src.duration_s == pytest.approx(20.0)
    assert first == everything(src)
    assert {k for k, *_ in first[1]} >= {"corrupt", "reordered", "unfinished", "gap"}


@pytest.mark.skipif(not Path("/proc/self/io").exists(), reason="counts the bytes read in /proc/self/io")
@pytest.mark.parametrize("threads", [1, 2])
def test_a_replay_reads_a_summary_less_recording_once(tmp_path, threads):
    """Planning (channels, rig, rates) and the replay's pass share one linear scan of a file
    without a summary: a replay reads its bytes once (before: four times)."""
    from pipeline.replay import replay

    data = DEMO.read_bytes()
    path = tmp_path / "unfinished.mcap"
    path.write_bytes(data[:data_end(data)])

    def read_bytes():   # by this process, from any file (the kernels are loaded by the first replay)
        return int(next(line.split()[1] for line in open("/proc/self/io") if line.startswith("rchar")))

    replay(path, out=tmp_path / "r.mcap", threads=threads)
    before = read_bytes()
    stats = replay(path, out=tmp_path / "r.mcap", threads=threads)
    read = read_bytes() - before
    assert stats.recording_s == pytest.approx(1.0) and stats.problems["unfinished"] == 1
    assert path.stat().st_size <= read < 1.05 * path.stat().st_size


@pytest.mark.parametrize("buffer_s", [None, 4.0])
def test_checked_chunks_spanning_messages_are_views_with_the_same_samples(rec, monkeypatch, buffer_s):
    """A checked channel's samples are converted one push after the other into the check's
    buffer, so a processing chunk spanning several messages is a view of it, not a copy; a
    chunk across two buffers (``BUFFER_S``, ``MIN_BUFFER``) is joined; a buffer is reused only
    once no chunk views it; the samples are the same either way."""
    import pipeline.quality as quality
    if buffer_s is not None:
        monkeypatch.setattr(quality, "BUFFER_S", buffer_s)
        monkeypatch.setattr(quality, "MIN_BUFFER", 1)
    d, x, data = rec
    src, got = read(d / "ok.mcap", chunk_ms=1700, quality=True)   # 3-4 messages of 0.5 s each
    for topic in ("/a", "/b"):
        cs = got[topic]
        assert np.array_equal(samples(cs), x.astype(cs[0].samples.dtype))
        views = [not c.samples.flags.owndata for c in cs]
        assert all(views) if buffer_s is None else 0 < sum(views) < len(cs)
    # chunks let go at once: their buffers are reused (those still viewed above were not)
    copied = {}
    for c in McapSource(d / "ok.mcap", chunk_ms=1700, quality=True):
        copied.setdefault(c.signal, []).append(c.samples.copy())
    for topic in ("/a", "/b"):
        assert np.array_equal(np.concatenate(copied[topic]), samples(got[topic]))


class _Buffer(bytearray):
    """A decompressed chunk that can be watched with a weak reference."""

    __hash__ = object.__hash__


def test_a_replay_holds_about_two_chunks_of_data(rec, monkeypatch):
    """Memory flat in the recording's length: a finished file's pass keeps at most two
    decompressed chunks alive (the one being merged and the next); duplicate detection none."""
    d, x, data = rec
    live = weakref.WeakSet()
    real = mcap_scan.decompress

    def watched(*args):
        buf = _Buffer(real(*args))
        live.add(buf)
        return buf

    monkeypatch.setattr(mcap_scan, "decompress", watched)
    most, n = 0, 0
    for _ in McapSource(d / "ok.mcap", chunk_ms=100):
        most, n = max(most, len(live)), n + 1
    assert n > 100 and len(chunks(data)) == 40
    assert most <= 2


def _group(offset, times, crc=0, tag=b"x"):
    return Group(offset, [Message(t, 1, memoryview(tag + str(t).encode())) for t in times], crc)


def _merged(groups, ordered):
    reordered = []
    out = [m.log_time for m in time_ordered(groups, ordered=ordered,
                                            on_reorder=lambda g, t, late: reordered.append(g.offset))]
    return out, reordered


def test_groups_in_start_order_are_released_at_the_next_group():
    """A chunk index's order: each group's messages go out before the group after next is read."""
    groups = [_group(k, range(10 * k, 10 * k + 12)) for k in range(20)]   # overlapping by 2
    taken = []

    def feed():
        for k, g in enumerate(groups):
            taken.append(k)
            yield g

    late = [len(taken) - m.log_time // 10 for m in time_ordered(feed(), ordered=True)
            if m.log_time < 190]
    assert max(late) <= 2
    every = sorted(m.log_time for g in groups for m in g.messages)
    assert _merged(groups, True) == _merged(groups, False) == (every, [])


def test_an_index_that_lies_about_a_chunks_start_falls_back_to_the_merge_window():
    """Group 2 starts before group 1 though said to come in start order: from then on groups are
    merged over the whole window, so group 4 (also displaced) still comes out in order."""
    groups = [_group(0, range(0, 10)), _group(1, range(20, 30)), _group(2, range(15, 17)),
              _group(3, range(30, 40)), _group(4, range(17, 19))]
    out, reordered = _merged(groups, True)
    assert out == sorted(out) and len(out) == 34
    assert reordered == [2, 4] and _merged(groups, False) == (out, reordered)


def test_duplicates_are_found_by_crc_or_without_one_by_their_messages():
    dups = []
    groups = [_group(0, range(10)), _group(1, range(10)),                    # no CRC, same bytes
              _group(2, range(10), tag=b"y"),                                 # same times, other bytes
              _group(3, range(10), crc=7, tag=b"w"),
              _group(4, range(10), crc=7, tag=b"z"),                          # the same CRC
              _group(5, range(10), crc=9)]               # a CRC, the messages of one without
    out = list(time_ordered(groups, on_duplicate=lambda g, r: dups.append((g.offset, r.offset))))
    assert dups == [(1, 0), (4, 3), (5, 0)] and len(out) == 30


def test_a_chunk_starting_before_messages_given_out_is_reported_late_not_merged():
    """On the ordered path group 2 (5-7) arrives after group 0 (0-9) went out: its messages come
    out of time order and the report says so; the merge window still merges it back."""
    groups = [_group(0, range(0, 10)), _group(1, range(20, 30)), _group(2, range(5, 8))]
    for ordered, in_order, late in ((True, False, [True]), (False, True, [False])):
        said = []
        out = [m.log_time for m in time_ordered(groups, ordered=ordered,
                                                on_reorder=lambda g, t, lt: said.append(lt))]
        assert sorted(out) == sorted(m.log_time for g in groups for m in g.messages)
        assert (out == sorted(out)) == in_order and said == late
