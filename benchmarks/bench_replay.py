"""Whole-replay figures (issue 17): what a user waits for, ``rotorscope replay`` as a command.

- speed: the slope between a full replay of a long recording and one of its first 2 s (so that
  start-up and the first kernel loads cancel), every intermediate written to MCAP, medians of
  interleaved runs, single-threaded (``--threads 1``) and pipelined (the default);
- ``--rerun FILE.rrd``: what it adds to the same slope and, steadier, to whole replays run in
  one process, and what rerun's SDK alone costs for the rows such a replay sends;
- peak memory (VmHWM) of a replay of the first 2 s and of the whole recording;
- start-up: ``python -X importtime`` of ``rotorscope --help``, the wall time of ``--help`` and
  of a replay of 0.01 s of each recording, numba's cache warm;
- where the pipelined replay's time goes: CPU of the chains' thread, of the reading thread and
  of the writing thread (in-process, ``time.thread_time``), the floor it sets on a 2-core machine.

Each figure says the host's load average when it was taken (the machine is shared).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .timing import Row

#: long recordings, as the issue's figures: (kind, seconds, seed)
RECORDINGS = (("torque", 40.0, 13), ("clearance", 12.0, 13))
#: the short replay whose time is subtracted (start-up, first kernel loads)
HEAD_S = 2.0
#: interleaved rounds per figure (their median is reported)
ROUNDS = 3
#: wall-time runs of the start-up commands (median)
STARTUP_RUNS = 5
#: the imports whose cumulative time the start-up figures name
HEAVY = ("numpy", "numba", "scipy.linalg", "scipy.signal", "scipy.interpolate", "mcap", "rerun",
         "stages.torque.chain", "stages.clearance.chain")
RSS_SCRIPT = """
import sys
from pipeline.replay import replay
replay(sys.argv[1], out=sys.argv[2], end_s=float(sys.argv[3]) if sys.argv[3] != "-" else None)
print(next(l.split()[1] for l in open("/proc/self/status") if l.startswith("VmHWM")))
"""
CPU_SCRIPT = """
import resource, sys, time
import pipeline.threads as T
from pipeline.replay import replay
used = {"read": 0.0, "write": 0.0}   # CPU of the reading and the writing threads, at their end
def timed(cls, name):
    run = cls._run
    def _run(self):
        try:
            run(self)
        finally:
            used[name] += time.thread_time()
    cls._run = _run
timed(T.ReadAhead, "read"), timed(T.WriterThread, "write")
replay(sys.argv[1], out=sys.argv[2], threads=int(sys.argv[3]), end_s=float(sys.argv[4]))
used.update(read=0.0, write=0.0)
t0, p0 = time.thread_time(), resource.getrusage(resource.RUSAGE_SELF)
w0 = time.perf_counter()
s = replay(sys.argv[1], out=sys.argv[2], threads=int(sys.argv[3]))
p1 = resource.getrusage(resource.RUSAGE_SELF)
main = time.thread_time() - t0
total = (p1.ru_utime + p1.ru_stime) - (p0.ru_utime + p0.ru_stime)
print(s.recording_s, main, used["read"], used["write"], total, time.perf_counter() - w0)
"""

AB_SCRIPT = """
import statistics, sys, time
from pipeline.replay import replay
walls = {1: [], 2: []}
for t in walls:
    replay(sys.argv[1], out=sys.argv[2], threads=t, end_s=1.0)
for _ in range(int(sys.argv[3])):
    for t in walls:
        t0 = time.perf_counter()
        s = replay(sys.argv[1], out=sys.argv[2], threads=t)
        walls[t].append(time.perf_counter() - t0)
