"""Simulate the torque bench (seed 000's elastic transmission) into a recording with its truth."""

from __future__ import annotations

from pathlib import Path

NAME = "torque"
GROUP = "simulate"
HELP = "simulate the two-sensor torque bench, truth included"


def add_arguments(p) -> None:
    from ..options import duration, seed

    p.add_argument("--out", type=Path, required=True, help="recording to write (MCAP)")
    p.add_argument("--scenario", type=Path, help="scenario TOML (default: built-in defaults)")
    p.add_argument("--seed", type=seed, help="random seed (overrides the scenario's)")
    p.add_argument("--duration", type=duration, metavar="S", help="seconds (overrides the scenario's)")


def paths(args):
    """Reads the scenario; writes the recording."""
    from ..paths import Output
    return [args.scenario], [Output(args.out, "--out")]


def run(args) -> int:
    from ._simulate import announce, written
    from ..sim.torque import load_scenario, scenario_from_dict, simulate

    over = {k: v for k, v in {"seed": args.seed, "duration_s": args.duration}.items() if v is not None}
    s = load_scenario(args.scenario, **over) if args.scenario else scenario_from_dict(over)
    t0 = announce("torque", s.duration_s, s.sample_rate_hz, args.out)
    simulate(s, args.out)
    written(args.out, t0)
    return 0
