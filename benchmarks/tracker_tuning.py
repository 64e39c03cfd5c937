"""The torque tracker's tuning and validation sets, scored:
``python -m benchmarks.tracker_tuning [--set tuning|validation] [--cache DIR] [key=value ...]``.

Each set is 90 simulated benches drawn at random within DESIGN.md's magnitudes (tuning: seeds
700-759, 60 low modes, 55-120 Hz, ζ 1-1.5 %, and 800-829, 30 higher ones, 130-300 Hz, ζ 1-2 %;
validation: seeds 900-959 and 1000-1029 alike, used only to check a choice made on the tuning
set), none of them a test bench; each 2.2 s with a ±10 % start, stiffness −4 % over 1.0-1.6 s
and torque +12 % over 1.2-1.6 s. Both sensors' vibration components (cached in DIR) go through the FrequencyTracker
and the stiffness tracker's smoothed reading (the additive-EMF routes alone); per set the mean of
the test criteria is printed (docs/torque.md, "Tuning set"). Tracker keys from the command line
(``gain=0.02``) override the defaults.
"""

from __future__ import annotations

import argparse
import math
import json
import warnings
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from pipeline import Chunk, run_stage
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.settings import parse_table
from pipeline.sim.torque import scenario_from_dict, simulate
from stages.torque.model import inertia_factor, stiffness
from stages.torque.separate import Separate
from stages.torque.settings import SeparateSettings, StiffnessSettings, TrackerSettings
from stages.torque.stiffness import StiffnessTracker
from stages.torque.tracker import FrequencyTracker

# per set and part: first seed, count, mode frequency range (Hz), damping range, first random draw
SETS = {"tuning": {"55-120 Hz": (700, 60, (55.0, 120.0), (0.01, 0.015), 7000),
                   "130-300 Hz": (800, 30, (130.0, 300.0), (0.01, 0.02), 7500)},
        "validation": {"55-120 Hz": (900, 60, (55.0, 120.0), (0.01, 0.015), 9100),
                       "130-300 Hz": (1000, 30, (130.0, 300.0), (0.01, 0.02), 9300)}}


def bench(seed: int, f_range, zeta_range, start_sign: int, draw: int) -> dict:
    """One random bench within DESIGN.md's magnitudes (a TorqueScenario dict)."""
    rng = np.random.default_rng(draw)
    f, zeta = float(rng.uniform(*f_range)), float(rng.uniform(*zeta_range))
    fs = float(rng.choice([50e3, 60e3, 100e3]))
    teeth, rpm = int(rng.integers(30, 61)), float(rng.uniform(6000, 15000))
    while not (3000 < teeth * rpm / 60 < min(15000, fs / 5)):
        rpm = float(rng.uniform(6000, 15000))
    jt, jp = float(rng.uniform(1.2, 2.5)), [float(rng.uniform(100, 180)) for _ in range(2)]
    ratios = [float(rng.uniform(4.8, 6.0)) for _ in range(2)]
    m = stiffness(f, inertia_factor(jt, jp, ratios)) * math.radians(float(rng.uniform(0.5, 1.5)))
    return dict(seed=seed, duration_s=2.2, sample_rate_hz=fs, teeth=teeth, speed_rpm=rpm,
                natural_frequency_hz=f, damping_ratio=zeta, inertia_turbine=jt,
                inertia_propellers=jp, gear_ratios=ratios, design_torque_nm=m,
                torque_nm=[[0.0, m], [1.2, m], [1.6, 1.12 * m]],
                stiffness_factor=[[0.0, 1.0], [1.0, 1.0], [1.6, 0.96]],
                mount_phase_rad=float(rng.uniform(-3, 3)), f_min_hz=0.6 * f,
                f_max_hz=min(320.0, 1.65 * f), f_init_hz=f * (1 + 0.1 * start_sign))