print(s.recording_s, *(statistics.median(w) for w in walls.values()))
"""

RERUN_AB_SCRIPT = """
import statistics, sys, time
from pipeline.cli import main
rec, tmp, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
variants = {"plain": [], "rerun": ["--rerun", tmp + "/ab.rrd"]}
def run(extra):
    t0 = time.perf_counter()
    try:
        main(["replay", rec, "--out", tmp + "/ab.mcap", "--quiet", *extra])
    except SystemExit:
        pass
    return time.perf_counter() - t0
for extra in variants.values():
    run([*extra, "--end", "1"])
walls = {k: [] for k in variants}
for _ in range(rounds):
    for k, extra in variants.items():
        walls[k].append(run(extra))
print(*(statistics.median(w) for w in walls.values()))
"""

RERUN_FLOOR_SCRIPT = """
import resource, statistics, sys, time
from pathlib import Path
from pipeline.plan import plan_replay
from pipeline.replay import replay
from pipeline.rerun_sink import RerunSink
from pipeline.rerun_viewer import RerunTargets, open_recording
rec, tmp, rounds = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
plan = plan_replay(rec)
def rrd(name):
    return open_recording(RerunTargets(save=tmp / name))[0]
def plain():
    u0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    replay(plan, out=tmp / "plain.mcap")
    u1 = resource.getrusage(resource.RUSAGE_SELF)
    return time.perf_counter() - t0, u1.ru_utime + u1.ru_stime - u0.ru_utime - u0.ru_stime
plain()
walls, plain_cpu = zip(*[plain() for _ in range(rounds)])
sink = RerunSink(rrd("capture.rrd"), plan=plan)
sends, send = [], sink.rec.send_columns
def kept(entity, indexes, columns):
    sends.append((entity, indexes, columns))
    return send(entity, indexes=indexes, columns=columns)
sink.rec.send_columns = kept
replay(plan, out=tmp / "capture.mcap", raw_sinks=[sink], threads=1)
rows = sum(len(ix[0].ns) for _, ix, _ in sends)
cpu, wall = [], []
for _ in range(rounds):
    r = rrd("floor.rrd")
    u0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    for entity, ix, cols in sends:
        r.send_columns(entity, indexes=ix, columns=cols)
    r.flush(timeout_sec=60.0)
    r.disconnect()
    u1 = resource.getrusage(resource.RUSAGE_SELF)
    wall.append(time.perf_counter() - t0)
    cpu.append(u1.ru_utime + u1.ru_stime - u0.ru_utime - u0.ru_stime)
print(plan.duration_s, statistics.median(walls), statistics.median(plain_cpu), rows, len(sends),
      statistics.median(cpu), statistics.median(wall))
"""


def load() -> str:
    return "load " + " ".join(open("/proc/loadavg").read().split()[:3])


def _run(*args: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", *args], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _replay(rec: Path, out: Path, *extra: str) -> float:
    return _run("replay", str(rec), "--out", str(out), "--quiet", *extra)


def slopes(rec: Path, duration_s: float, tmp: Path, variants: dict[str, list[str]]) -> dict[str, float]:
    """Median seconds of wall time per second of recording beyond the first ``HEAD_S``, per
    variant (its extra options), the variants' runs interleaved."""
    runs: dict[str, list[float]] = {k: [] for k in variants}
    for k, extra in variants.items():   # warm numba's cache and the page cache
        _replay(rec, tmp / "warm.mcap", "--end", str(HEAD_S), *extra)
    for _ in range(ROUNDS):
        for k, extra in variants.items():
            head = _replay(rec, tmp / "head.mcap", "--end", str(HEAD_S), *extra)
            full = _replay(rec, tmp / "full.mcap", *extra)
            runs[k].append((full - head) / (duration_s - HEAD_S))
    return {k: statistics.median(v) for k, v in runs.items()}


def _peak_mb(rec: Path, out: Path, end_s: float | None) -> float:
    r = subprocess.run([sys.executable, "-c", RSS_SCRIPT, str(rec), str(out), "-" if end_s is None else str(end_s)],
                       check=True, capture_output=True, text=True)
    return int(r.stdout.split()[-1]) / 1024


