"""A new user's first hour (issue 18): what misled or stopped them, each fixed and kept fixed.

(--start past the end, --topics typos and --compression's help: test_reliability_options.py;
SIGTERM to --rerun-serve: test_reliability_signals.py; batch replay: test_batch_replay.py.)
"""

import dataclasses
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import pipeline.chains as chains
from _damage import write
from pipeline.cli import main
from pipeline.describe import describe
from pipeline.regress_expect import Move
from pipeline.testing import TORQUE_RIG, stand_in_chains
from rerun_helpers import bench_channels, fake_stages, free_port
from test_follow import bench_logger

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "recordings" / "torque_demo.mcap"


def test_start_off_a_message_boundary_reports_nothing_spurious(tmp_path, capsys):
    assert main(["replay", str(DEMO), "--start", "0.7", "--out", str(tmp_path / "r.mcap"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""                   # no "overlap ... dropped"
    assert all(c["topic"] != "/diagnostics" for c in describe(tmp_path / "r.mcap")["channels"])


@pytest.mark.parametrize("what", ["torque_demo", "clearance_demo"])
def test_results_are_written_in_log_time_order(tmp_path, what):
    """Also where a topic's first message starts before the first one handed to the sink (the
    clearance detector's baseline at 0 after the first extremes at 61 µs)."""
    assert main(["replay", str(ROOT / "recordings" / f"{what}.mcap"), "--out", str(tmp_path / "r.mcap"),
                 "--quiet"]) == 0
    with open(tmp_path / "r.mcap", "rb") as f:
        msgs = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    times = [t for _, t in msgs]
    assert len({topic for topic, _ in msgs}) > 10 and times == sorted(times)


@pytest.mark.parametrize("numpy_simd", ["as found", "baseline"])
@pytest.mark.parametrize("what", ["torque_demo", "clearance_demo"])
def test_re_simulating_a_shipped_recording_gives_the_same_file(tmp_path, what, numpy_simd):
    """The command in the scenario's first line, run again, makes the shipped file byte for byte:
    also with numpy's SIMD paths beyond its baseline switched off, whose float64 functions differ
    from the C library's in the last bit where the CPU has them (AVX-512: another host)."""
    from numpy._core import _multiarray_umath as npcore
    env = dict(os.environ)
    if numpy_simd == "baseline":
        found = [f for f in npcore.__cpu_dispatch__ if npcore.__cpu_features__.get(f)]
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(found)
    (tmp_path / "recordings").mkdir()
    scenario = ROOT / "recordings" / f"{what}.scenario.toml"
    shutil.copy(scenario, tmp_path / "recordings")
    first = scenario.read_text().splitlines()[0]
    args = first[first.index("rotorscope simulate"):].strip("`").split()[1:]
    assert args[:2] == ["simulate", what.split("_")[0]]
    r = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "recordings" / f"{what}.mcap").read_bytes() == (ROOT / "recordings" / f"{what}.mcap").read_bytes()


def test_info_counts_every_message_and_times_event_topics(tmp_path, monkeypatch):
    monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
    x = np.random.default_rng(0).standard_normal(6000)
    write(tmp_path / "gap.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (1000.0, x)}, rig_text=TORQUE_RIG,
          rates={"/tach1/raw": {4: 500.0}})        # one message at another rate: rate_change + gap
    assert main(["replay", str(tmp_path / "gap.mcap"), "--out", str(tmp_path / "r.mcap"), "--quiet"]) == 0
    rows = {c["topic"]: c for c in describe(tmp_path / "r.mcap")["channels"]}
    with open(tmp_path / "r.mcap", "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages(topics=["/diagnostics"]))
    assert n >= 2 and rows["/diagnostics"]["messages"] == n
    truth = {c["topic"]: c for c in describe(ROOT / "recordings" / "clearance_demo.mcap")["channels"]}
    assert truth["/truth/ecs1/passages"]["duration_s"] == pytest.approx(1.0, abs=0.01)


def test_simulate_and_calibrate_say_what_they_wrote(tmp_path, monkeypatch, capsys):
    assert main(["simulate", "torque", "--duration", "0.2", "--out", str(tmp_path / "s.mcap")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("simulate torque: 0.2 s at 100000 Hz into ")
    assert err[-1].startswith(f"{tmp_path / 's.mcap'}: 0.200 s of recording, 7 channels")
    torque, clearance = chains.spec("torque"), chains.spec("clearance")
    fake = dataclasses.replace(clearance, calibrate=lambda probe, rec, opts: ({"blades": 9}, "probe ecs1: 3 set-points"))
    monkeypatch.setattr(chains, "registered", lambda: (torque, fake))
    probe = ('[[clearance.probe]]\nname = "ecs1"\ntopic = "/tach1/raw"\nblades = 8\n'
             'circuit_gain_codes = 50000.0\nld_over_l0 = 0.0187\n')
    (tmp_path / "rig.toml").write_text(TORQUE_RIG + probe)
    assert main(["calibrate", "clearance", str(tmp_path / "s.mcap"), "--rig", str(tmp_path / "rig.toml"),
                 "--out", str(tmp_path / "new.toml")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "calibrate clearance: [1/1] measuring from s.mcap"
    assert err[1] == f"{tmp_path / 'new.toml'}: probe ecs1: 3 set-points"
    assert err[2].startswith(f"{tmp_path / 'new.toml'}: written")


def test_regress_shows_progress_and_says_what_nan_means(tmp_path, monkeypatch, capsys):
    from test_regress import make_recording, stand_in_chain
    monkeypatch.setattr(chains, "registered", stand_in_chain())
    (tmp_path / "rec").mkdir()
    for name in ("a", "b"):
        make_recording(tmp_path / "rec" / f"{name}.mcap")
    assert main(["regress", "--update", str(tmp_path / "rec")]) == 0
    err = capsys.readouterr().err
    assert "regress: [1/2] " in err and "regress: [2/2] " in err
    m = Move("a.mcap", "/torque/twist", "trace[3]", float("nan"), 0.25, float("nan"))
    assert m.describe() == "a.mcap: /torque/twist: trace[3] changed: nan -> 0.25 (nan: no finite value)"


def test_follow_progress_counts_what_was_read(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
    path = tmp_path / "live.mcap"
    writer = bench_logger(path, bench_channels(0.6), delay_s=0.1)
    assert main(["replay", str(path), "--follow", "--follow-timeout", "5", "--out", str(tmp_path / "r.mcap")]) == 0
    writer.join()
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("replay live.mcap:")]
    assert lines and all("s read" in ln and "%" not in ln for ln in lines)
    assert float(lines[-1].split(":")[1].split("s read")[0]) == pytest.approx(0.6, abs=0.06)


def test_an_unreachable_dask_scheduler_fails_at_once(monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")
    made = []
    monkeypatch.setattr(distributed, "Client", lambda *a, **kw: made.append(a))
    port = free_port()                                       # nothing listens there
    assert main(["regress", "--dask", f"tcp://127.0.0.1:{port}", str(ROOT / "recordings")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rotorscope: error: --dask tcp://127.0.0.1:{port}: cannot reach the scheduler "
                   "(Connection refused)"]
    assert made == []                                        # no 30 s client timeout


def test_view_serves_an_rrd_on_this_machine_only(tmp_path):
    assert main(["replay", str(DEMO), "--out", str(tmp_path / "r.mcap"), "--rerun", str(tmp_path / "t.rrd"),
                 "--quiet"]) == 0
    grpc, web = free_port(), free_port()
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "view", str(tmp_path / "t.rrd"), "--port",
                          str(grpc), "--web-port", str(web)], stderr=subprocess.PIPE, text=True)
    try:
        line = p.stderr.readline()
        assert line.startswith(f"rerun web viewer: http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}")
        out = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout if shutil.which("ss") else ""
        bound = [ln.split()[3] for ln in out.splitlines() if ln.split()[3].endswith((f":{grpc}", f":{web}"))]
        assert not out or sorted(bound) == sorted([f"127.0.0.1:{grpc}", f"127.0.0.1:{web}"])
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(30)
        p.stderr.close()
    assert p.returncode in (0, 143)
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", web)) != 0
