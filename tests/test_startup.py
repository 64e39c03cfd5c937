"""Start-up: ``rotorscope --help`` (and each command's) and an option error load none of the heavy
libraries; a replay loads only what its rig's chains need. Imports, not times (speed lives in
the benchmarks)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DEMO = Path(__file__).resolve().parents[1] / "recordings" / "torque_demo.mcap"
CLEARANCE_DEMO = DEMO.with_name("clearance_demo.mcap")

#: what answering ``--help`` must not import
HEAVY = ("numpy", "numba", "scipy", "mcap", "rerun", "matplotlib", "dask", "pipeline.sim")

PROBE = """
import sys
from pipeline.cli import main
code = main(sys.argv[1:])
print("LOADED", " ".join(sorted(m for m in sys.modules if m.split(".")[0] in {"numpy", "numba", "scipy",
      "mcap", "rerun", "matplotlib", "dask", "google"} or m.startswith("pipeline.sim"))))
"""


def loaded(*argv: str) -> set[str]:
    r = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, )
    return set(r.stdout.rsplit("LOADED", 1)[1].split())


@pytest.mark.parametrize("argv", [["--help"], ["replay", "--help"], ["replay", "x.mcap", "--chunk-ms", "nan"],
                                  ["simulate", "torque", "--help"], ["view", "--help"]])
def test_help_and_option_errors_load_no_heavy_library(argv):
    mods = loaded(*argv)
    assert not [m for m in mods if m.split(".")[0] in HEAVY or m.startswith("pipeline.sim")], mods


def test_a_torque_replay_loads_neither_rerun_nor_the_simulators(tmp_path):
    loaded("replay", str(DEMO), "--end", "0.01", "--out", str(tmp_path / "r.mcap"), "--quiet")
    mods = loaded("replay", str(DEMO), "--end", "0.01", "--out", str(tmp_path / "r.mcap"), "--quiet")
    assert "numba" in mods and "mcap" in mods
    assert "scipy.signal" not in mods   # its filter designs were kept (pipeline.designs)
    assert "scipy.linalg" not in mods   # numba asks for it at start-up (pipeline._numba_cache)
    assert "google.protobuf" not in mods   # the descriptor is kept as bytes (pipeline.proto)
    heavy = {m.split(".")[0] for m in mods} & {"rerun", "matplotlib", "dask"}
    assert not heavy and not any(m.startswith("pipeline.sim") for m in mods), mods


def test_a_clearance_replay_imports_neither_scipy_interpolate_nor_optimize(tmp_path):
    argv = ("replay", str(CLEARANCE_DEMO), "--end", "0.01", "--out", str(tmp_path / "r.mcap"), "--quiet")
    loaded(*argv)
    mods = loaded(*argv)
    assert "numba" in mods and "mcap" in mods
    assert not {"scipy.interpolate", "scipy.optimize", "scipy.signal", "scipy.linalg", "google.protobuf"} & mods, \
        sorted(mods)


BLAS_KERNEL = """
import pipeline, numpy as np
from numba import njit
print(njit(lambda a, b: np.dot(a, b))(np.arange(3.0), np.arange(3.0)))
"""


def test_a_kernel_using_blas_still_compiles_after_the_start_up_shortcut():
    r = subprocess.run([sys.executable, "-c", BLAS_KERNEL], capture_output=True, text=True, timeout=300)
    assert r.stdout.strip() == "5.0", r.stderr


def test_a_kept_pchip_is_scipys_bit_for_bit(tmp_path, monkeypatch):
    from scipy.interpolate import PchipInterpolator

    from pipeline.mcap_source import McapSource
    from pipeline.rig import parse_rig
    from stages.clearance.circuit import invert_code
    from stages.clearance.estimate import calibration_inverse

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    (probe,) = parse_rig(McapSource(CLEARANCE_DEMO).rig_text, "rig").probes
    y, blade, gap = probe.calibration.arrays()
    d, k = probe.ld_over_l0, probe.circuit_gain_codes
    dq = invert_code(gap, d, k) - invert_code(blade, d, k)
    order = np.argsort(dq)
    want = PchipInterpolator(dq[order], y[order])
    first = calibration_inverse(probe)                    # made with scipy, and kept
    assert len(list(tmp_path.rglob("*.npy"))) == 1
    second = calibration_inverse(probe)                   # read back
    for got in (first, second):
        assert got.breaks.tobytes() == want.x.tobytes() and got.coefs.tobytes() == want.c.tobytes()


SIGNAL_IN_IMPORT = """
import os, signal, sys, time
sys.path.insert(0, sys.argv[1])
from pipeline.reliability import Interrupted, handle_signals
handle_signals()
try:
    import slow_module
    time.sleep(5)
except Interrupted:
    print("whole" if sys.modules["slow_module"].DONE else "half")
"""


def test_a_signal_during_an_import_is_raised_after_it(tmp_path):
    """Lazy imports run while a user may press Ctrl-C: raised inside the import machinery, the
    interrupt would leave half-made modules that fail later with a traceback."""
    (tmp_path / "slow_module.py").write_text(
        "import os, signal, time\nos.kill(os.getpid(), signal.SIGINT)\ntime.sleep(0.3)\nDONE = True\n")
    r = subprocess.run([sys.executable, "-c", SIGNAL_IN_IMPORT, str(tmp_path)], capture_output=True,
                       text=True, timeout=60)
    assert r.stdout.strip() == "whole", r.stderr


@pytest.mark.parametrize("args", [(2, 4000.0, "highpass", 100_000.0), (4, [50.0, 900.0], "bandpass", 10_000.0)])
def test_a_kept_design_is_scipys_bit_for_bit(tmp_path, monkeypatch, args):
    from scipy import signal

    from pipeline.designs import FOLDER, design

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    order, f, kind, fs = args
    want = signal.butter(order, f, kind, fs=fs, output="sos")
    first = design("butter", order, f, kind, fs=fs, output="sos")     # designed, and kept
    (kept,) = (tmp_path / FOLDER).glob("*.npy")
    second = design("butter", order, f, kind, fs=fs, output="sos")    # read back
    assert first.tobytes() == want.tobytes() and second.tobytes() == want.tobytes()
    kept.write_bytes(b"damaged")
    assert design("butter", order, f, kind, fs=fs, output="sos").tobytes() == want.tobytes()
    assert design("butter", order, f, kind, fs=2 * fs, output="sos").tobytes() != want.tobytes()
    taps = signal.firwin(31, 0.1 * fs, fs=fs, window="hamming")
    assert design("firwin", 31, 0.1 * fs, fs=fs, window="hamming").tobytes() == taps.tobytes()