def _cpu_split(rec: Path, out: Path) -> str:
    r = subprocess.run([sys.executable, "-c", CPU_SCRIPT, str(rec), str(out), "2", str(HEAD_S)],
                       check=True, capture_output=True, text=True)
    rec_s, main, read, write, total, wall = map(float, r.stdout.split())
    return (f"pipelined, in-process: the chains' thread {main:.2f} s CPU, the reading thread "
            f"{read:.2f} s, the writing thread {write:.2f} s, wall {wall:.2f} s for {rec_s:g} s of "
            f"recording: on 2 free cores at most {rec_s / max(main, read, write, total / 2):.0f}x "
            f"real time (single thread: {rec_s / total:.0f}x) [{load()}]")


def _rerun_in_process(rec: Path, tmp: Path) -> str:
    """What ``--rerun FILE.rrd`` adds to a whole pipelined replay, the command's own code run in
    one process (no start-up), plain and with rerun interleaved: steadier than the slope."""
    n = 2 * ROUNDS + 1
    r = subprocess.run([sys.executable, "-c", RERUN_AB_SCRIPT, str(rec), str(tmp), str(n)],
                       check=True, capture_output=True, text=True)
    plain, rerun = map(float, r.stdout.split())
    return (f"in-process, medians of {n} interleaved: --rerun FILE.rrd adds {100 * (rerun / plain - 1):.0f} % "
            f"({plain:.2f} -> {rerun:.2f} s) [{load()}]")


def _rerun_floor(rec: Path, tmp: Path) -> str:
    """What rerun's SDK alone costs for the rows a ``--rerun FILE.rrd`` replay sends: the sink's
    ``send_columns`` calls of one replay kept, then made again (the same entities, batches and
    arrays) into a fresh .rrd with nothing else running; beside a plain pipelined replay's wall
    in the same process. The floor of what ``--rerun`` adds, whatever the sink itself costs."""
    r = subprocess.run([sys.executable, "-c", RERUN_FLOOR_SCRIPT, str(rec), str(tmp), str(ROUNDS)],
                       check=True, capture_output=True, text=True)
    rec_s, plain, plain_cpu, rows, calls, cpu, wall = map(float, r.stdout.split())
    idle = max(0.0, 2 * plain - plain_cpu)   # core time a plain replay leaves on 2 cores
    return (f"rerun's sends alone (the {rows / 1e6:.2f} M rows in {calls:.0f} `send_columns` of one "
            f"--rerun replay, made again into a fresh .rrd): {cpu:.2f} s CPU ({1e9 * cpu / rows:.0f} ns "
            f"a row), {wall:.2f} s wall = +{100 * wall / plain:.0f} % of a plain pipelined replay "
            f"({plain:.2f} s wall, {plain_cpu:.2f} s CPU for {rec_s:g} s, medians of {ROUNDS}); fitted "
            f"into the {idle:.2f} s of core time that replay leaves idle on 2 cores, rerun alone "
            f"would still add +{100 * max(0.0, cpu - idle) / 2 / plain:.0f} % [{load()}]")


