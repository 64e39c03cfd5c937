"""Measure ψ0 and the per-tooth phase errors of the two speed sensors into a rig file.

Over ``--start``..``--end`` (seconds from the recording's start; the shaft turning steadily with
no torque) the torque chain's calibration (its ``ChainSpec.calibrate``, ``stages/torque/
calibrate.py``) measures ``[torque] phase_offset_rad`` (ψ0) and the wheels' tooth tables
``tooth_errors_gearbox_rad`` / ``tooth_errors_turbine_rad``; the rig is written with them.
"""

from __future__ import annotations

from . import _calibrate

NAME = "torque"
GROUP = "calibrate"
HELP = "measure psi0 (phase at zero torque) and the wheels' tooth errors into a rig file"
paths = _calibrate.paths


def add_arguments(p) -> None:
    from ..options import duration, seconds

    _calibrate.add_arguments(p, "bench recording (MCAP) with a zero-torque segment", "rig file to write")
    p.add_argument("--start", type=seconds, required=True, metavar="S", help="segment start, s")
    p.add_argument("--end", type=duration, required=True, metavar="S", help="segment end, s")


def run(args) -> int:
    from ..errors import UserError

    if args.end <= args.start:
        raise UserError(f"--end {args.end:g} is not after --start {args.start:g}")

    def sections(rig):
        if rig.torque is None:
            raise UserError("the rig has no [torque] table")
        return [rig.torque]

    return _calibrate.calibrate(args, "torque", sections, lambda raw, _: raw["torque"],
                                {"start_s": args.start, "end_s": args.end})
