"""Measure ψ0 and the per-tooth phase errors of the two speed sensors into a rig file.

Over ``--start``..``--end`` (seconds from the recording's start; the shaft turning steadily with
no torque) the torque chain's phase stage measures ψ averaged over whole revolutions; its median,
wrapped to [−π, π), becomes ``[torque] phase_offset_rad`` (seed 000: δα = (ψ − ψ0)/n). From the
same segment each wheel's per-tooth phase errors (its crossings against uniform rotation over
every revolution) become ``[torque] tooth_errors_gearbox_rad`` / ``tooth_errors_turbine_rad``,
which let the chain resolve the twist within a revolution (``/torque/twist_tooth``).
"""

from __future__ import annotations

import math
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


def measure(recording: Path, rig, start_s: float, end_s: float):
    """(ψ0, the two wheels' tooth tables, samples used); ψ0 is the median ψ, wrapped."""
    import numpy as np

    from ..errors import UserError
    from ..graph import Pipeline
    from ..mcap_source import McapSource
    from stages.torque.chain import build
    from stages.torque.phase import PhaseDifference, tooth_tables

    stages = [s for s in build(rig.torque) if "/torque/phase" in s.outputs
              or any(o.endswith("/carrier") for o in s.outputs)]
    phase = next(s for s in stages if isinstance(s, PhaseDifference))
    pipe = Pipeline(stages)
    src = McapSource(recording, topics=pipe.source_signals, start_s=start_s, end_s=end_s, chunk_ms=100)
    got: dict[str, list] = {"/torque/phase": [], "/torque/gearbox/carrier": [], "/torque/turbine/carrier": []}
    rate = None
    for item in src:
        for c in pipe.push(item):
            if c.signal in got:
                got[c.signal].append(c.samples)
                if c.signal == "/torque/gearbox/carrier":
                    rate = c.rate_hz
    x = np.concatenate(got["/torque/phase"]) if got["/torque/phase"] else np.zeros(0)
    x = x[np.isfinite(x)]
    if len(x) < 10 or rate is None:
        raise UserError(f"{recording}: no usable phase between {start_s} s and {end_s} s "
                        "(no carrier, or shorter than a few revolutions)")
    c1, c2 = (np.concatenate(got[k]) for k in ("/torque/gearbox/carrier", "/torque/turbine/carrier"))
    n = min(len(c1), len(c2))
    tables = tooth_tables(c1[:n], c2[:n], rig.torque.teeth, phase.amp_min, rate,
                          phase.speed_min * 60 / (2 * math.pi))
    return float(math.remainder(float(np.median(x)), 2 * math.pi)), tables, len(x)


def run(args) -> int:
    import sys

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
    TABLE_KEYS = ("tooth_errors_gearbox_rad", "tooth_errors_turbine_rad")

    psi0, tables, n = measure(args.recording, rig, args.start, args.end)
    raw = dict(rig.raw)
    raw["torque"] = dict(raw["torque"], phase_offset_rad=psi0,
                         **{k: [round(float(v), 7) for v in t] for k, t in zip(TABLE_KEYS, tables)})
    args.out.write_text(dump_rig(raw), encoding="utf-8")
    rms = ", ".join(f"{float((t ** 2).mean()) ** 0.5:.4f}" for t in tables)
    print(f"{args.out}: phase_offset_rad = {psi0:.6f} (median of {n} samples); "
          f"tooth errors of {len(tables[0])} teeth, rms {rms} rad", file=sys.stderr)
    return 0