def prepare(job) -> Path:
    """Simulate one bench and cache its two vibration components and the frequency truth."""
    cache, seed, f_range, zeta_range, draw = job
    out = cache / f"bench{seed}.npz"
    if out.exists():
        return out
    b = bench(seed, f_range, zeta_range, 1 if seed % 2 else -1, draw)
    rec = cache / f"bench{seed}.mcap"
    simulate(scenario_from_dict(b), rec)
    d = collect(McapSource(rec))
    vib = {}
    for name, topic in (("gearbox", "/tach1/raw"), ("turbine", "/tach2/raw")):
        sep = Separate(topic, "c", "v", SeparateSettings(), search_hz=(b["f_min_hz"], b["f_max_hz"]),
                       output_rate_hz=1e3)
        v = [c for c in run_stage(sep, [Chunk(topic, 0, b["sample_rate_hz"], d[topic], "V")])
             if c.signal == "v"]
        vib[name] = np.concatenate([c.samples for c in v])
        vib["rate_hz"] = v[0].rate_hz
    rec.unlink()
    np.savez(out, bench=json.dumps(b), truth=d["/truth/frequency"][::2], **vib)
    return out


def load(path: Path) -> tuple:
    """A cached bench: its scenario dict, the two vibration chunks (gearbox first), the truth."""
    with np.load(path) as z:
        vib = {s: Chunk("v", 0, float(z["rate_hz"]), z[s], "V") for s in ("gearbox", "turbine")}
        return json.loads(str(z["bench"])), vib, z["truth"]


def score(b: dict, vib: dict, truth: np.ndarray, **tracker) -> tuple:
    """Both trackers fused by the stiffness tracker (the phase route left out): medians |e| of
    its smoothed frequency after 0.5 s and in the ramp, stiffness, valid share, signed mean."""
    table = dict(tracker, **{k: b[k] for k in ("f_min_hz", "f_max_hz", "f_init_hz")})
    settings, = parse_table(table, "torque.tracker", (TrackerSettings,))  # keys checked as in a rig
    streams = {}
    for name, v in vib.items():
        tr = FrequencyTracker("v", f"/tr/{name}", settings, output_rate_hz=1e3)
        streams.update(collect(run_stage(tr, [v])))
    n = len(streams["/tr/gearbox/frequency"])
    kf = StiffnessTracker("/tr", StiffnessSettings(), k_j=1.0, reading_s=settings.frequency_s)
    inputs = [[Chunk(k, 0, 1e3, streams.get(k, np.full(n, np.nan)), "")] for k in kf.inputs]
    fused = collect(run_stage(kf, *inputs))["/torque/frequency"]
    n = min(n, len(truth))
    e = fused[:n] / truth[:n] - 1
    with warnings.catch_warnings():  # a bench may have no valid sample in its ramp: NaN, said so
        warnings.simplefilter("ignore", RuntimeWarning)
        return (np.nanmedian(abs(e[500:])), np.nanmedian(abs(e[1000:1600])),
                np.nanmedian(abs((1 + e[500:]) ** 2 - 1)), np.isfinite(e[500:]).mean(),
                np.nanmean(e[500:]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.tracker_tuning", description=__doc__)
    p.add_argument("--set", choices=sorted(SETS), default="tuning",
                   help="tuning: what the defaults were chosen on; validation: benches held out of that")
    p.add_argument("--cache", type=Path, help="default: /tmp/rotorscope-tracker-SET")
    p.add_argument("keys", nargs="*", help="tracker keys, e.g. frequency_s=0.15")
    a = p.parse_args(argv)
    tracker = {k: float(v) for k, v in (kv.split("=", 1) for kv in a.keys)}
    cache = a.cache or Path(f"/tmp/rotorscope-tracker-{a.set}")
    cache.mkdir(parents=True, exist_ok=True)
    print("| set | frequency | f during ramp | stiffness | valid | signed mean error | benches meeting every target |")
    print("|---|---|---|---|---|---|---|")
    for name, (first, count, f_range, zeta_range, draw) in SETS[a.set].items():
        jobs = [(cache, first + k, f_range, zeta_range, draw + k) for k in range(count)]
        with Pool(2) as pool:
            files = pool.map(prepare, jobs)
        r = np.array([score(*load(f), **tracker) for f in files])
        ok = (r[:, 0] < 0.01) & (r[:, 1] < 0.01) & (r[:, 2] < 0.02) & (r[:, 3] > 0.6)
        dead = int(np.isnan(r[:, 0]).sum())  # never valid after 0.5 s: left out of the means
        m = np.nanmean(r, axis=0)
        print(f"| {name} ({count}) | {100 * m[0]:.2f} % | {100 * m[1]:.2f} % | {100 * m[2]:.2f} % "
              f"| {100 * r[:, 3].mean():.0f} % | {100 * m[4]:+.2f} % | {ok.sum()}"
              + (f" ({dead} never valid)" if dead else "") + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
