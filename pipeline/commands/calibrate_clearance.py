"""Build a probe's calibration curves (blade and gap code extremes against clearance) from a
calibration recording whose set-points travel as /calibration/clearance_mm; write the rig."""

from __future__ import annotations

from pathlib import Path

NAME = "clearance"
GROUP = "calibrate"
HELP = "clearance calibration curves from a calibration recording"


def add_arguments(p) -> None:
    p.add_argument("recording", type=Path, help="calibration recording (MCAP)")
    p.add_argument("--rig", type=Path, help="rig file (default: the recording's rig.toml attachment)")
    p.add_argument("--out", type=Path, required=True, help="rig file to write, with the new calibration")
    p.add_argument("--probe", nargs="+", metavar="NAME", help="probes to calibrate (default: all)")


def run(args) -> int:
    from ..errors import UserError
    from ..mcap_source import McapSource
    from ..plan import recording_rig
    from stages.clearance.calibrate import calibrated_rig

    if not args.recording.exists():
        raise UserError(f"{args.recording}: no such file")
    rig = recording_rig(McapSource(args.recording), args.rig)
    if not rig.probes:
        raise UserError("the rig has no [[clearance.probe]] to calibrate")
    args.out.write_text(calibrated_rig(rig, args.recording, args.probe))
    return 0
