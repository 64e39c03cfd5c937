"""Options that cannot mean anything are one line and exit 2, before any work (issue 19, item 9;
issue 18: a --start after the recording's end, a --topics pattern that matches nothing)."""

from pathlib import Path

import pytest

from pipeline.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "recordings" / "torque_demo.mcap"

BAD = [
    (["replay", DEMO, "--chunk-ms", "nan"], "argument --chunk-ms: must be a finite number"),
    (["replay", DEMO, "--chunk-ms", "inf"], "argument --chunk-ms: must be a finite number"),
    (["replay", DEMO, "--chunk-ms", "0"], "argument --chunk-ms: must be positive"),
    (["replay", DEMO, "--chunk-ms", "1e9"], "--chunk-ms must be at most"),
    (["replay", DEMO, "--start", "nan"], "argument --start: must be a finite number"),
    (["replay", DEMO, "--end", "inf"], "argument --end: must be a finite number"),
    (["replay", DEMO, "--start", "1e300"], "argument --start: must be at most"),
    (["replay", DEMO, "--start", "-1"], "argument --start: must be ≥ 0"),
    (["replay", DEMO, "--start", "2", "--end", "1"], "--end 1 is not after --start 2"),
    (["replay", DEMO, "--rerun-budget", "nan"], "argument --rerun-budget: must be a finite number"),
    (["replay", DEMO, "--follow", "--follow-timeout", "nan"], "argument --follow-timeout"),
    (["replay", DEMO, "--jobs", "0"], "argument --jobs: must be in 1.."),
    (["simulate", "torque", "--out", "x.mcap", "--duration", "nan"], "argument --duration: must be a finite"),
    (["simulate", "torque", "--out", "x.mcap", "--seed", "-1"], "argument --seed: must be in 0.."),
    (["simulate", "clearance", "--out", "x.mcap", "--duration", "nan"], "argument --duration"),
    (["simulate", "clearance", "--out", "x.mcap", "--rate", "inf"], "argument --rate"),
    (["simulate", "clearance", "--out", "x.mcap", "--seed", "-1"], "argument --seed"),
    (["calibrate", "torque", DEMO, "--start", "nan", "--end", "1", "--out", "r.toml"], "argument --start"),
    (["calibrate", "torque", DEMO, "--start", "0", "--end", "inf", "--out", "r.toml"], "argument --end"),
    (["regress", "--jobs", "0"], "argument --jobs"),
    (["replay", DEMO, "--start", "5"], "--start 5 s is not before the end of torque_demo.mcap (3.000 s)"),
    (["replay", DEMO, "--topics", "/torque/torqe"], "--topics /torque/torqe: matches no topic this replay writes"),
    (["replay", DEMO, "--topics", "/torque/torque", "/torque/twits"], "--topics /torque/twits: matches no topic"),
]


@pytest.mark.parametrize("argv, message", BAD,
                         ids=[" ".join("REC" if a == DEMO else str(a) for a in argv) for argv, _ in BAD])
def test_an_option_that_cannot_mean_anything_is_one_line(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error: " in err[0] and message in err[0], err
    assert list(tmp_path.iterdir()) == []               # nothing was written


def test_compression_has_a_help_text(capsys):
    assert main(["replay", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "--compression {none,lz4,zstd} compression of the results file's chunks" in out
