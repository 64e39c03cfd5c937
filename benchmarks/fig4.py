"""Seed 000's fig. 4 again: the search from a 10 % offset and the tracking of a change at 1 s.

``python -m benchmarks.fig4 [RECORDING] [--out PNG]`` replays the torque chain over the demo
recording and plots the trackers' ν (both sensors and the phase route), the causal reading
(``/torque/causal/frequency``, what ``--follow`` shows), the smoothed replay reading
(``/torque/frequency``) and the truth, with the three envelopes and the lock indicator below.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "recordings" / "torque_demo.mcap"
OUT = REPO / "docs" / "img" / "torque_fig4.png"


def run_chain(recording: Path) -> dict[str, np.ndarray]:
    """Every torque output and the truth of ``recording``, one array per topic."""
    from pipeline import Pipeline
    from pipeline.mcap_source import McapSource
    from pipeline.rig import parse_rig
    from stages.torque.chain import build

    src = McapSource(recording, chunk_ms=100)
    pipe = Pipeline(build(parse_rig(src.rig_text).torque))
    out: dict[str, list] = {}
    for item in src:
        produced = pipe.push(item) if not item.signal.startswith("/truth/") else [item]
        for c in produced:
            out.setdefault(c.signal, []).append(c.samples)
    for c in pipe.finish():
        out.setdefault(c.signal, []).append(c.samples)
    return {k: np.concatenate(v) for k, v in out.items()}


def make_fig4(recording: Path = DEMO, out: Path = OUT) -> dict[str, np.ndarray]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = run_chain(recording)
    n = len(d["/torque/frequency"])
    t = np.arange(n) / 1000.0
    tt = np.arange(len(d["/truth/frequency"])) / 2000.0
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 2]})
    ax.plot(tt, d["/truth/frequency"], "k", lw=2, label="truth ω̃/2π")
    for name, style in (("gearbox", "C0"), ("turbine", "C1"), ("phase", "C4")):
        ax.plot(t, d[f"/torque/tracker/{name}/nu"], style, lw=0.8, label=f"ν, {name} route")
    ax.plot(t, d["/torque/causal/frequency"], "C2", lw=1.2, label="/torque/causal/frequency (filter)")
    ax.plot(t, d["/torque/frequency"], "C3", lw=1.5, label="/torque/frequency (smoothed, replay)")
    ax.set_ylabel("Hz")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Search from a 10 % offset and tracking of a 4 % stiffness fall (seed 000, fig. 4)")
    ax.grid(alpha=0.3)
    for k, lab in (("env_low", "x̄1 (ν−Δ)"), ("env_mid", "x̄2 (ν)"), ("env_high", "x̄3 (ν+Δ)")):
        ax2.plot(t, d[f"/torque/tracker/turbine/{k}"], lw=0.8, label=lab)
    lock = d["/torque/tracker/turbine/lock"]
    ax2.fill_between(t, 0, np.nanmax(d["/torque/tracker/turbine/env_mid"]) * lock, color="g",
                     alpha=0.12, step="post", label="lock")
    ax2.set_ylabel("envelope, V (turbine sensor)")
    ax2.set_xlabel("time, s")
    ax2.legend(loc="upper right", fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return d


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recording", nargs="?", type=Path, default=DEMO)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args()
    make_fig4(a.recording, a.out)
    print(a.out)


if __name__ == "__main__":
    main()
