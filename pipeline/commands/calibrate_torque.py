"""Measure ψ0 and the per-tooth phase errors of the two speed sensors into a rig file.

Over ``--start``..``--end`` (seconds from the recording's start; the shaft turning steadily with
no torque) the torque chain's calibration (its ``ChainSpec.calibrate``, ``stages/torque/
calibrate.py``) measures ``[torque] phase_offset_rad`` (ψ0) and the wheels' tooth tables
``tooth_errors_gearbox_rad`` / ``tooth_errors_turbine_rad``; the rig is written with them.
"""

from __future__ import annotations

from pathlib import Path

NAME = "torque"
GROUP = "calibrate"
HELP = "measure psi0 (phase at zero torque) and the wheels' tooth errors into a rig file"


def add_arguments(p) -> None:
    p.add_argument("recording", type=Path, help="bench recording (MCAP) with a zero-torque segment")
    p.add_argument("--rig", type=Path, help="rig file to start from (default: the recording's rig.toml)")
    p.add_argument("--start", type=float, required=True, metavar="S", help="segment start, s")
    p.add_argument("--end", type=float, required=True, metavar="S", help="segment end, s")
    p.add_argument("--out", type=Path, required=True, metavar="RIG_OUT", help="rig file to write")


def run(args) -> int:
    import sys

    from ..chains import spec
    from ..errors import UserError
    from ..mcap_source import McapSource
    from ..plan import recording_rig
    from ..rig import dump_rig

    if not args.recording.exists():
        raise UserError(f"{args.recording}: no such file")
    if args.end <= args.start:
        raise UserError(f"--end {args.end} is not after --start {args.start}")
    rig = recording_rig(McapSource(args.recording), args.rig)
    if rig.torque is None:
        raise UserError("the rig has no [torque] table")
    updates, line = spec("torque").calibrate(rig.torque, args.recording,
                                             {"start_s": args.start, "end_s": args.end})
    raw = dict(rig.raw)
    raw["torque"] = dict(raw["torque"], **updates)
    args.out.write_text(dump_rig(raw), encoding="utf-8")
    print(f"{args.out}: {line}", file=sys.stderr)
    return 0
