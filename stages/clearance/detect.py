"""Stage: blade passages and gap codes on a probe's code stream (over
:func:`.detect_kernel.detect_kernel`)."""

from __future__ import annotations

import numpy as np

from pipeline import Chunk, EventChunk, Stage
from pipeline.rig import ProbeRig
from pipeline.settings import settings_record
from pipeline.stage import Continuity

from .detect_kernel import DETECT_SETTINGS, detect_finish, detect_kernel, new_state
from .fits import shape_table
from .settings import DetectSettings

BASELINE_RATE_HZ = 10_000.0  # rate of /baseline and /threshold (a display of the thresholds)
RING = 1 << 14               # samples of history for the fits: a power of two, longer than any blade


def detect_settings(probe: ProbeRig) -> np.ndarray:
    """The kernel's settings (one DETECT_SETTINGS record) of ``probe`` (``decim`` 0 until the
    code's rate is known)."""
    s = probe.setting(DetectSettings)
    return settings_record(DETECT_SETTINGS, enter=s.detect_enter, exit=s.detect_exit,
                           min_span=s.min_dip_codes(probe.circuit_gain_codes),
                           fit_blade=s.fit_blade_fraction, fit_gap=s.fit_gap_fraction,
                           opr_high=s.opr_high_v, opr_low=s.opr_low_v,
                           use_opr=probe.opr_topic is not None, decim=0,
                           dip_p=s.dip_shape_exponent, dip_table=shape_table(s.dip_shape_exponent)).base


class PassageDetector(Stage):
    """``/<probe>/code`` (and the once-per-revolution channel, if the rig names one) ->

    ``/clearance/<p>/blade_extremes`` (one event per blade passage: the fitted C_I; in memory
    also the fitted gap codes before and after it and the once-per-revolution reference),
    ``/clearance/<p>/gap_extremes`` (fitted C_II of each gap), ``/clearance/<p>/baseline`` and
    ``/clearance/<p>/threshold`` (the gap maximum the thresholds refer to and the current
    threshold: blade entry in a gap, blade exit in a blade; at BASELINE_RATE_HZ on the global
    sample grid).
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs = (probe.topic,) + ((probe.opr_topic,) if probe.opr_topic else ())
        self.outputs = (f"{p}/blade_extremes", f"{p}/gap_extremes", f"{p}/baseline", f"{p}/threshold")
        self.settings = detect_settings(probe)
        self.state = new_state()
        self.ring = np.zeros(RING)
        self.continuity = Continuity()
        self.grid = (1.0, 0)   # the code's rate and origin, once seen

    def process(self, code: Chunk, opr: Chunk | None = None) -> list:
        prm = self.settings[0]
        if not prm.decim:
            prm.decim = max(1, round(code.rate_hz / BASELINE_RATE_HZ))
        self.grid = (code.rate_hz, code.origin_ns)
        jumped = self.continuity.gap(code)
        o = opr.samples if opr is not None else np.empty(0, np.float32)
        blades, gaps, levels, held = detect_kernel(code.samples, code.start, o, jumped, self.settings,
                                                   self.state, self.ring)
        stop = self.continuity.next_start or 0
        if held >= 0:
            stop = min(stop, held)
        rate, org = code.rate_hz, code.origin_ns
        gap_events = EventChunk(self.outputs[1], {"index": gaps["index"].copy(),
                                                  "code_gap": gaps["code"].copy()},
                                rate, int(stop), "BladePassages", org, "code")
        out = [self._blades(blades, int(stop)), gap_events]
        if len(levels):
            decim = int(prm.decim)
            s0 = int(levels["index"][0]) // decim
            r = rate / decim
            out.append(Chunk(self.outputs[2], s0, r, levels["baseline"].astype(np.float32), "code", org))
            out.append(Chunk(self.outputs[3], s0, r, levels["threshold"].astype(np.float32), "code", org))
        return out

    def finish(self) -> list:
        """The last blades, cut by the end of the stream (:func:`.detect_kernel.detect_finish`)."""
        if self.continuity.next_start is None:
            return []
        end = self.continuity.next_start
        return [self._blades(detect_finish(self.settings, self.state, self.ring, end), end)]

    def _blades(self, blades: np.ndarray, stop: int) -> EventChunk:
        """The blade events as ``/blade_extremes``: the fitted C_I, the gap codes before and after
        and their mean, the flags and the once-per-revolution reference."""
        gb, ga = blades["gap_before"], blades["gap_after"]
        with np.errstate(invalid="ignore"):
            gap_mean = np.where(np.isnan(gb), ga, np.where(np.isnan(ga), gb, 0.5 * (gb + ga)))
        rate, org = self.grid
        return EventChunk(self.outputs[0], {
            "index": blades["index"].copy(), "code_blade": blades["code"].copy(), "gap_mean": gap_mean,
            "frac": blades["frac"].copy(), "gap_before": gb.copy(), "gap_after": ga.copy(),
            "flags": blades["flags"].copy(), "opr_ref": blades["opr_ref"].copy(),
            "opr_period": blades["opr_period"].copy(), "opr_period0": blades["opr_period0"].copy(),
            "opr_count": blades["opr_count"].copy()}, rate, stop, "BladePassages", org, "code")
