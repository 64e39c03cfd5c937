"""Stage: blade numbers, revolutions and the code difference ΔC = C̄_II - C_I (seed 001 eq. 9)."""

from __future__ import annotations

import numpy as np

from pipeline import EventChunk, Stage
from pipeline.rig import ProbeRig

from . import kernels as K
from .settings import NumberingSettings


class BladeNumbering(Stage):
    """``/clearance/<p>/blade_extremes`` -> ``/clearance/<p>/delta_code``.

    Numbers the passages (from the once-per-revolution pulse if the rig has one, else from the
    first blade seen), drops doubled detections, and forms C̄_II (the mean of the gap extremes on
    both sides of the blade, which follows a drifting baseline without lag) and ΔC.
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs, self.outputs = (f"{p}/blade_extremes",), (f"{p}/delta_code",)
        self.blades = probe.blades
        self.use_opr = probe.opr_topic is not None
        self.offset = probe.setting(NumberingSettings).opr_blade0_pitches
        self.state = K.new_numbering_state()

    def process(self, ev: EventChunk) -> list:
        f = ev.fields
        pos = f["index"].astype(np.float64) + f["frac"]
        blade, rev, keep = K.number_kernel(pos, f["opr_ref"], f["opr_period"], f["opr_count"],
                                           self.blades, self.use_opr, self.offset, self.state)
        flags = f["flags"] | np.where(blade < 0, K.FLAG_UNNUMBERED, 0)
        # in the file: t_ns, blade, revolution, delta_code; the codes travel on in memory only
        cols = {"index": f["index"], "blade": blade, "revolution": rev,
                "delta_code": f["gap_mean"] - f["code_blade"], "c_blade": f["code_blade"],
                "c_gap": f["gap_mean"], "gap_before": f["gap_before"], "gap_after": f["gap_after"],
                "flags": flags}
        return [EventChunk(self.outputs[0], {k: v[keep] for k, v in cols.items()}, ev.rate_hz, ev.stop,
                           "BladePassages", ev.origin_ns, "code")]
