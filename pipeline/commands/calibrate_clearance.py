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
    import copy
    import sys

    from ..chains import spec
    from ..errors import UserError
    from ..mcap_source import McapSource
    from ..plan import recording_rig
    from ..rig import dump_rig, parse_rig

    if not args.recording.exists():
        raise UserError(f"{args.recording}: no such file")
    rig = recording_rig(McapSource(args.recording), args.rig)
    if not rig.probes:
        raise UserError("the rig has no [[clearance.probe]] to calibrate")
    chosen = [p for p in rig.probes if args.probe is None or p.name in args.probe]
    if not chosen:
        raise UserError(f"no clearance probe {args.probe} in the rig")
    raw = copy.deepcopy(rig.raw)
    tables = {t.get("name"): t for t in raw["clearance"]["probe"]}
    for probe in chosen:
        updates, line = spec("clearance").calibrate(probe, args.recording, {})
        tables[probe.name].update(updates)
        print(line, file=sys.stderr)
    text = dump_rig(raw)
    parse_rig(text, "calibrated rig")  # the result must be a valid rig
    args.out.write_text(text)
    return 0
