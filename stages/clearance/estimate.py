"""Stage: clearance per passage through the inverted circuit transfer and the calibration curves."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from pipeline import Chunk, EventChunk, Stage
from pipeline.rig import ProbeRig, RigError

from . import kernels as K
from .settings import EstimateSettings

TEMPERATURE_RATE_HZ = 1000.0


def calibration_inverse(probe: ProbeRig):
    """(breakpoints, coefficients) of clearance against Δq = q_II - q_I, and the gap's l_II(y).

    q = a - l per code (:func:`kernels.invert_circuit`); the calibration is at nominal
    temperature, so its Δq is the same function of clearance at any ``a``.
    """
    clearance_mm, code_blade, code_gap = probe.calibration.arrays()
    d, k = probe.ld_over_l0, probe.circuit_gain_codes
    qi = np.array([K.invert_circuit(c, d, k) for c in code_blade])
    qii = np.array([K.invert_circuit(c, d, k) for c in code_gap])
    dq = qii - qi
    order = np.argsort(dq)
    if not np.all(np.diff(dq[order]) > 0) or not (np.all(np.diff(dq) < 0) or np.all(np.diff(dq) > 0)):
        raise RigError(f"clearance.probe {probe.name}: calibration: q_II - q_I is not monotone in clearance")
    p = PchipInterpolator(dq[order], clearance_mm[order])
    return np.ascontiguousarray(p.x), np.ascontiguousarray(p.c), clearance_mm, -qii


class ClearanceEstimator(Stage):
    """``/clearance/<p>/delta_code`` -> ``/clearance/<p>/passages`` (the contract result),
    ``/clearance/<p>/temperature`` (sensor temperature indicator ``a`` = q_II + l_II(y) from the gap
    codes, 1 kHz means on the global grid) and ``/clearance/<p>/blade_mean`` (per-blade means over
    blocks of ``summary_revolutions`` revolutions).
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs = (f"{p}/delta_code",)
        self.outputs = (f"{p}/passages", f"{p}/temperature", f"{p}/blade_mean")
        self.d, self.k = probe.ld_over_l0, probe.circuit_gain_codes
        self.blades = probe.blades
        self.cal = calibration_inverse(probe) if probe.calibration is not None else None
        self.revs = probe.setting(EstimateSettings).summary_revolutions
        self.win = np.array([-1.0, 0.0, 0.0])
        self.acc = np.zeros((self.blades, 3))
        self.blk = np.array([-1, 0], dtype=np.int64)
        self.decim = 0

    def process(self, ev: EventChunk) -> list:
        f = ev.fields
        if not self.decim:
            self.decim = max(1, round(ev.rate_hz / TEMPERATURE_RATE_HZ))
        n = len(ev)
        if self.cal is None:
            y, a = np.full(n, np.nan), np.full(n, np.nan)
            flags = f["flags"] | K.FLAG_NO_CALIBRATION
        else:
            bp, coef, cal_y, cal_lii = self.cal
            y, qgap, fl = K.clearance_kernel(f["c_blade"], f["gap_before"], f["gap_after"],
                                             self.d, self.k, bp, coef)
            flags = f["flags"] | fl
            y[(flags & (K.FLAG_BLADE_FIT | K.FLAG_GAP_FIT)) != 0] = np.nan  # an extreme not fitted
            a = qgap + np.interp(y, cal_y, cal_lii)
        org, rate = ev.origin_ns, ev.rate_hz
        passages = EventChunk(self.outputs[0], {
            "index": f["index"], "blade": f["blade"], "revolution": f["revolution"],
            "code_blade": f["c_blade"], "code_gap": f["c_gap"], "delta_code": f["delta_code"],
            "clearance_mm": y, "flags": flags}, rate, ev.stop, "BladePassages", org, "mm")
        out = [passages]
        g, am = K.window_mean_kernel(f["index"], a, self.decim, ev.stop, self.win)
        if len(g):
            out.append(Chunk(self.outputs[1], int(g[0]) // self.decim, rate / self.decim, am, "", org))
        rows = K.block_mean_kernel(f["index"], f["blade"], f["revolution"], y, f["delta_code"],
                                   self.blades, self.revs, self.acc, self.blk)
        out.append(EventChunk(self.outputs[2], {
            "index": rows[:, 0].astype(np.int64), "blade": rows[:, 1].astype(np.int32),
            "revolution": rows[:, 2].astype(np.int64), "clearance_mm": rows[:, 3].copy(),
            "delta_code": rows[:, 4].copy()}, rate, ev.stop, "BladePassages", org, "mm"))
        return out
