"""MCAP source and sink per the recording contract."""

import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline import Chunk, EventChunk
from pipeline.codec import decode_samples
from pipeline.mcap_sink import McapSink
from pipeline.describe import describe
from pipeline.mcap_source import McapSource, RecordingError
from pipeline.testing import TORQUE_RIG, write_recording

RIG = TORQUE_RIG


@pytest.fixture
def other_software_recording(tmp_path):
    rng = np.random.default_rng(0)
    t1 = rng.standard_normal(25_000).astype(np.float32)
    t2 = rng.standard_normal(25_000).astype(np.float32)
    code = rng.integers(-2**31, 2**31 - 1, 100_000, dtype=np.int64).astype(np.int32)
    path = tmp_path / "other.mcap"
    write_recording(path, {"/tach1/raw": (50_000.0, t1, "V"), "/tach2/raw": (50_000.0, t2, "V"),
                           "/ecs1/code": (200_000.0, code, "code")},
                    rig_text=RIG, message_len=1000, t0_ns=1_700_000_000_000_000_000)
    return path, {"/tach1/raw": t1, "/tach2/raw": t2, "/ecs1/code": code}


@pytest.mark.parametrize("chunk_ms", [None, 0.005, 1, 37, 1000])
def test_source_reads_other_software_exactly(other_software_recording, chunk_ms):
    path, truth = other_software_recording
    src = McapSource(path, chunk_ms=chunk_ms)
    got = {}
    for c in src:
        assert isinstance(c, Chunk)
        got.setdefault(c.signal, []).append(c)
        if chunk_ms:
            n = max(1, round(c.rate_hz * chunk_ms / 1000))
            assert c.start // n == (c.stop - 1) // n  # never across a chunk boundary of the grid
    assert src.rig_text == RIG
    for topic, x in truth.items():
        cs = got[topic]
        assert cs[0].start == 0 and all(a.stop == b.start for a, b in zip(cs, cs[1:]))
        y = np.concatenate([c.samples for c in cs])
        assert y.dtype == x.dtype and np.array_equal(y, x)


def test_time_range_and_topic_selection(other_software_recording):
    path, truth = other_software_recording
    src = McapSource(path, topics=["/ecs1/code"], start_s=0.1, end_s=0.3, chunk_ms=10)
    cs = list(src)
    assert {c.signal for c in cs} == {"/ecs1/code"}
    assert cs[0].start == 20_000 and cs[-1].stop == 60_000
    assert np.array_equal(np.concatenate([c.samples for c in cs]), truth["/ecs1/code"][20_000:60_000])
    with pytest.raises(RecordingError, match="no channel /nope"):
        McapSource(path, topics=["/nope"])


def test_info_describes_other_software(other_software_recording):
    path, _ = other_software_recording
    d = describe(path)
    rows = {c["topic"]: c for c in d["channels"]}
    assert rows["/ecs1/code"]["rate_hz"] == 200_000 and rows["/ecs1/code"]["dtype"] == "<i4"
    assert rows["/tach1/raw"]["samples"] == 25_000 and rows["/tach1/raw"]["duration_s"] == 0.5
    assert rows["/tach1/raw"]["messages"] == 25 and rows["/tach1/raw"]["gaps"] == []
    out = subprocess.run([sys.executable, "-m", "pipeline", "info", str(path)],
                         capture_output=True, text=True, check=True).stdout
    assert "/ecs1/code" in out and "200000 Hz" in out and "rig torque" in out


def test_gap_is_reported(tmp_path):
    x = np.arange(10_000, dtype=np.float64)
    path = tmp_path / "gap.mcap"
    write_recording(path, {"/a": (1000.0, x, "V"), "/b": (1000.0, x, "V")}, message_len=1000,
                    drop={"/a": {3, 4}})
    seen = []
    src = McapSource(path, chunk_ms=300, on_gap=lambda *g: seen.append(g))
    cs = [c for c in src if c.signal == "/a"]
    assert seen == [("/a", 3000, 2000)] and src.channels["/a"].gaps == [(3000, 2000)]
    assert src.channels["/b"].gaps == []
    assert [c.start for c in cs if c.start >= 2700][:2] == [2700, 5000]
    assert np.array_equal(np.concatenate([c.samples for c in cs]), np.r_[x[:3000], x[5000:]])


