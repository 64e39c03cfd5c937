"""Outputs never harm an input, and an output that cannot be written is one line and exit 2
(issue 19, items 1, 8 and 11: the same file by any name, folders, read-only folders, a full
disk, two replays into one file). Every refusal comes before anything is opened for writing."""

import contextlib
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _damage import write
from pipeline.cli import main
from pipeline.testing import TORQUE_RIG

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "recordings" / "torque_demo.mcap"
SCENARIO = ROOT / "recordings" / "torque_demo.scenario.toml"


@pytest.fixture
def rec(tmp_path, monkeypatch):
    from scipy.signal import butter

    import pipeline.chains as chains
    from pipeline.testing import stand_in_chains
    from stages.iir import SosFilter
    sos = butter(2, 0.1, output="sos")
    monkeypatch.setattr(chains, "registered", stand_in_chains(lambda chain, section: [
        SosFilter("/tach1/raw", "/torque/twist", sos)]))
    x = np.random.default_rng(0).standard_normal(4000)
    write(tmp_path / "rec.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (1000.0, x)}, rig_text=TORQUE_RIG)
    (tmp_path / "rig.toml").write_text(TORQUE_RIG)
    (tmp_path / "s.toml").write_text(SCENARIO.read_text())
    return tmp_path / "rec.mcap"


def refused(argv, capsys, *words):
    """The command ends with exit 2 and one line naming the problem."""
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rotorscope: error: "), err
    assert all(w in err[0] for w in words), err
    return err[0]


def aliases(rec: Path) -> dict:
    d = rec.parent
    (d / "link.mcap").symlink_to(rec)
    os.link(rec, d / "hard.mcap")
    (d / "sub").mkdir()
    return {"same path": rec, "relative alias": d / "sub" / ".." / rec.name,
            "symlink": d / "link.mcap", "hard link": d / "hard.mcap"}


def commands(rec: Path, out: Path) -> dict:
    d = rec.parent
    return {
        "replay --out": ["replay", rec, "--out", out],
        "replay --rerun": ["replay", rec, "--out", d / "res.mcap", "--rerun", out],
        "calibrate torque --out": ["calibrate", "torque", rec, "--start", "0", "--end", "1", "--out", out],
        "calibrate clearance --out": ["calibrate", "clearance", rec, "--out", out],
        "replay --out the rig": ["replay", rec, "--rig", out, "--out", out],
    }


@pytest.mark.parametrize("alias", ["same path", "relative alias", "symlink", "hard link"])
def test_an_output_that_is_the_input_is_refused(rec, capsys, alias):
    before = rec.read_bytes()
    out = aliases(rec)[alias]
    for name, argv in commands(rec, out).items():
        if name == "replay --out the rig":
            argv = ["replay", rec, "--rig", rec.parent / "rig.toml", "--out", rec.parent / "rig.toml"]
        refused(argv, capsys, "is the input", "refusing to overwrite it")
        assert rec.read_bytes() == before, name
    assert not (rec.parent / "res.mcap").exists()     # refused before anything was opened


def test_simulate_regress_and_export_refuse_to_overwrite_their_inputs(rec, capsys):
    d = rec.parent
    scenario = d / "s.toml"
    before = scenario.read_bytes()
    refused(["simulate", "torque", "--scenario", scenario, "--out", scenario], capsys, "is the input")
    (d / "link.toml").symlink_to(scenario)
    refused(["simulate", "torque", "--scenario", d / "link.toml", "--out", scenario], capsys, "is the input")
    refused(["simulate", "clearance", "--scenario", scenario, "--out", d / "c.mcap",
             "--save-scenario", d / "link.toml"], capsys, "is the input")
    assert scenario.read_bytes() == before
    # regress --update writes NAME.expected.toml: a symlink of that name to the recording is refused
    (d / "rec.expected.toml").symlink_to(rec)
    refused(["regress", "--update", rec], capsys, "is the input")
    refused(["export", rec, "--out-dir", rec], capsys, "is a file, not a folder")


UNWRITABLE = {"a folder": lambda d: d, "a missing folder": lambda d: d / "nope" / "x.mcap",
              "/dev/full": lambda d: Path("/dev/full")}
WORDS = {"a folder": "is a folder", "a missing folder": "no such folder",
         "/dev/full": "is not a regular file"}


@pytest.mark.parametrize("case", list(UNWRITABLE))
def test_unwritable_outputs_are_one_line(rec, capsys, case):
    out = UNWRITABLE[case](rec.parent)
    argvs = {**commands(rec, out), "simulate torque --out": ["simulate", "torque", "--out", out],
             "simulate clearance --out": ["simulate", "clearance", "--out", out]}
    del argvs["replay --out the rig"]
    for name, argv in argvs.items():
        refused(argv, capsys, WORDS[case])


@contextlib.contextmanager
def read_only(folder: Path):
    """A folder nobody may write into, root included (chattr +i when running as root)."""
    if os.geteuid() == 0:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)]).returncode:
            pytest.skip("running as root without chattr +i: no folder is read-only for us")
        try:
            yield
        finally:
            subprocess.run(["chattr", "-i", str(folder)], check=True)
    else:
        folder.chmod(0o555)
        try:
            yield
        finally:
            folder.chmod(0o755)


def test_a_read_only_folder_is_one_line(rec, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    with read_only(ro):
        for name, argv in commands(rec, ro / "x.mcap").items():
            if name != "replay --out the rig":
                refused(argv, capsys, "is not writable")
        refused(["simulate", "torque", "--out", ro / "x.mcap"], capsys, "is not writable")
        refused(["export", rec, "--out-dir", ro / "tables"], capsys, "is not writable")
        refused(["influence", "--out-dir", ro], capsys, "is not writable")


def limited_file_size(limit: int):
    """For a child process: files it writes stop at ``limit`` bytes (EFBIG), as on a full disk."""
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


@pytest.mark.parametrize("argv", [["replay", DEMO, "--out", "res.mcap", "--quiet"],
                                  ["simulate", "torque", "--scenario", SCENARIO, "--out", "sim.mcap"]])
def test_a_disk_that_fills_up_while_writing_is_one_line(tmp_path, argv):
    r = subprocess.run([sys.executable, "-m", "pipeline", *map(str, argv)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300,
                       preexec_fn=limited_file_size(200_000))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("rotorscope: error: ") and "File too large" in last, r.stderr


def test_a_second_replay_into_a_file_being_written_is_refused(rec, tmp_path, capsys):
    from pipeline.paths import open_output
    out = tmp_path / "res.mcap"
    with open_output(out) as f:             # a first replay writing it
        f.write(b"first replay's bytes")
        f.flush()
        refused(["replay", rec, "--out", out], capsys, "another rotorscope is writing this file")
    assert out.read_bytes() == b"first replay's bytes"
    assert main(["replay", str(rec), "--out", str(out), "--quiet"]) == 0   # free again
    rrd = tmp_path / "res.rrd"
    with open_output(rrd):                  # a first replay writing its .rrd
        refused(["replay", rec, "--out", tmp_path / "other.mcap", "--rerun", rrd], capsys,
                "another rotorscope is writing this file")


def test_dev_null_takes_results(rec, capsys):
    assert main(["replay", str(rec), "--out", os.devnull, "--quiet"]) == 0
