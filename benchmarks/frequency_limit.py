"""How close the torque chain's frequency comes to what the signal allows:
``python -m benchmarks.frequency_limit [--bench a|b] [--count N] [--first SEED]``.

With 1-3 % damping the torsional line is a noise-driven resonance: over a memory T its centre
is only known to about sqrt(ζ·ω̃/(2T)) (ζ·ω̃ the line's half-width), so the median error of one
2.2 s run is itself a random number. This scores, over ``count`` realisations of one test bench
(its scenario, ``recordings/scenarios/torque_bench_*.toml``, with seeds from ``first`` on):

- the chain, run on the recording as ``replay`` runs it;
- an ideal reading given what no chain has: the simulator's noise-free twist (so no sensor, no
  separation, no noise) and the true frequency, on which its band (±30 %) is centred, so it
  needs no search. It is the power-weighted instantaneous frequency arg⟨y·y*₋₁⟩ of the
  band-passed twist, averaged with that of the twist rate (the twist's spectrum leans towards
  the low side of the line, its rate's to the high side), smoothed over each of ``MEMORIES``.

Each is held to the test targets of issue 4 (median |error| after 0.5 s and during the
stiffness fall, stiffness; the chain also torque). The table says how many realisations each
meets, and how the test bench's own seed scores (docs/torque.md, "How close to the limit").
"""

from __future__ import annotations

import argparse
import math
import tempfile
import tomllib
import warnings
from multiprocessing import Pool
from pathlib import Path

import numpy as np
from scipy import signal

from pipeline import Pipeline
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.torque import scenario_from_dict, simulate
from stages.torque.chain import build
from stages.torque.settings import TrackerSettings

SCENARIOS = Path(__file__).resolve().parent.parent / "recordings" / "scenarios"
MEMORIES = (0.05, 0.07, 0.1, 0.15, 0.2, 0.3)
CHAIN_MEMORY = TrackerSettings().frequency_s
OUT_RATE = 1000.0
AFTER, RAMP = slice(500, None), slice(1000, 1600)  # output samples: after 0.5 s, the stiffness fall


def bench(name: str) -> dict:
    """A test bench's scenario (``a`` or ``b``) as a dict."""
    return tomllib.loads((SCENARIOS / f"torque_bench_{name}.toml").read_text(encoding="utf-8"))


def ideal_frequency(x: np.ndarray, rate_hz: float, centre_hz: float, memory_s: float) -> np.ndarray:
    """Power-weighted instantaneous frequency of ``x`` in a ±30 % band around ``centre_hz``."""
    x = signal.sosfilt(signal.butter(2, (0.5 * centre_hz, 2.0 * centre_hz), "bandpass", fs=rate_hz,
                                     output="sos"), x - x[0])
    t = np.arange(len(x)) / rate_hz
    y = signal.sosfilt(signal.butter(4, 0.3 * centre_hz, fs=rate_hz, output="sos"),
                       x * np.exp(-2j * math.pi * centre_hz * t))
    lag = np.concatenate(([0j], y[1:] * np.conj(y[:-1])))
    a = 1.0 - math.exp(-1.0 / (memory_s * rate_hz))
    return centre_hz + np.angle(signal.lfilter([a], [1.0, a - 1.0], lag)) * rate_hz / (2 * math.pi)


def _medians(e: np.ndarray) -> list[float]:
    """Median |e| after 0.5 s and in the ramp, and the stiffness's ((1 + e)² − 1) after 0.5 s."""
    with warnings.catch_warnings():  # no valid sample in a window: NaN, which meets no target
        warnings.simplefilter("ignore", RuntimeWarning)
        return [float(np.nanmedian(np.abs(e[AFTER]))), float(np.nanmedian(np.abs(e[RAMP]))),
                float(np.nanmedian(np.abs((1.0 + e[AFTER]) ** 2 - 1.0)))]


def realisation(job: tuple[dict, int]) -> tuple[list[float], list[list[float]]]:
    """One realisation: the chain's (f, f in ramp, stiffness, torque) medians, and the ideal's
    (f, f in ramp, stiffness) at each of MEMORIES."""
    scenario, seed = job
    s = scenario_from_dict(dict(scenario, seed=seed))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        simulate(s, path)
        src = McapSource(path, chunk_ms=50)
        rig, items = parse_rig(src.rig_text), list(src)
    truth = collect(i for i in items if i.signal.startswith("/truth/"))
    pipe = Pipeline(build(rig.torque))
    out = [o for i in items if not i.signal.startswith("/truth/") for o in pipe.push(i)]
    d = collect(out + pipe.finish())
    rate = s.truth_rate_hz
    decim = int(round(rate / OUT_RATE))
    t = {k.rsplit("/", 1)[-1]: v[::decim][: len(d["/torque/twist"])] for k, v in truth.items()}
    e = {k: d[f"/torque/{k}"] / t[k] - 1.0 for k in ("frequency", "torque")}
    chain = _medians(e["frequency"]) + [float(np.nanmedian(np.abs(e["torque"][AFTER])))]
    tw, f0, f_true = truth["/truth/twist"], s.natural_frequency_hz, truth["/truth/frequency"]
    ideal = []
    for memory in MEMORIES:
        f = 0.5 * (ideal_frequency(tw, rate, f0, memory)
                   + ideal_frequency(np.gradient(tw) * rate, rate, f0, memory))
        ideal.append(_medians((f / f_true - 1.0)[::decim]))
    return chain, ideal


def meets(row) -> bool:
    """The targets: frequency within 1 % after 0.5 s and during the ramp, stiffness (and torque) 2 %."""
    return row[0] < 0.01 and row[1] < 0.01 and all(r < 0.02 for r in row[2:])


def score(name: str, seeds: list[int], processes: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The chain's and the ideal's rows over realisations ``seeds`` of bench ``name``:
    arrays (realisation, 4) and (realisation, memory, 3)."""
    scenario = bench(name)
    jobs = [(scenario, s) for s in seeds]
    if processes > 1:
        with Pool(processes) as pool:
            rows = pool.map(realisation, jobs)
    else:
        rows = [realisation(j) for j in jobs]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.frequency_limit", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bench", choices=("a", "b"), default="b")
    p.add_argument("--count", type=int, default=60, help="realisations (default 60)")
    p.add_argument("--first", type=int, default=2000, help="first seed (default 2000)")
    a = p.parse_args(argv)
    own = bench(a.bench)["seed"]
    chain, ideal = score(a.bench, [own] + list(range(a.first, a.first + a.count)))
    pct = lambda x: f"{100 * x:.2f} %"
    print(f"bench {a.bench.upper()}, {a.count} realisations (seeds {a.first}-{a.first + a.count - 1});"
          f" medians over realisations; the last column is the test bench itself (seed {own})")
    print("| reading | memory | f after 0.5 s | f in the ramp | stiffness | meeting every target"
          f" | seed {own}: f, ramp |")
    print("|---|---|---|---|---|---|---|")
    rows = [("chain", f"{CHAIN_MEMORY} s", chain)]
    rows += [("ideal", f"{m} s", ideal[:, k]) for k, m in enumerate(MEMORIES)]
    for what, memory, r in rows:
        others = r[1:]
        ok = sum(meets(x) for x in others)
        print(f"| {what} | {memory} | {pct(np.median(others[:, 0]))} | {pct(np.median(others[:, 1]))} "
              f"| {pct(np.median(others[:, 2]))} | {ok}/{len(others)} ({100 * ok / len(others):.0f} %) "
              f"| {pct(r[0, 0])}, {pct(r[0, 1])}{'' if meets(r[0]) else ' (misses)'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
