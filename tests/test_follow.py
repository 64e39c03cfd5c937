"""Following a recording while another thread writes it (a bench logger), and realtime pacing."""

import threading
import time

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

import pipeline.chains as chains
import pipeline.replay as replay_module
from pipeline import Chunk
from pipeline.cli import main
from pipeline.codec import encode_samples
from pipeline.follow import FollowSource, paced
from pipeline.mcap_source import McapSource
from pipeline.proto import FILE_DESCRIPTOR_SET, SAMPLE_CHUNK
from pipeline.results import load
from pipeline.testing import stand_in_chains
from rerun_helpers import RIG, bench_channels, fake_stages, rrd_rows

T0_NS = 1_700_000_000_000_000_000


def bench_logger(path, channels, *, message_len=1000, pause_s=0.004, finish=True, delay_s=0.0,
                 t0_ns=T0_NS, hold=None):
    """Write ``channels`` the way a logger does: time order, small lz4 chunks, flushed as it goes;
    with ``hold`` (an Event) the last message waits until it is set."""
    def run():
        time.sleep(delay_s)
        f = open(path, "wb")
        w = Writer(f, compression=CompressionType.LZ4, chunk_size=16_000)
        w.start("", "bench-logger")
        w.add_attachment(0, 0, "rig.toml", "application/toml", RIG.encode())
        sid = w.register_schema(SAMPLE_CHUNK, "protobuf", FILE_DESCRIPTOR_SET)
        cids = {t: w.register_channel(t, "protobuf", sid) for t in channels}
        msgs = []
        for topic, (rate, x, unit) in channels.items():
            step = int(message_len * rate / 50_000)
            for k in range(0, len(x), step):
                t = t0_ns + round(k * 1e9 / rate)
                msgs.append((t, topic, encode_samples(t, rate, unit, x[k:k + step])))
        msgs.sort(key=lambda m: m[0])
        for k, (t, topic, data) in enumerate(msgs):
            if hold is not None and k == len(msgs) - 1:
                hold.wait(60)
            w.add_message(cids[topic], t, data, t)
            f.flush()
            time.sleep(pause_s)
        if finish:
            w.finish()
        f.close()
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def chunks_of(src):
    return [(c.signal, c.start, c.samples.copy()) for c in src]


@pytest.mark.parametrize("t0_ns", [T0_NS, 0])
def test_follow_reads_a_growing_file_exactly_as_the_finished_one(tmp_path, t0_ns):
    path = tmp_path / "growing.mcap"
    ch = bench_channels(0.4)
    first_read = threading.Event()
    writer = bench_logger(path, ch, delay_s=0.2, t0_ns=t0_ns, hold=first_read)  # no file yet
    src = FollowSource(path, chunk_ms=37, timeout_s=10, poll_s=0.01)
    got = []
    for c in src:                                       # the logger cannot finish before this
        got.append((c.signal, c.start, c.samples.copy()))
        first_read.set()
    writer.join()
    assert src.finished and not src.timed_out
    ref = chunks_of(McapSource(path, chunk_ms=37))
    assert [(s, k, len(x)) for s, k, x in got] == [(s, k, len(x)) for s, k, x in ref]
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(got, ref))
    assert src.origin_ns == t0_ns and src.rig_text == RIG


def test_follow_stops_after_the_timeout_when_the_logger_dies(tmp_path):
    path = tmp_path / "died.mcap"
    ch = {"/tach1/raw": bench_channels(0.2)["/tach1/raw"]}
    bench_logger(path, ch, finish=False).join()          # no footer, maybe a partial chunk
    src = FollowSource(path, chunk_ms=10, timeout_s=0.3, poll_s=0.01)
    got = chunks_of(src)
    assert src.timed_out and not src.finished
    x = np.concatenate([c[2] for c in got])
    truth = ch["/tach1/raw"][1]
    assert 0 < len(x) <= len(truth) and np.array_equal(x, truth[:len(x)])


def test_replay_follow_while_the_bench_writes(tmp_path, monkeypatch):
    monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
    path = tmp_path / "live.mcap"
    ch = bench_channels(0.5)
    writer = bench_logger(path, ch, delay_s=0.1)
    out, rrd = tmp_path / "live.results.mcap", tmp_path / "live.rrd"
    seen = []

    class Spy(FollowSource):
        def __iter__(self):
            seen.append(self)
            return super().__iter__()

    monkeypatch.setattr(replay_module, "FollowSource", Spy)
    assert main(["replay", str(path), "--follow", "--follow-timeout", "5", "--out", str(out),
                 "--rerun", str(rrd), "--rerun-budget", "0", "--quiet"]) == 0
    writer.join()
    assert seen and seen[0].finished                     # read up to the logger's footer
    ref = tmp_path / "ref.results.mcap"
    assert main(["replay", str(path), "--out", str(ref), "--quiet"]) == 0
    (a, ea), (b, eb) = load(out), load(ref)
    assert a.keys() == b.keys() and ea.keys() == eb.keys()
    for t in a:
        assert np.array_equal(a[t].samples, b[t].samples), t
    for t in ea:
        assert all(np.array_equal(ea[t][k], eb[t][k]) for k in ea[t]), t
    assert rrd_rows(rrd)["/torque/speed"] == len(b["/torque/speed"].samples)


class FakeClock:
    """A wall clock that moves only when slept on (and by ``work_s`` per reading)."""

    def __init__(self, work_s: float = 0.0):
        self.now, self.work_s, self.slept = 0.0, work_s, []

    def __call__(self) -> float:
        self.now += self.work_s
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


@pytest.mark.parametrize("speed, work_s", [(1.0, 0.0), (1.0, 0.003), (100.0, 0.0), (1.0, 0.05)])
def test_paced_runs_no_faster_than_the_recording(speed, work_s):
    items = [Chunk("/x", k * 200, 10_000.0, np.zeros(200)) for k in range(11)]   # 11 × 20 ms
    clock = FakeClock(work_s)
    wall = []
    for item in paced(items, speed=speed, sleep=clock.sleep, clock=clock):
        wall.append(clock.now)
        assert clock.now >= (item.stop - 200) / 10_000.0 / speed - 1e-12   # never early
    assert len(wall) == 11
    if work_s < 0.02 / speed:       # processing faster than the recording: sleeps make up the rest
        assert wall[-1] == pytest.approx(0.2 / speed + work_s)
    else:                           # slower than the recording: never sleeps
        assert clock.slept == []


def test_follow_of_a_finished_file_starting_at_zero(tmp_path):
    """All records at once (several chunks per read); a t0 of 0 ns must stay the origin."""
    path = tmp_path / "done.mcap"
    bench_logger(path, bench_channels(0.3), pause_s=0.0, t0_ns=0).join()
    src = FollowSource(path, chunk_ms=50, timeout_s=1)
    got = chunks_of(src)
    ref = chunks_of(McapSource(path, chunk_ms=50))
    assert src.finished and src.origin_ns == 0
    assert [(s, k, len(x)) for s, k, x in got] == [(s, k, len(x)) for s, k, x in ref]
