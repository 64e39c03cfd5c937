"""The torque chain over the realisation families of issue 14, scored against the truth:
``python -m benchmarks.torque_families [--family emf|phase|low ...] [--set tuning|held-out]
[--plain] [--count N]``.

A family (``recordings/scenarios/torque_family_*.toml``) draws one bench per seed; each
realisation is simulated (2.5 s), replayed through the chain as ``rotorscope replay`` runs it
(``--plain``: through the offline scipy script of ``benchmarks/torque_offline.py`` instead), and
scored by :func:`score`. The table prints, per family, medians over the realisations of each
realisation's medians (docs/torque.md, "Measured accuracy").
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from pipeline import Pipeline
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.torque import family_scenario, simulate
from stages.torque.chain import build

SCENARIOS = Path(__file__).resolve().parent.parent / "recordings" / "scenarios"
FAMILIES = ("emf", "phase", "low")
#: per family: the tuning seeds (looked at while choosing; the second range was the first
#: held-out set, looked at and moved here) and the held-out ones (tests only);
#: recordings/scenarios/README.md lists the same
SEEDS = {"emf": ([*range(3000, 3060), *range(5000, 5040)], range(5300, 5340)),
         "phase": ([*range(3100, 3160), *range(5100, 5140)], range(5400, 5440)),
         "low": ([*range(3200, 3260), *range(5200, 5240)], range(5500, 5540))}
OUT_RATE = 1000.0
AFTER_S, TWIST_AFTER_S, ACQUIRE_S = 0.5, 0.3, 0.3   # scored from; the acquisition instant
ACQUIRED_WITHIN = 0.02                             # |frequency error| at ACQUIRE_S
#: the columns of a realisation's row
COLUMNS = ("frequency", "lean", "stiffness", "torque", "twist", "valid", "f_at_0.3s",
           "frequency_causal", "lean_causal", "twist_causal")


def family_path(name: str) -> Path:
    return SCENARIOS / f"torque_family_{name}.toml"


def run_chain(path: Path) -> tuple[dict, dict]:
    """The chain's outputs and the truth of a recording, one array per topic."""
    src = McapSource(path, chunk_ms=100)
    rig, items = parse_rig(src.rig_text), list(src)
    truth = collect(i for i in items if i.signal.startswith("/truth/"))
    pipe = Pipeline(build(rig.torque))
    out = [o for i in items if not i.signal.startswith("/truth/") for o in pipe.push(i)]
    return collect(out + pipe.finish()), truth


def _median(x: np.ndarray) -> float:
    with warnings.catch_warnings():  # nothing valid: NaN, which meets no limit
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmedian(x))


def score(d: dict, truth: dict, truth_rate_hz: float) -> list[float]:
    """One realisation's row (:data:`COLUMNS`): median |relative error| of the frequency after
    0.5 s, its median signed error (lean), stiffness and torque after 0.5 s, twist after 0.3 s,
    the share of valid torque after 0.5 s, the causal reading's |frequency error| at 0.3 s (the
    acquisition; inf: not valid then), and the causal reading's frequency, lean and twist where
    the chain has one (else NaN)."""
    decim = int(round(truth_rate_hz / OUT_RATE))
    n = len(d["/torque/frequency"])
    t = {k.rsplit("/", 1)[-1]: v[::decim][:n] for k, v in truth.items()}
    after, tw_after = int(AFTER_S * OUT_RATE), int(TWIST_AFTER_S * OUT_RATE)
    e = {k: d[f"/torque/{k}"] / t[k][:len(d[f"/torque/{k}"])] - 1.0
         for k in ("frequency", "stiffness", "torque", "twist")}
    causal = {k: d.get(f"/torque/causal/{k}") for k in ("frequency", "twist")}
    ec = {k: (v / t[k][:len(v)] - 1.0 if v is not None else np.full(n, np.nan)) for k, v in causal.items()}
    at = int(ACQUIRE_S * OUT_RATE)
    valid = d["/torque/valid"][after:] == 0
    return [_median(np.abs(e["frequency"][after:])), _median(e["frequency"][after:]),
            _median(np.abs(e["stiffness"][after:])), _median(np.abs(e["torque"][after:])),
            _median(np.abs(e["twist"][tw_after:])), float(valid.mean()),
            float(abs(ec["frequency"][at])) if at < n and np.isfinite(ec["frequency"][at]) else np.inf,
            _median(np.abs(ec["frequency"][after:])), _median(ec["frequency"][after:]),
            _median(np.abs(ec["twist"][tw_after:]))]


