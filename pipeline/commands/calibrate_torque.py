"""Measure the zero-torque phase ψ0 of the two speed sensors and write it into a rig file.

Over ``--start``..``--end`` (seconds from the recording's start; the shaft turning with no
torque) the torque chain's phase stage measures ψ averaged over whole revolutions; its median,
wrapped to [−π, π), becomes ``[torque] phase_offset_rad`` (seed 000: δα = (ψ − ψ0)/n).
"""

from __future__ import annotations

import math
from pathlib import Path

NAME = "torque"
GROUP = "calibrate"
HELP = "measure psi0 (phase at zero torque) into a rig file"


def add_arguments(p) -> None:
    p.add_argument("recording", type=Path, help="bench recording (MCAP) with a zero-torque segment")
    p.add_argument("--rig", type=Path, help="rig file to start from (default: the recording's rig.toml)")
    p.add_argument("--start", type=float, required=True, metavar="S", help="segment start, s")
    p.add_argument("--end", type=float, required=True, metavar="S", help="segment end, s")
    p.add_argument("--out", type=Path, required=True, metavar="RIG_OUT", help="rig file to write")


def measure_phase_offset(recording: Path, rig, start_s: float, end_s: float) -> tuple[float, int]:
    """Median revolution-averaged ψ over the segment (wrapped) and the number of samples used."""
    import numpy as np

    from ..errors import UserError
    from ..graph import Pipeline
    from ..mcap_source import McapSource
    from stages.torque.chain import build

    stages = [s for s in build(rig.torque) if "/torque/phase" in s.outputs
              or any(o.endswith("/carrier") for o in s.outputs)]
    pipe = Pipeline(stages)
    src = McapSource(recording, topics=pipe.source_signals, start_s=start_s, end_s=end_s, chunk_ms=100)
    psi = []
    for item in src:
        psi += [c.samples for c in pipe.push(item) if c.signal == "/torque/phase"]
    x = np.concatenate(psi) if psi else np.zeros(0)
    x = x[np.isfinite(x)]
    if len(x) < 10:
        raise UserError(f"{recording}: no usable phase between {start_s} s and {end_s} s "
                        "(no carrier, or shorter than a few revolutions)")
    return float(math.remainder(float(np.median(x)), 2 * math.pi)), len(x)


def run(args) -> int:
    import sys

    from ..errors import UserError
    from ..mcap_source import McapSource
    from ..replay import recording_rig
    from ..rig import dump_rig

    if not args.recording.exists():
        raise UserError(f"{args.recording}: no such file")
    if args.end <= args.start:
        raise UserError(f"--end {args.end} is not after --start {args.start}")
    rig = recording_rig(McapSource(args.recording), args.rig)
    if rig.torque is None:
        raise UserError("the rig has no [torque] table")
    psi0, n = measure_phase_offset(args.recording, rig, args.start, args.end)
    raw = dict(rig.raw)
    raw["torque"] = dict(raw["torque"], phase_offset_rad=psi0)
    args.out.write_text(dump_rig(raw), encoding="utf-8")
    print(f"{args.out}: phase_offset_rad = {psi0:.6f} (median of {n} samples)", file=sys.stderr)
    return 0