def test_sink_writes_contract_and_reads_back(tmp_path):
    path = tmp_path / "res.mcap"
    x = np.linspace(0, 1, 100_001)
    with McapSink(path, rig_text=RIG, command="rotorscope replay x", source="x.mcap") as sink:
        for k in range(0, len(x), 777):
            sink.write(Chunk("/torque/twist", k, 10_000.0, x[k:k + 777], "rad", 5_000_000))
        sink.write(EventChunk("/clearance/ecs1/passages",
                              {"index": np.array([3, 8]), "blade": np.array([0, 1], np.int32),
                               "clearance_mm": np.array([1.0, 1.1])}, 10_000.0, 9,
                              origin_ns=5_000_000))
    with open(path, "rb") as f:
        r = make_reader(f)
        msgs = [(s, c, m) for s, c, m in r.iter_messages()]
        atts = {a.name: a.data for a in r.iter_attachments()}
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert atts["rig.toml"].decode() == RIG and meta["rotorscope"]["command"] == "rotorscope replay x"
    twist = [decode_samples(m.data) for s, c, m in msgs if c.topic == "/torque/twist"]
    assert all(len(t.samples) >= 4096 for t in twist[:-1])
    assert np.array_equal(np.concatenate([t.samples for t in twist]), x)
    for t, (s, c, m) in zip(twist, [m for m in msgs if m[1].topic == "/torque/twist"]):
        assert m.log_time == t.t0_ns
    assert twist[1].t0_ns == 5_000_000 + len(twist[0].samples) * 100_000
    src = McapSource(path)
    ev = [c for c in src if isinstance(c, EventChunk)]
    assert ev[0].fields["t_ns"].tolist() == [5_000_000 + 300_000, 5_000_000 + 800_000]