def _imports(*args: str) -> dict[str, float]:
    """Seconds of ``python -X importtime -m pipeline ARGS``: ``total`` (top-level imports) and
    the cumulative time of each module of ``HEAVY`` imported."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "pipeline", *args],
                       capture_output=True, text=True, check=True)
    out = {"total": 0.0}
    for line in r.stderr.splitlines():
        parts = line.split("|")
        if not (line.startswith("import time:") and len(parts) == 3 and parts[1].strip().isdigit()):
            continue
        name, cumulative = parts[2].strip(), int(parts[1]) / 1e6
        if not parts[2].startswith("  "):
            out["total"] += cumulative
        if name in HEAVY:
            out[name] = cumulative
    return out


def _in_process(rec: Path, out: Path) -> str:
    """Whole replays in one process (no start-up), ``--threads 1`` and 2 interleaved: steadier
    on a shared host than the slope between two commands."""
    r = subprocess.run([sys.executable, "-c", AB_SCRIPT, str(rec), str(out), str(2 * ROUNDS - 1)],
                       check=True, capture_output=True, text=True)
    rec_s, one, two = map(float, r.stdout.split())
    return (f"in-process, medians of {2 * ROUNDS - 1} interleaved: {rec_s / one:.0f}x real time with "
            f"--threads 1, {rec_s / two:.0f}x pipelined [{load()}]")


def startup_notes(tmp: Path, recs: dict[str, Path]) -> list[str]:
    """``--help`` and a replay of 0.01 s of each recording: wall time and what it imports."""
    helps = [_run("--help") for _ in range(STARTUP_RUNS)]
    notes = [f"start-up: `python -X importtime -m pipeline --help` imports for "
             f"{_imports('--help')['total']:.2f} s; `python -m pipeline --help` "
             f"{statistics.median(helps):.2f} s wall (median of {STARTUP_RUNS}) [{load()}]"]
    for kind, rec in recs.items():
        short = ["replay", str(rec), "--out", str(tmp / "s.mcap"), "--quiet", "--end", "0.01"]
        _run(*short)   # the cache warm
        shorts = [_run(*short) for _ in range(STARTUP_RUNS)]
        imports = _imports(*short)
        notes.append(f"start-up, {kind}: a replay of 0.01 s {statistics.median(shorts):.2f} s wall "
                     f"(median of {STARTUP_RUNS}, numba's cache warm); it imports for "
                     f"{imports.pop('total'):.2f} s, of which "
                     + ", ".join(f"{k} {v:.2f} s" for k, v in imports.items()) + f" [{load()}]")
    return notes


def run() -> tuple[list[Row], list[str]]:
    tmp = Path(tempfile.mkdtemp(prefix="rotorscope-replay-"))
    notes = [f"{os.cpu_count()} cores; whole `replay --quiet`, every intermediate to MCAP; speed = "
             f"(T - {HEAD_S:g} s) / (wall(T) - wall(first {HEAD_S:g} s)), medians of {ROUNDS} interleaved"]
    recs = {}
    for kind, dur, seed in RECORDINGS:
        rec = recs[kind] = tmp / f"{kind}_{dur:g}s.mcap"
        _run("simulate", kind, "--out", str(rec), "--duration", str(dur), "--seed", str(seed))
    notes += startup_notes(tmp, recs)
    for kind, dur, _ in RECORDINGS:
        rec = recs[kind]
        s = slopes(rec, dur, tmp, {"1 thread": ["--threads", "1"], "pipelined": [],
                                   "pipelined + --rerun": ["--rerun", str(tmp / "r.rrd")]})
        x = {k: 1 / v for k, v in s.items()}
        notes.append(f"{kind} ({dur:g} s): {x['1 thread']:.0f}x real time with --threads 1, "
                     f"{x['pipelined']:.0f}x pipelined; --rerun FILE.rrd adds "
                     f"{100 * (s['pipelined + --rerun'] / s['pipelined'] - 1):.0f} % [{load()}]")
        notes.append(f"{kind}: " + _rerun_in_process(rec, tmp))
        notes.append(f"{kind}: " + _rerun_floor(rec, tmp))
        notes.append(f"{kind}: " + _in_process(rec, tmp / "ab.mcap"))
        notes.append(f"{kind}: " + _cpu_split(rec, tmp / "cpu.mcap"))
        head, full = _peak_mb(rec, tmp / "m.mcap", HEAD_S), _peak_mb(rec, tmp / "m.mcap", None)
        notes.append(f"{kind}: peak memory {head:.0f} MB replaying {HEAD_S:g} s, {full:.0f} MB "
                     f"replaying {dur:g} s (+{full - head:.1f} MB) [{load()}]")
    return [], notes