def realisation(job: tuple[str, int, bool]) -> list[float]:
    """Simulate realisation ``seed`` of family ``name`` and score the chain (or the plain script)."""
    name, seed, plain = job
    s = family_scenario(family_path(name), seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        simulate(s, path)
        if plain:
            from .torque_offline import run_offline
            d, truth = run_offline(path)
        else:
            d, truth = run_chain(path)
    return score(d, truth, s.truth_rate_hz)


def family_rows(name: str, seeds, plain: bool = False, processes: int = 2) -> np.ndarray:
    """Rows (realisation, :data:`COLUMNS`) of family ``name`` over ``seeds``."""
    jobs = [(name, int(s), plain) for s in seeds]
    if processes > 1:
        with get_context("spawn").Pool(processes) as pool:   # not fork: a test process has threads
            return np.array(pool.map(realisation, jobs))
    return np.array([realisation(j) for j in jobs])


#: the columns of errors, where a realisation that never reads counts as failing (inf)
ERRORS = {"frequency", "stiffness", "torque", "twist", "f_at_0.3s", "frequency_causal", "twist_causal"}


def summary(rows: np.ndarray) -> dict[str, float]:
    """Medians over realisations (an error that could not be measured counts as infinite, a
    lean as missing); ``acquired``: the share within 2 % at 0.3 s."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = {c: float(np.median(np.nan_to_num(rows[:, k], nan=np.inf)) if c in ERRORS
                        else np.nanmedian(rows[:, k])) for k, c in enumerate(COLUMNS)}
    out["acquired"] = float(np.mean(rows[:, COLUMNS.index("f_at_0.3s")] < ACQUIRED_WITHIN))
    out["valid_min"] = float(np.min(rows[:, COLUMNS.index("valid")]))
    return out


def _ranges(seeds) -> str:
    """``3000-3059, 5000-5039`` for the runs of consecutive seeds."""
    runs, start = [], seeds[0]
    for a, b in zip(seeds, seeds[1:] + [None]):
        if b != a + 1:
            runs.append(f"{start}-{a}")
            start = b
    return ", ".join(runs)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.torque_families", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    p.add_argument("--set", choices=("tuning", "held-out"), default="tuning")
    p.add_argument("--count", type=int, help="only the first N seeds of the set")
    p.add_argument("--plain", action="store_true", help="score the offline scipy script instead")
    a = p.parse_args(argv)
    pct = lambda x: f"{100 * x:.3f} %"  # noqa: E731
    print("| family | seeds | frequency | lean | stiffness | torque | twist | valid (least) "
          "| causal within 2 % at 0.3 s | causal: frequency, lean, twist |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in a.family:
        seeds = list(SEEDS[name][0 if a.set == "tuning" else 1])[:a.count]
        m = summary(family_rows(name, seeds, a.plain))
        print(f"| {name} | {_ranges(seeds)} | {pct(m['frequency'])} | {100 * m['lean']:+.3f} % "
              f"| {pct(m['stiffness'])} | {pct(m['torque'])} | {pct(m['twist'])} "
              f"| {100 * m['valid']:.1f} % ({100 * m['valid_min']:.1f} %) | {100 * m['acquired']:.0f} % "
              f"| {pct(m['frequency_causal'])}, {100 * m['lean_causal']:+.3f} %, {pct(m['twist_causal'])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
