"""Stage: blade passages and gap extremes on a probe's code stream (over :func:`detect_kernel`)."""

from __future__ import annotations

import numpy as np

from pipeline import Chunk, EventChunk, Stage
from pipeline.rig import ProbeRig

from . import kernels as K
from .settings import DetectSettings

BASELINE_RATE_HZ = 10_000.0
RING = 1 << 14


class PassageDetector(Stage):
    """``/<probe>/code`` (and the once-per-revolution channel, if the rig names one) ->

    ``/clearance/<p>/blade_extremes`` (one event per blade passage: the fitted C_I; in memory
    also the fitted gap extremes before and after it and the once-per-revolution reference), ``/clearance/<p>/gap_extremes`` (fitted C_II of each gap),
    ``/clearance/<p>/baseline`` and ``/clearance/<p>/threshold`` (the gap maximum the thresholds
    refer to and the current threshold: blade entry in a gap, blade exit in a blade; sampled at
    10 kHz on the global sample grid).
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs = (probe.topic,) + ((probe.opr_topic,) if probe.opr_topic else ())
        self.outputs = (f"{p}/blade_extremes", f"{p}/gap_extremes", f"{p}/baseline", f"{p}/threshold")
        s = probe.setting(DetectSettings)
        self.prm = np.array([s.detect_enter, s.detect_exit, s.min_dip_codes(probe.circuit_gain_codes),
                             s.fit_blade_fraction, s.fit_gap_fraction, s.opr_high_v, s.opr_low_v,
                             s.dip_shape_exponent])
        self.shape = K.shape_table(s.dip_shape_exponent)
        self.fs, self.ist = K.new_detector_state()
        self.ring = np.zeros(RING)
        self.decim = 0

    def process(self, code: Chunk, opr: Chunk | None = None) -> list:
        if not self.decim:
            self.decim = max(1, round(code.rate_hz / BASELINE_RATE_HZ))
        has_opr = opr is not None
        o = opr.samples if has_opr else np.empty(0, np.float32)
        bev, gev, dec, wm = K.detect_kernel(code.samples, code.start, o, has_opr, self.fs, self.ist,
                                            self.ring, self.prm, self.decim, self.shape)
        rate, org = code.rate_hz, code.origin_ns
        gb, ga = bev[:, K.B_GAP_BEFORE], bev[:, K.B_GAP_AFTER]
        with np.errstate(invalid="ignore"):
            gap_mean = np.where(np.isnan(gb), ga, np.where(np.isnan(ga), gb, 0.5 * (gb + ga)))
        blades = EventChunk(self.outputs[0], {
            "index": bev[:, K.B_INDEX].astype(np.int64), "code_blade": bev[:, K.B_CODE].copy(),
            "gap_mean": gap_mean, "frac": bev[:, K.B_FRAC].copy(), "gap_before": gb.copy(),
            "gap_after": ga.copy(), "flags": bev[:, K.B_FLAGS].astype(np.int64),
            "opr_ref": bev[:, K.B_OPR_REF].copy(), "opr_period": bev[:, K.B_OPR_T].copy(),
            "opr_count": bev[:, K.B_OPR_N].copy()}, rate, int(wm), "BladePassages", org, "code")
        gaps = EventChunk(self.outputs[1], {"index": gev[:, 0].astype(np.int64), "code_gap": gev[:, 2].copy()},
                          rate, int(wm), "BladePassages", org, "code")
        out = [blades, gaps]
        if len(dec):
            s0 = int(dec[0, 0]) // self.decim
            r = rate / self.decim
            out.append(Chunk(self.outputs[2], s0, r, dec[:, 1].astype(np.float32), "code", org))
            out.append(Chunk(self.outputs[3], s0, r, dec[:, 2].astype(np.float32), "code", org))
        return out
