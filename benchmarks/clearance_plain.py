"""The plain method of reading clearance, for the accuracy comparison of docs/clearance.md only:
raw sample extremes and the plain code difference.

C_I = the lowest sample within ±``half`` samples of each detected passage, C_II = the highest
sample between consecutive passages, ΔC = mean of the two adjacent C_II - C_I (eq. 9), and the
clearance from the calibration's ΔC curve (code_gap - code_blade) by linear interpolation: no
fit against the noise, no removal of the temperature under-compensation. Offline, vectorised.
"""

from __future__ import annotations

import numpy as np

from pipeline.rig import ProbeRig
from stages.clearance.circuit import invert_code


def plain_clearance(code: np.ndarray, index: np.ndarray, probe: ProbeRig, half: int = 3,
                    invert: bool = False) -> np.ndarray:
    """Clearance (mm) of each passage at ``index`` (sample positions in ``code``); NaN at the ends.

    ``invert``: the same raw extremes through the inverted circuit transfer (Δq instead of ΔC),
    to tell the two corrections of the chain apart.
    """
    x = code.astype(np.float64)
    index = np.asarray(index, np.int64)
    lo = np.clip(index - half, 0, len(x) - 1)
    win = lo[:, None] + np.arange(2 * half + 1)[None, :]
    blade = x[np.clip(win, 0, len(x) - 1)].min(axis=1)
    gaps = np.maximum.reduceat(x, index)[:-1] if len(index) > 1 else np.empty(0)
    gap = np.full(len(index), np.nan)
    gap[1:-1] = 0.5 * (gaps[:-1] + gaps[1:])
    cal_mm, cal_blade, cal_gap = probe.calibration.arrays()
    f = (lambda c: invert_code(c, probe.ld_over_l0, probe.circuit_gain_codes)) if invert else (lambda c: c)
    dc = f(gap) - f(blade)
    curve = f(cal_gap) - f(cal_blade)
    order = np.argsort(curve)
    y = np.interp(dc, curve[order], cal_mm[order], left=np.nan, right=np.nan)
    return y
