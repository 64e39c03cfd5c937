"""Simulate the blade tip clearance bench (seed 001's eddy-current probe) into a recording with its truth.

Options override the scenario's keys; ``--save-scenario`` writes the scenario actually used, so
that the recording can be made again bit for bit.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from .. import options

NAME = "clearance"
GROUP = "simulate"
HELP = "simulate the eddy-current clearance bench, truth included"

OVERRIDES = {  # option -> (scenario key, type, help)
    "seed": ("seed", options.seed, "random seed"),
    "duration": ("duration_s", options.duration, "seconds of recording"),
    "rate": ("rate_hz", options.positive, "code sampling rate, Hz"),
    "blades": ("blades", options.count, "number of blades"),
    "pitch": ("pitch_mm", options.positive, "blade pitch at the tip, mm"),
    "rpm": ("rpm_start", options.positive, "rotor speed, rpm (start of the ramp; --rpm-end for its end)"),
    "rpm-end": ("rpm_end", options.positive, "rotor speed at the end, rpm (default: --rpm)"),
    "clearance": ("clearance_start_mm", options.positive, "nominal clearance at the start, mm"),
    "clearance-end": ("clearance_end_mm", options.positive, "nominal clearance the transient closes to, mm"),
    "a-start": ("a_start", options.finite, "sensor temperature term a = dL_theta/L0 at the start"),
    "a-end": ("a_end", options.finite, "sensor temperature term a at the end"),
    "noise": ("noise_codes", options.non_negative, "code noise, codes RMS"),
    "axial-shift": ("axial_shift_mm", options.finite, "axial shift of the rotor, mm"),
    "blade-temp": ("blade_temp_rise_k", options.finite, "blade temperature rise over nominal, K"),
}


def add_arguments(p) -> None:
    p.add_argument("--out", type=Path, required=True, help="recording to write (MCAP)")
    p.add_argument("--scenario", type=Path, help="scenario TOML (default: built-in defaults)")
    p.add_argument("--calibration", action="store_true",
                   help="make a calibration recording (clearance set-points at nominal temperature)")
    p.add_argument("--no-opr", action="store_true", help="no once-per-revolution channel")
    for opt, (_, typ, hlp) in OVERRIDES.items():
        p.add_argument(f"--{opt}", type=typ, help=hlp)
    p.add_argument("--save-scenario", type=Path, metavar="FILE", help="write the scenario used (TOML)")


def paths(args):
    """Reads the scenario; writes the recording (and the scenario used)."""
    from ..paths import Output
    return [args.scenario], [Output(args.out, "--out"),
                             Output(args.save_scenario, "--save-scenario") if args.save_scenario else None]


def run(args) -> int:
    from ._simulate import announce, written
    from ..sim.clearance import ClearanceScenario, simulate, write

    raw = {}
    if args.scenario:
        raw = ClearanceScenario.from_toml(args.scenario).__dict__.copy()
    for opt, (key, _, _) in OVERRIDES.items():
        v = getattr(args, opt.replace("-", "_"))
        if v is not None:
            raw[key] = v
    if args.rpm is not None and args.rpm_end is None:
        raw["rpm_end"] = args.rpm
    if args.calibration:
        raw["kind"] = "calibration"
    if args.no_opr:
        raw["opr"] = False
    s = ClearanceScenario.from_dict(raw, str(args.scenario or "options"))
    if s.kind == "calibration" and args.duration is None and not args.scenario:
        s.duration_s = len(s.setpoints_mm) * s.dwell_s
    t0 = announce("clearance", s.duration_s, s.rate_hz, args.out)
    write(simulate(s), args.out, command=shlex.join(["rotorscope", *sys.argv[1:]]))
    if args.save_scenario:
        args.save_scenario.write_text(s.to_toml())
    written(args.out, t0)
    return 0