def test_not_an_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("hello")
    with pytest.raises(RecordingError, match="not an MCAP"):
        McapSource(p)
    r = subprocess.run([sys.executable, "-m", "pipeline", "info", str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and "not an MCAP" in r.stderr and "Traceback" not in r.stderr


def test_results_open_in_rerun_mcap_importer(tmp_path):
    from pathlib import Path
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.exists():
        pytest.skip("rerun CLI not installed beside this Python")
    path = tmp_path / "res.mcap"
    with McapSink(path, rig_text=RIG) as sink:
        sink.write(Chunk("/torque/twist", 0, 1000.0, np.linspace(0, 1, 5000), "rad"))
    r = subprocess.run([str(rerun), "mcap", "convert", str(path), "-o", str(tmp_path / "res.rrd")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "res.rrd").stat().st_size > 1000


@pytest.mark.parametrize("start_s", [0.0, 5.0])
@pytest.mark.parametrize("step", [100, 1000, 2500])
def test_sink_waits_for_an_expected_topic_that_begins_late(tmp_path, start_s, step):
    """Passages (one message per chunk) and a topic whose first samples come 1.2 s of recording
    late (a smoother's lag) go into the file in log-time order, also past the origin, and also
    when a processing chunk is long: within a chunk the fast topic is handed in first, a whole
    chunk ahead of the late one's first samples."""
    rate, lag = 1000.0, 1200
    k0 = round(start_s * rate)
    x = np.zeros(8000)
    with McapSink(tmp_path / "r.mcap", expect=["/a", "/p", "/b"]) as sink:
        for k in range(0, len(x) + lag, step):
            if k < len(x):
                sink.write(Chunk("/a", k0 + k, rate, x[k:k + step]))
                sink.write(EventChunk("/p", {"index": np.array([k0 + k]), "blade": np.array([0], np.int32),
                                             "clearance_mm": np.array([1.0])}, rate, k0 + k + step))
            b0, b1 = max(0, k - lag), max(0, k + step - lag)   # /b: what the lag lets out
            if b1 > b0:
                sink.write(Chunk("/b", k0 + b0, rate, x[b0:b1]))
    with open(tmp_path / "r.mcap", "rb") as f:
        msgs = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert {t for t, _ in msgs} == {"/a", "/p", "/b"}
    assert [t for _, t in msgs] == sorted(t for _, t in msgs)


def _sink_file(path, cuts: list[int]) -> bytes:
    """The same 3.5 s of samples and passages handed to a sink cut at ``cuts`` (sample indices,
    the last one the end), passages before the samples in each piece as a chain's stage order."""
    rate = 10_000.0
    x = np.arange(35_000, dtype=np.float32)
    events = np.arange(37, 35_000, 53)   # passage indices
    with McapSink(path, expect=["/x", "/p"]) as sink:
        for lo, hi in zip([0, *cuts[:-1]], cuts):
            k = events[(events >= lo) & (events < hi)]
            sink.write(EventChunk("/p", {"index": k, "blade": (k % 7).astype(np.int32),
                                         "clearance_mm": k / 1e4}, rate, hi))
            sink.write(Chunk("/x", lo, rate, x[lo:hi]))
    return path.read_bytes()


def test_sink_file_does_not_depend_on_the_chunking(tmp_path):
    """Passages in messages of whole seconds, messages of a second in topic order, MCAP chunks of
    whole seconds: the same bytes whatever the pieces the data came in."""
    rng = np.random.default_rng(5)
    one = _sink_file(tmp_path / "a.mcap", list(range(100, 35_001, 100)))
    cuts = np.unique(np.r_[rng.integers(1, 35_000, 40), 35_000]).tolist()
    assert _sink_file(tmp_path / "b.mcap", cuts) == one
    assert _sink_file(tmp_path / "c.mcap", [35_000]) == one
    with open(tmp_path / "a.mcap", "rb") as f:
        passages = [m.log_time for _, c, m in make_reader(f).iter_messages() if c.topic == "/p"]
    assert passages == [3_700_000, 1_000_100_000, 2_001_800_000, 3_003_500_000]   # first of each second


def _writer_calls(seed: int) -> list[tuple[str, tuple]]:
    """A random sequence of the calls the sink makes to its writer."""
    rng = np.random.default_rng(seed)
    calls = [("start", ("", "rotorscope test")), ("register_schema", ("s1", "protobuf", b"xyz"))]
    channels, t = 0, 0
    for k in range(int(rng.integers(0, 300))):
        u = rng.random()
        if u < 0.05 or not channels:
            channels += 1
            calls.append(("register_channel", (f"/t{channels}", "protobuf", 1)))
        elif u < 0.07:
            calls.append(("flush", ()))
        elif u < 0.08:
            calls.append(("add_metadata", ("m", {"a": "b", "k": str(k)})))
        elif u < 0.09:
            calls.append(("add_attachment", (0, 5, "rig.toml", "application/toml", b"ab" * k)))
        elif u < 0.1:
            calls.append(("register_schema", ("s2", "jsonschema", b"{}")))
        else:   # log times mostly rising, sometimes back
            t = max(0, t + int(rng.integers(-5, 1000)))
            data = rng.integers(0, 4, int(rng.integers(0, 3000)), dtype=np.uint8).tobytes()
            calls.append(("add_message", (int(rng.integers(1, channels + 1)), t, data, t,
                                          int(rng.integers(0, 99)))))
    return calls + [("finish", ())]


@pytest.mark.parametrize("compression", ["", "lz4", "zstd"])
def test_the_chunked_writer_writes_the_mcap_librarys_bytes(compression):
    """The sink's own writer against the mcap library's Writer, call for call, with chunks cut
    by size (200 bytes, 5 kB, 1 MB) and by flushes: the same file, byte for byte."""
    import io

    from mcap.writer import CompressionType, Writer

    from pipeline.mcap_records import ChunkedWriter
    kind = {"": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
    for seed in range(60):
        size = (200, 5000, 1 << 20)[seed % 3]
        ours, theirs = io.BytesIO(), io.BytesIO()
        a, b = ChunkedWriter(ours, compression, size), Writer(theirs, compression=kind[compression],
                                                              chunk_size=size)
        for name, args in _writer_calls(seed):
            getattr(a, name)(*args)
            getattr(b, name)(*args)
        assert ours.getvalue() == theirs.getvalue(), seed
        reader = make_reader(io.BytesIO(ours.getvalue()))
        assert reader.get_summary().statistics.message_count == sum(
            name == "add_message" for name, _ in _writer_calls(seed))
