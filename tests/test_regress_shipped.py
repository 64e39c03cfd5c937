"""Issue 7's acceptance on the shipped recordings, through the real chains.

``rotorscope regress`` over ``recordings/`` exits 0, and its summaries are the same serially,
on two local processes and on a Dask cluster. Every recording must carry its expectations
(``rotorscope regress --update`` makes them).
"""

from pathlib import Path

import numpy as np
import pytest

from pipeline import EventChunk, concat
from pipeline.cli import main
from pipeline.mcap_sink import McapSink
from pipeline.mcap_source import McapSource
from pipeline.regress import expected_path, summarize_all
from pipeline.rig import parse_rig

ROOT = Path(__file__).resolve().parents[1]
RECORDINGS = sorted(p for p in (ROOT / "recordings").rglob("*.mcap")
                    if not p.name.endswith(".results.mcap"))


def test_every_shipped_recording_has_expectations():
    assert RECORDINGS, "recordings/ holds no bench recording"
    missing = [r.name for r in RECORDINGS if not expected_path(r).exists()]
    assert not missing, f"no expectations for {missing}: run `rotorscope regress --update` and review"


def test_regress_passes_on_shipped_recordings(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    status = main(["regress"])
    captured = capsys.readouterr()
    assert status == 0, captured.out + captured.err


@pytest.fixture(scope="module")
def serial():
    return summarize_all(RECORDINGS)


def test_two_jobs_give_identical_summaries(serial):
    assert repr(summarize_all(RECORDINGS, jobs=2)) == repr(serial)


def test_dask_cluster_gives_identical_summaries(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        on_dask = summarize_all(RECORDINGS, dask=cluster.scheduler_address)
    assert repr(on_dask) == repr(serial)


def modified_copy(recording: Path, folder: Path) -> tuple[Path, list[str]]:
    """A copy of ``recording`` beside a copy of its expectations, with its signals changed: the
    turbine-end tach one sample late (torque), every probe's code dips 1 % deeper (clearance).
    Returns the copy and the result topics that must move."""
    src = McapSource(recording)
    rig = parse_rig(src.rig_text)
    samples, events = {}, []
    for item in src:
        if isinstance(item, EventChunk):
            events.append(item)
        else:
            samples.setdefault(item.signal, []).append(item)
    must_move = []
    if rig.torque is not None:
        tach = concat(samples[rig.torque.tach_turbine])
        samples[tach.signal] = [tach.derive(np.concatenate([tach.samples[:1], tach.samples[:-1]]))]
        must_move.append("/torque/twist")
    for p in rig.probes:
        code = concat(samples[p.topic])
        x = code.samples.astype(np.float64)
        mid = np.median(x)
        samples[p.topic] = [code.derive(np.round(mid + 1.01 * (x - mid)).astype(code.samples.dtype))]
        must_move.append(f"/clearance/{p.name}/passages")
    copy = folder / recording.name
    with McapSink(copy, rig_text=src.rig_text) as sink:
        for chunks in samples.values():
            for c in chunks:
                sink.write(c)
        for e in events:
            sink.write(e)
    expected_path(copy).write_bytes(expected_path(recording).read_bytes())
    return copy, must_move


@pytest.mark.parametrize("recording", RECORDINGS, ids=lambda p: p.stem)
def test_modified_signals_fail_and_name_what_moved(recording, tmp_path, capsys):
    copy, must_move = modified_copy(recording, tmp_path)
    capsys.readouterr()
    assert main(["regress", str(copy)]) == 1
    out = capsys.readouterr().out
    for topic in must_move:
        assert f"{copy.name}: {topic}: " in out and "moved by" in out, out
