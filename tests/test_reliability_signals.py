"""Signals at bad moments (issue 19, items 10 and 11; issue 18, --rerun-serve): SIGTERM finishes
the results as SIGINT does, a signal just after the results file is created leaves a finished
file, a signal during start-up is one line (no traceback), a SIGKILL before the first second
leaves a file that says what it is, and the rerun server never outlives the replay. (SIGTERM
in the middle of a replay: test_reliability_cli.py, beside SIGINT.)"""

import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from _damage import write
from pipeline.mcap_source import McapSource
from pipeline.testing import TORQUE_RIG
from test_reliability_cli import ROOT

DEMO = ROOT / "recordings" / "torque_demo.mcap"

RUNNER = """
import os, signal, sys, time
from scipy.signal import butter
import pipeline.chains as C
import pipeline.mcap_sink as S
from pipeline.testing import stand_in_chains
from stages.iir import SosFilter

sos = butter(2, 0.1, output="sos")
C.registered = stand_in_chains(lambda chain, section: [SosFilter("/tach1/raw", "/f1", sos),
                                                        SosFilter("/tach2/raw", "/f2", sos)])
init = S.McapSink.__init__

def hooked(self, *a, **kw):      # the signal arrives just after the results file is created
    init(self, *a, **kw)
    os.kill(os.getpid(), getattr(signal, os.environ["HOOK_SIGNAL"]))
    time.sleep(0.5)

S.McapSink.__init__ = hooked
from pipeline.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture
def rec(tmp_path):
    x = np.random.default_rng(5).standard_normal(20_000)
    write(tmp_path / "rec.mcap", {"/tach1/raw": (2000.0, x), "/tach2/raw": (2000.0, x)}, rig_text=TORQUE_RIG)
    (tmp_path / "runner.py").write_text(textwrap.dedent(RUNNER))
    return tmp_path / "rec.mcap"


def run_hooked(tmp_path, rec, sig: str):
    import os
    return subprocess.run([sys.executable, str(tmp_path / "runner.py"), "replay", str(rec), "--out",
                           str(tmp_path / "res.mcap"), "--quiet"], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "HOOK_SIGNAL": sig})


def finished(path) -> bool:
    with open(path, "rb") as f:
        return make_reader(f).get_summary() is not None


@pytest.mark.parametrize("sig, status, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_a_signal_just_after_the_results_file_is_created_leaves_it_finished(tmp_path, rec, sig, status, word):
    r = run_hooked(tmp_path, rec, sig)
    assert r.returncode == status, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        f"rotorscope: {word}: {tmp_path / 'res.mcap'} is finished and complete up to 0.000 s of recording"]
    assert finished(tmp_path / "res.mcap")


def test_sigkill_before_the_first_second_leaves_a_file_that_says_what_it_is(tmp_path, rec):
    r = run_hooked(tmp_path, rec, "SIGKILL")
    assert r.returncode == -signal.SIGKILL
    src = McapSource(tmp_path / "res.mcap")                 # header, rig and metadata are on disk
    assert src.rig_text == TORQUE_RIG and "replay" in src.metadata["rotorscope"]["command"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_start_up_is_one_line_and_leaves_no_unfinished_file(tmp_path, sig):
    """Whenever it comes (imports, planning, the first chunks, the end), one line and no traceback:
    the replay either finished (0) or stopped with its results finished."""
    for delay in (0.3, 0.5, 0.8, 1.2, 2.0):
        out = tmp_path / "res.mcap"
        out.unlink(missing_ok=True)
        p = subprocess.Popen([sys.executable, "-m", "pipeline", "replay", str(DEMO), "--out", str(out),
                              "--quiet"], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        assert "Traceback" not in err and len(err.strip().splitlines()) <= 1, (delay, err)
        assert not out.exists() or finished(out), delay
        # 0: it had finished; -sig: it had finished and the interpreter was exiting
        assert p.returncode in (0, 128 + sig) or (p.returncode == -sig and finished(out)), (delay, err)
        print(f"signal {sig} at {delay} s: exit {p.returncode} {err.strip()}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_the_rerun_server_never_outlives_the_replay(tmp_path, rec, sig):
    ports = [free_port(), free_port()]
    (tmp_path / "serve.py").write_text(textwrap.dedent(RUNNER).replace(
        "S.McapSink.__init__ = hooked", ""))
    p = subprocess.Popen([sys.executable, str(tmp_path / "serve.py"), "replay", str(rec), "--out",
                          str(tmp_path / "res.mcap"), "--quiet", "--rerun-serve", "--rerun-port",
                          str(ports[0]), "--rerun-web-port", str(ports[1])],
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    for line in p.stderr:                                    # until it serves the whole replay
        if "serving at" in line or time.monotonic() > deadline:
            break
    assert all(listening(q) for q in ports)
    p.send_signal(sig)
    p.wait(30)
    p.stderr.close()
    deadline = time.monotonic() + 15
    while any(listening(q) for q in ports) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(listening(q) for q in ports), "the rerun server still holds its ports"
    if sig == signal.SIGTERM:   # 0: serving ended as asked; 143: the signal came a moment earlier
        assert p.returncode in (0, 143)
