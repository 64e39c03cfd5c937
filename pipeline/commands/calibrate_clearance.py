"""Build a probe's calibration curves (blade and gap code extremes against clearance) from a
calibration recording whose set-points travel as /calibration/clearance_mm; write the rig."""

from __future__ import annotations

from . import _calibrate

NAME = "clearance"
GROUP = "calibrate"
HELP = "clearance calibration curves from a calibration recording"
paths = _calibrate.paths


def add_arguments(p) -> None:
    _calibrate.add_arguments(p, "calibration recording (MCAP)",
                             "rig file to write, with the new calibration")
    p.add_argument("--probe", nargs="+", metavar="NAME", help="probes to calibrate (default: all)")


def run(args) -> int:
    from ..errors import UserError

    def sections(rig):
        if not rig.probes:
            raise UserError("the rig has no [[clearance.probe]] to calibrate")
        chosen = [p for p in rig.probes if args.probe is None or p.name in args.probe]
        if not chosen:
            raise UserError(f"no clearance probe {args.probe} in the rig")
        return chosen

    def table(raw, probe):
        return next(t for t in raw["clearance"]["probe"] if t.get("name") == probe.name)

    return _calibrate.calibrate(args, "clearance", sections, table, {})
