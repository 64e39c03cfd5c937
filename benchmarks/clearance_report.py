"""The numbers and figures of docs/clearance.md: ``python -m benchmarks.clearance_report [--img DIR]``.

Accuracy of the chain against the simulator's truth next to the plain method, on the test
rotors (seeds never used in tuning), and the chain's speed on one core with every intermediate
written to an MCAP file.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline import Chunk, EventChunk, Pipeline
from pipeline.mcap_sink import McapSink
from pipeline.rig import parse_rig
from pipeline.sim.clearance import ClearanceScenario, held_out_rotors, simulate
from pipeline.sim.clearance_score import score_passages
from stages.clearance.chain import build

from .clearance_plain import plain_clearance

ROTORS = held_out_rotors()  # the rotors of tests/test_clearance.py (never used in tuning), plus two more


def run(sim, sinks=(), chunk_s: float = 0.1):
    """The chain over a simulated recording, pushed in chunks; outputs by signal and wall time."""
    probe = parse_rig(sim.rig_text).probes[0]
    s = sim.scenario
    pipe = Pipeline(build(probe), list(sinks))
    n, step = len(sim.code), max(1, int(chunk_s * s.rate_hz))
    chunks = []
    for k in range(0, n, step):
        chunks.append(Chunk(probe.topic, k, s.rate_hz, sim.code[k:k + step], "code"))
        if probe.opr_topic:
            chunks.append(Chunk(probe.opr_topic, k, s.rate_hz, sim.opr[k:k + step], "V"))
    out: dict[str, list] = {}
    t0 = time.perf_counter()
    for c in chunks:
        for it in pipe.push(c):
            out.setdefault(it.signal, []).append(it)
    for it in pipe.finish():
        out.setdefault(it.signal, []).append(it)
    for sink in sinks:
        sink.close()
    return probe, out, time.perf_counter() - t0


def columns(items: list[EventChunk]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([i.fields[k] for i in items]) for k in items[0].fields}


def accuracy(duration_s: float = 0.25):
    rows, kept = [], {}
    for seed, kw in ROTORS.items():
        s = ClearanceScenario(seed=seed, duration_s=duration_s, a_start=0.0, a_end=0.05, **kw)
        sim = simulate(s)
        probe, out, _ = run(sim)
        res = columns(out[f"/clearance/{probe.name}/passages"])
        ours = score_passages(res, sim.truth, s.blades)
        plain = score_passages(dict(res, clearance_mm=plain_clearance(sim.code, res["index"], probe)),
                               sim.truth, s.blades)
        raw_q = score_passages(dict(res, clearance_mm=plain_clearance(sim.code, res["index"], probe, invert=True)),
                               sim.truth, s.blades)
        cal_mm, cal_blade, cal_gap = probe.calibration.arrays()
        curve = cal_gap - cal_blade
        order = np.argsort(curve)
        fit_dc = np.interp(res["delta_code"], curve[order], cal_mm[order], left=np.nan, right=np.nan)
        fit_dc = score_passages(dict(res, clearance_mm=fit_dc), sim.truth, s.blades)
        rows.append((seed, s, ours, plain, raw_q, fit_dc))
        kept[seed] = (sim, out, res, ours, plain)
    return rows, kept


def speed(duration_s: float = 2.0, repeats: int = 3) -> tuple[float, float]:
    """Real-time factor of the chain alone and with every output written to MCAP (best of repeats)."""
    s = ClearanceScenario(seed=399, duration_s=duration_s, blades=60, pitch_mm=18.0, rpm_start=15000,
                          rpm_end=15000, rate_hz=1e6)
    sim = simulate(s)
    run(sim)  # compile / load the kernels
    alone = min(run(sim)[2] for _ in range(repeats))
    with tempfile.TemporaryDirectory() as d:
        rig = sim.rig_text
        walls = [run(sim, [McapSink(Path(d) / f"r{k}.mcap", rig_text=rig)])[2] for k in range(repeats)]
    return duration_s / alone, duration_s / min(walls)


def plots(kept, img: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim, out, res, ours, plain = kept[301]
    s = sim.scenario
    fig, ax = plt.subplots(figsize=(11, 4), constrained_layout=True)
    lo, hi = 200_000, 200_600
    t = np.arange(lo, hi)
    ax.plot(t / 1e3, sim.code[lo:hi], lw=0.8, label="/ecs1/code")
    for name, style in (("baseline", "-"), ("threshold", "--")):
        ch = out[f"/clearance/ecs1/{name}"]
        x = np.concatenate([c.samples for c in ch])
        g = (ch[0].start + np.arange(len(x))) * round(s.rate_hz / ch[0].rate_hz)
        m = (g >= lo) & (g < hi)
        ax.step(g[m] / 1e3, x[m], style, where="post", lw=0.8, label=f"/clearance/ecs1/{name}")
    be = columns(out["/clearance/ecs1/blade_extremes"])
    ge = columns(out["/clearance/ecs1/gap_extremes"])
    for cols, key, mk in ((be, "code_blade", "v"), (ge, "code_gap", "^")):
        pos = cols["index"] + cols.get("frac", 0.0)
        m = (pos >= lo) & (pos < hi)
        ax.plot(pos[m] / 1e3, cols[key][m], mk, ms=5, label=f"{key} (fitted)")
    ax.set_xlabel("sample index / 1000 (1 MHz: ms)")
    ax.set_ylabel("code")
    ax.set_title("Raw code, gap-relative thresholds and the fitted extremes (seed 301, a rising)")
    ax.legend(fontsize=7, ncol=3, loc="upper left", bbox_to_anchor=(0, -0.18))
    fig.savefig(img / "clearance_signal.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(12, 4), constrained_layout=True)
    for ax, seed in zip(axes, (301, 307)):
        sim, out, res, ours, plain = kept[seed]
        tt = sim.truth["t_s"][ours.truth_index]
        ax.plot(tt, 1000 * plain.error_mm, ".", ms=1.5, label=f"plain: RMS {plain.rms_um:.0f} µm")
        ax.plot(tt, 1000 * ours.error_mm, ".", ms=1.5, label=f"chain: RMS {ours.rms_um:.1f} µm")
        ax.set_title(f"seed {seed}: per-passage clearance error (a 0 -> 0.05)")
        ax.set_xlabel("time, s")
        ax.set_ylabel("error, µm")
        ax.grid(alpha=0.3)
        ax.legend(markerscale=8)
    fig.savefig(img / "clearance_error.png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--img", type=Path, help="write clearance_*.png here")
    args = ap.parse_args(argv)
    rows, kept = accuracy()
    print("| seed | blades × pitch | krpm | passing kHz | rate MHz | clearance mm | OPR | passages (truth/found/extra) "
          "| slips | chain RMS / mean / max µm | plain RMS / mean / max µm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for seed, s, o, p, *_ in rows:
        f_pass = s.blades * (s.rpm_start + s.rpm_end) / 120 / 1000
        print(f"| {seed} | {s.blades} × {s.pitch_mm:g} mm | {s.rpm_start / 1000:g}-{s.rpm_end / 1000:g} | {f_pass:.1f} "
              f"| {s.rate_hz / 1e6:g} | {s.clearance_start_mm:g} → {s.clearance_end_mm:g} | {'yes' if s.opr else 'no'} "
              f"| {o.truth}/{o.matched}/{o.extra} | {o.slips} | {o.rms_um:.2f} / {o.mean_um:+.2f} / {o.max_um:.1f} "
              f"| {p.rms_um:.1f} / {p.mean_um:+.1f} / {p.max_um:.0f} |")
    print("\n| seed | plain: raw extremes, ΔC | raw extremes, Δq | fitted extremes, ΔC | chain: fitted, Δq |")
    print("|---|---|---|---|---|")
    for seed, s, o, p, rq, fd in rows:
        print(f"| {seed} | " + " | ".join(f"{x.rms_um:.1f} / {x.mean_um:+.1f}" for x in (p, rq, fd, o)) + " |")
    alone, with_mcap = speed()
    print(f"\nspeed, 1 MHz probe, one core: chain alone {alone:.0f}x real time, "
          f"with every output to MCAP {with_mcap:.0f}x real time")
    if args.img:
        args.img.mkdir(parents=True, exist_ok=True)
        plots(kept, args.img)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
