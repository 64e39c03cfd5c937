"""Issue 7's acceptance on the shipped recordings, through the real chains.

``rotorscope regress`` over ``recordings/`` exits 0, and its summaries are the same serially,
on two local processes and on a Dask cluster. Every recording must carry its expectations
(``rotorscope regress --update`` makes them).
"""

from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.regress import expected_path, find_recordings, summarize_all

ROOT = Path(__file__).resolve().parents[1]
RECORDINGS = find_recordings([ROOT / "recordings"]) if any((ROOT / "recordings").rglob("*.mcap")) else []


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
