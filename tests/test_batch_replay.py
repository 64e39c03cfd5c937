"""Batch replay of a campaign (issue 18): 20 recordings, one truncated and one not an MCAP, on
two local processes and on an in-process Dask cluster. The 18 good ones are replayed, the table
has a row per recording, the exit status is 1 and the last line names the two."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.results import load

GOOD = 18


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    rec = d / "recordings"
    rec.mkdir()
    assert main(["simulate", "torque", "--duration", "1.2", "--out", str(d / "one.mcap")]) == 0
    for k in range(GOOD):
        shutil.copy(d / "one.mcap", rec / f"run{k:02d}.mcap")
    data = (d / "one.mcap").read_bytes()
    (rec / "run18_truncated.mcap").write_bytes(data[:len(data) * 9 // 10])
    (rec / "run19_notes.mcap").write_text("not a recording\n")
    assert main(["replay", str(d / "one.mcap"), "--out", str(d / "one.results.mcap"), "--quiet"]) == 0
    return d


def check(out: str, results: Path, reference: Path) -> None:
    rows = [ln for ln in out.splitlines() if ln.startswith("run")]
    assert len(rows) == GOOD + 2
    status = {ln.split()[0]: ln for ln in rows}
    good = [status[f"run{k:02d}.mcap"].split() for k in range(GOOD)]
    assert all(r[-1] == "ok" and r[1] == "1.20" and r[4] == "%" for r in good)
    assert len({r[3] for r in good}) == 1                    # the same share of valid outputs
    assert "damaged: truncated" in status["run18_truncated.mcap"]
    assert "failed: " in status["run19_notes.mcap"] and "not an MCAP file" in status["run19_notes.mcap"]
    assert out.strip().splitlines()[-1] == ("replay: 2 of 20 recordings failed or were damaged: "
                                            "run18_truncated.mcap, run19_notes.mcap")
    ref, _ = load(reference)
    for k in range(GOOD):
        got, _ = load(results / f"run{k:02d}.results.mcap")
        assert got.keys() == ref.keys()
        assert all(np.array_equal(got[t].samples, ref[t].samples, equal_nan=True) for t in ref)
    assert (results / "run18_truncated.results.mcap").exists()   # what could be trusted
    assert not (results / "run19_notes.results.mcap").exists()


def test_batch_replay_on_local_processes(campaign, capsys):
    pattern = str(campaign / "recordings" / "run*.mcap")            # a glob, quoted by the user
    assert main(["replay", pattern, "--out-dir", str(campaign / "local"), "--jobs", "2"]) == 1
    out, err = capsys.readouterr()
    assert "replay: 20 recordings with 2 jobs" in err and "replay: [20/20] " in err
    check(out, campaign / "local", campaign / "one.results.mcap")


def test_batch_replay_on_a_dask_cluster(campaign, capsys):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        code = main(["replay", str(campaign / "recordings"), "--out-dir", str(campaign / "dask"),
                     "--dask", cluster.scheduler_address, "--quiet"])
    out, _ = capsys.readouterr()
    assert code == 1
    check(out, campaign / "dask", campaign / "one.results.mcap")


def test_batch_options_that_need_one_recording_are_refused(campaign, capsys):
    recs = [str(p) for p in sorted((campaign / "recordings").glob("run0*.mcap"))[:2]]
    for extra in (["--out", "x.mcap"], ["--rerun", "x.rrd"], ["--follow"]):
        assert main(["replay", *recs, *extra]) == 2
        assert "replays one recording" in capsys.readouterr().err
    assert main(["replay", recs[0], "--jobs", "2"]) == 2
    assert "for a batch" in capsys.readouterr().err
