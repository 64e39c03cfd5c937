"""Simulate the torque bench (seed 000's elastic transmission) into a recording with its truth."""

from __future__ import annotations

from pathlib import Path

NAME = "torque"
GROUP = "simulate"
HELP = "simulate the two-sensor torque bench, truth included"


def add_arguments(p) -> None:
    p.add_argument("--out", type=Path, required=True, help="recording to write (MCAP)")
    p.add_argument("--scenario", type=Path, help="scenario TOML (default: built-in defaults)")
    p.add_argument("--seed", type=int, help="random seed (overrides the scenario's)")
    p.add_argument("--duration", type=float, metavar="S", help="seconds (overrides the scenario's)")


def run(args) -> int:
    from ..errors import UserError
    from ..sim.torque import load_scenario, scenario_from_dict, simulate

    if args.duration is not None and args.duration <= 0:
        raise UserError("--duration must be positive")
    over = {k: v for k, v in {"seed": args.seed, "duration_s": args.duration}.items() if v is not None}
    s = load_scenario(args.scenario, **over) if args.scenario else scenario_from_dict(over)
    simulate(s, args.out)
    return 0
