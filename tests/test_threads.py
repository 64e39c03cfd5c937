"""The pipelined replay (:mod:`pipeline.threads`): the same results file, byte for byte, as a
single-threaded replay, damaged input and problems included; errors cross the threads."""

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline import Chunk
from pipeline.results import load
from pipeline.replay import replay
from pipeline.threads import ReadAhead, SinkThread, WriterThread

ROOT = Path(__file__).resolve().parents[1]
DEMOS = [ROOT / "recordings" / "torque_demo.mcap", ROOT / "recordings" / "clearance_demo.mcap"]


def results(recording, out: Path, **kw) -> bytes:
    replay(recording, out=out, quiet=True, **kw)
    return out.read_bytes()


@pytest.mark.parametrize("recording", DEMOS, ids=lambda p: p.stem)
def test_threads_do_not_change_a_byte_of_the_results(recording, tmp_path):
    one = results(recording, tmp_path / "one.mcap", threads=1, end_s=1.0)
    assert results(recording, tmp_path / "two.mcap", threads=2, end_s=1.0) == one
    assert results(recording, tmp_path / "four.mcap", threads=4, end_s=1.0, raw=True) == \
        results(recording, tmp_path / "raw1.mcap", threads=1, end_s=1.0, raw=True)


def test_a_damaged_recording_gives_the_same_bytes_and_problems_in_the_same_place(tmp_path):
    damaged = tmp_path / "damaged.mcap"
    shutil.copy(DEMOS[0], damaged)
    data = bytearray(damaged.read_bytes())
    for at in (len(data) // 3, len(data) // 2):   # inside compressed chunks: CRC and decoding fail
        data[at:at + 64] = bytes(64)
    damaged.write_bytes(bytes(data))
    one = results(damaged, tmp_path / "one.mcap", threads=1, chunk_ms=37)
    two = results(damaged, tmp_path / "two.mcap", threads=2, chunk_ms=37)
    assert two == one
    signals, _ = load(tmp_path / "two.mcap")
    assert signals, "nothing was replayed"
    assert b"/diagnostics" in two and b"corrupt" in two


class Numbers:
    """A source of 0..n-1 that raises after ``fail_at`` items, reporting a problem before each."""

    def __init__(self, n, fail_at=None):
        self.n, self.fail_at, self.on_problem, self.position_ns = n, fail_at, None, 7

    def __iter__(self):
        for k in range(self.n):
            if k == self.fail_at:
                raise OSError("read failed")
            self.on_problem(f"before {k}")
            yield k

    def progress(self):
        return 0.5

    def seconds_read(self):
        return 1.5


def test_read_ahead_keeps_problems_in_place_and_raises_what_the_source_raised():
    seen = []
    src = Numbers(50, fail_at=40)
    src.on_problem = seen.append
    ahead = ReadAhead(src, depth=4)
    with pytest.raises(OSError, match="read failed"):
        for k in ahead:
            seen.append(k)
            assert (ahead.progress(), ahead.seconds_read()) == (0.5, 1.5)
    assert seen == [x for k in range(40) for x in (f"before {k}", k)]
    assert ahead.position_ns == 7   # the source's other attributes


class Blocks:
    """A source of chunks of ``kb`` KiB each, noting how many it has given."""

    def __init__(self, n, kb):
        self.n, self.kb, self.given, self.on_problem = n, kb, 0, None

    def __iter__(self):
        for k in range(self.n):
            self.given += 1
            yield Chunk("/x", k * self.kb * 128, 1000.0, np.full(self.kb * 128, float(k)))

    def progress(self):
        return 0.0

    def seconds_read(self):
        return 0.0


#: chunks of the source ahead of the chain: those queued (1 MiB of them, or one) and the one the
#: reading thread holds while it waits for room
@pytest.mark.parametrize("kb, most_ahead", [(256, 5), (1024, 2), (8192, 2)])
def test_read_ahead_holds_at_most_its_bytes_however_slow_the_reader(kb, most_ahead):
    src = Blocks(12, kb)
    ahead = ReadAhead(src, depth=8, max_bytes=1 << 20)
    got = []
    for c in ahead:
        time.sleep(0.02)   # a slow chain: the reading thread fills what it may
        got.append(c.samples[0])
        assert src.given - len(got) <= most_ahead, (src.given, len(got))
    assert got == list(range(12))


def test_an_unfinished_read_ahead_stops_its_thread():
    src = Numbers(10_000)
    src.on_problem = lambda d: None
    ahead = ReadAhead(src, depth=2)
    assert next(iter(ahead)) == 0
    ahead.close()
    assert not ahead._thread.is_alive()


class Disk:
    def __init__(self):
        self.calls = []

    def register_channel(self, topic):
        self.calls.append(topic)
        return len(self.calls)

    def add_message(self, data):
        if data == "full":
            raise OSError(28, "No space left on device")
        self.calls.append(data)


def test_the_writer_thread_keeps_the_order_returns_results_and_raises_errors_later():
    disk = Disk()
    w = WriterThread(disk, depth=2)
    for k in range(10):
        w.add_message(k)
    assert w.register_channel("/a") == 11
    assert disk.calls == [*range(10), "/a"]
    w.add_message("full")
    with pytest.raises(OSError, match="No space"):
        w.register_channel("/b")
    with pytest.raises(OSError, match="No space"):
        w.add_message(1)
    w.join()
    assert disk.calls == [*range(10), "/a"]


class Shown:
    def __init__(self):
        self.got, self.closed = [], False

    def write(self, item):
        self.got.append(item)

    def close(self):
        self.closed = True


def test_a_sink_thread_writes_in_order_and_closes_after_the_last_write():
    inner = Shown()
    sink = SinkThread(inner, depth=3)
    for k in range(20):
        sink.write(k)
    with pytest.raises(AttributeError):
        sink.write_diagnostic   # the sink has none: replay does not give it the problems
    sink.close()
    assert inner.got == list(range(20)) and inner.closed and not sink._thread.is_alive()
