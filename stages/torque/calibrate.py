"""Calibration of the torque chain from a steady zero-torque segment of a recording.

Over the segment the chain's own phase stage measures ψ averaged over whole revolutions; its
median, wrapped to [−π, π), becomes ``[torque] phase_offset_rad`` (seed 000: δα = (ψ − ψ0)/n).
From the same segment each wheel's per-tooth phase errors (its crossings against uniform
rotation over every revolution, ``tooth_tables.py``) become ``tooth_errors_gearbox_rad`` /
``tooth_errors_turbine_rad``, which let the chain resolve the twist within a revolution
(``/torque/twist_tooth``).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.errors import UserError
from pipeline.graph import Pipeline
from pipeline.mcap_source import McapSource
from pipeline.rig import TorqueRig

from .chain import build
from .phase import PhaseDifference
from .tooth_tables import tooth_tables

MIN_PHASE_SAMPLES = 10   # fewer finite ψ outputs: no carrier, or shorter than a few revolutions
TABLE_DECIMALS = 7       # the tooth tables are written rounded to 0.1 µrad
CHUNK_MS = 100
PSI, CARRIERS = "/torque/phase", ("/torque/gearbox/carrier", "/torque/turbine/carrier")


def calibrate(section: TorqueRig, recording, options: dict) -> tuple[dict, str]:
    """ψ0 and the tooth tables of the ``[torque]`` ``section`` from ``options["start_s"]`` to
    ``options["end_s"]`` of ``recording``: (new values of the table's keys, a one-line summary).
    """
    start_s, end_s = options["start_s"], options["end_s"]
    stages = [s for s in build(section) if PSI in s.outputs or set(CARRIERS) & set(s.outputs)]
    phase = next(s for s in stages if isinstance(s, PhaseDifference))
    pipe = Pipeline(stages)
    got: dict[str, list] = {k: [] for k in (PSI, *CARRIERS)}
    src = McapSource(recording, topics=pipe.source_signals, start_s=start_s, end_s=end_s,
                     chunk_ms=CHUNK_MS)
    for item in src:
        for c in pipe.push(item):
            if c.signal in got:
                got[c.signal].append(c.samples)
    psi = np.concatenate(got[PSI]) if got[PSI] else np.zeros(0)
    psi = psi[np.isfinite(psi)]
    if len(psi) < MIN_PHASE_SAMPLES:
        raise UserError(f"{recording}: no usable phase between {start_s} s and {end_s} s "
                        "(no carrier, or shorter than a few revolutions)")
    c1, c2 = (np.concatenate(got[k]) for k in CARRIERS)
    n = min(len(c1), len(c2))
    tables = tooth_tables(c1[:n], c2[:n], phase.cfg[0])
    psi0 = float(math.remainder(float(np.median(psi)), 2 * math.pi))
    updates = {"phase_offset_rad": psi0,
               **{f"tooth_errors_{wheel}_rad": [round(float(v), TABLE_DECIMALS) for v in tables[wheel]]
                  for wheel in ("gearbox", "turbine")}}
    rms = ", ".join(f"{float((tables[w] ** 2).mean()) ** 0.5:.4f}" for w in ("gearbox", "turbine"))
    line = (f"phase_offset_rad = {psi0:.6f} (median of {len(psi)} samples); "
            f"tooth errors of {len(tables)} teeth, rms {rms} rad")
    return updates, line
