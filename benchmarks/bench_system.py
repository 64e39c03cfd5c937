"""Whole-process figures: what ``rotorscope replay`` prints and how long the command takes,
``replay`` start-up (numba cache warm and cold) and peak memory against recording length (it
must not grow: the replay streams, never loads whole)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .timing import Row

ROOT = Path(__file__).resolve().parents[1]
#: separate runs of the command per recording (their range is reported: the host is shared)
PRINTED_RUNS = 5
# VmHWM, not getrusage's ru_maxrss: Linux carries ru_maxrss over from the forking parent
RSS_SCRIPT = """
import sys
from pipeline.replay import replay
replay(sys.argv[1], out=sys.argv[2])
print(next(l.split()[1] for l in open("/proc/self/status") if l.startswith("VmHWM")))
"""


def _cli(*args, env=None) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", *args], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _peak_rss_mb(recording: Path, out: Path) -> float:
    r = subprocess.run([sys.executable, "-c", RSS_SCRIPT, str(recording), str(out)], check=True,
                       capture_output=True, text=True)
    return int(r.stdout.split()[-1]) / 1024


def _printed(recording: Path, out: Path) -> tuple[float, float]:
    """The "× real time" ``rotorscope replay`` prints on stderr, and the command's wall time."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pipeline", "replay", str(recording), "--out", str(out)],
                       check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    return float(re.search(r"\(([0-9.]+)x real time\)\s*$", r.stderr).group(1)), wall


def _printed_notes(tmp: Path) -> list[str]:
    long = tmp / "torque_20s.mcap"
    _cli("simulate", "torque", "--out", str(long), "--duration", "20", "--seed", "13")
    notes = []
    for rec in (ROOT / "recordings" / "torque_demo.mcap", long, ROOT / "recordings" / "clearance_demo.mcap"):
        _printed(rec, tmp / "printed.mcap")            # the cache warm, as on a user's second run
        runs = [_printed(rec, tmp / "printed.mcap") for _ in range(PRINTED_RUNS)]
        x, wall = [r[0] for r in runs], [r[1] for r in runs]
        notes.append(f"`rotorscope replay {rec.name}` prints {min(x):.0f}–{max(x):.0f}× real time "
                     f"({PRINTED_RUNS} runs; the whole command takes {min(wall):.1f}–{max(wall):.1f} s wall)")
    return notes


def run() -> tuple[list[Row], list[str]]:
    notes = []
    tmp = Path(tempfile.mkdtemp(prefix="rotorscope-sys-"))
    notes += _printed_notes(tmp)
    short = tmp / "short.mcap"
    _cli("simulate", "torque", "--out", str(short), "--duration", "0.2", "--seed", "11")
    _cli("replay", str(short), "--out", str(tmp / "warm.mcap"), "--quiet")  # warm the cache
    warm = min(_cli("replay", str(short), "--out", str(tmp / "warm.mcap"), "--quiet") for _ in range(3))
    cold_env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "cold-cache"))
    cold = _cli("replay", str(short), "--out", str(tmp / "cold.mcap"), "--quiet", env=cold_env)
    notes.append(f"`rotorscope replay` start-up on a 0.2 s torque recording: {warm:.2f} s with numba's cache warm, "
                 f"{cold:.2f} s on the first run (kernels compiled, cache empty)")
    for kind, durations in (("torque", (2.0, 8.0)), ("clearance", (0.5, 2.0))):
        rss = []
        for d in durations:
            rec = tmp / f"{kind}_{d}.mcap"
            _cli("simulate", kind, "--out", str(rec), "--duration", str(d), "--seed", "12")
            _peak_rss_mb(rec, tmp / "rss.mcap")  # compile first
            rss.append(_peak_rss_mb(rec, tmp / "rss.mcap"))
        notes.append(f"peak memory of a {kind} replay: {rss[0]:.0f} MB for {durations[0]:g} s of recording, "
                     f"{rss[1]:.0f} MB for {durations[1]:g} s")
    return [], notes
