"""The per-blade work of the passage detector (:mod:`.detect_kernel`): a blade's fitted C_I and
position at its exit, the gap code before it (position II), and the blade events.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from . import flags as F
from .fits import fit_dip, fit_extremum, fit_value_at

# --- tuning -----------------------------------------------------------------------------------
MIN_FIT_HALF = 2           # parabola fits span at least ±this many samples
DIP_FIT_FRACTION = 0.2     # the dip-shape fit spans ±this fraction of the blade's width ...
DIP_FIT_MIN_HALF = 3       # ... and at least ±this many samples
DIP_FIT_MAX_SHIFT = 1.0    # the shape fit is kept only within this many samples of the parabola ...
DIP_FIT_MAX_CHANGE = 0.03  # ... and this fraction of the dip depth (else it did not converge)
DEPTH_GAIN = 0.2           # D follows each fitted dip depth by this fraction (~5 passages)
PERIOD_LOW, PERIOD_HIGH = 0.6, 1.4  # a blade interval within these multiples of the period ...
PERIOD_GAIN = 0.05         # ... moves the period by this fraction of the difference (~20 blades)
PERIOD_RESTARTS = 3        # this many intervals in a row outside them restart the period
# --- modes of the detector --------------------------------------------------------------------
ACQUIRE, IN_GAP, IN_BLADE = 0, 1, 2

#: one detected blade passage
BLADE_EVENT = np.dtype([
    ("index", np.int64),          # sample nearest the fitted blade centre
    ("frac", np.float64),         # fitted centre - index, samples
    ("code", np.float64),         # fitted C_I
    ("gap_before", np.float64),   # code of the gap before (NaN: none)
    ("gap_after", np.float64),    # code of the gap after (NaN: none)
    ("flags", np.int64),          # bits of :mod:`.flags`
    ("opr_ref", np.float64),      # the last once-per-revolution edge before it (NaN: none)
    ("opr_period", np.float64),   # the period of the revolution ending at that edge, samples (NaN: unknown)
    ("opr_period0", np.float64),  # the period of the one before (NaN: unknown)
    ("opr_count", np.float64),    # that edge's revolution count, from 1 (NaN: no edge)
], align=True)
#: one gap code (position II)
GAP_EVENT = np.dtype([("index", np.int64), ("code", np.float64)], align=True)


@njit(cache=True, nogil=True, inline="always")
def fit_gap(ring, prm, i, region, c, c_code, middle):
    """(index, code, flags) of the gap from sample ``region`` to ``i`` (its highest sample
    ``c``, of code ``c_code``): the code at its ``middle`` (the previous blade + half a period;
    NaN: unknown), not its extreme, where the fit there fits in the gap: a drifting baseline
    tilts the flat gap and moves its extreme, not the code at its centre (position II). Else the
    fitted maximum, else the highest sample (flagged GAP_FIT)."""
    h = max(MIN_FIT_HALF, int(prm["fit_gap"] * (i - region) + 0.5))
    if region + h <= middle <= i - 1 - h:
        cm = int(middle + 0.5)
        code, left_out = fit_value_at(ring, cm - h, cm + h, middle)
        pos = middle
        ok = code == code
    else:
        lo = max(c - h, region, i - len(ring) + 1)
        hi = min(c + h, i - 1)
        ok, pos, code, _, left_out = fit_extremum(ring, lo, hi, c, c_code, -1.0)
    flags = F.UNTRUSTED if left_out else 0
    if not ok:
        flags |= F.GAP_FIT
        pos, code = float(c), c_code
    return math.floor(pos + 0.5), code, flags


@njit(cache=True, nogil=True, inline="always")
def blade_exit(ring, st, prm, i, blades, nb, gaps, ng):
    """The blade that ends before sample ``i``: its fitted C_I and position, then the code of the
    gap before it (midway between the waiting blade and this one), with which the waiting blade
    is emitted; this one waits (``pending``) for the gap after it. The dip depth D and the blade
    period follow it. Returns the new numbers of blades and gaps."""
    c = st["ext_idx"]
    width = i - st["region"]
    h = max(MIN_FIT_HALF, int(prm["fit_blade"] * width + 0.5))
    lo = max(c - h, st["region"], i - len(ring) + 1)
    hi = min(c + h, i)
    ok, pos, code, curvature, left_out = fit_extremum(ring, lo, hi, c, st["ext_val"], 1.0)
    if ok and prm["dip_p"] > 0.0:
        hd = max(DIP_FIT_MIN_HALF, int(DIP_FIT_FRACTION * width + 0.5))
        ok2, pos2, code2 = fit_dip(ring, max(c - hd, st["region"], i - len(ring) + 1), min(c + hd, i),
                                   (pos, code, curvature), st["top"], prm["dip_p"], prm["dip_table"])
        near = abs(pos2 - pos) < DIP_FIT_MAX_SHIFT
        if ok2 and near and abs(code2 - code) < DIP_FIT_MAX_CHANGE * (st["top"] - code):
            pos, code = pos2, code2
    gap_code, gap_flags = np.nan, 0
    if st.gap_stored and st.pending:
        g = gaps[ng]
        g["index"], gap_code, gap_flags = fit_gap(ring, prm, st.gap_hi, st.gap_lo, st.gap_ext_idx,
                                                    st.gap_ext_val, 0.5 * (st.pend_pos + pos))
        g["code"] = gap_code
        ng += 1
    st.gap_stored = 0
    if st.pending:
        nb = emit_blade(blades, nb, st, gap_code, gap_flags if gap_code == gap_code else F.NO_GAP_AFTER)
    flags = gap_flags | (F.UNTRUSTED if left_out else 0)
    if not ok:
        flags |= F.BLADE_FIT
    if gap_code != gap_code:
        flags |= F.NO_GAP_BEFORE
    st["pend_code"] = code
    st["pend_pos"] = pos
    st["pend_gap"] = gap_code
    st["pend_flags"] = flags
    # the last once-per-revolution edge before the blade, and the periods of the two
    # revolutions ending at it (per revolution where edges were lost)
    e1, e2, e3, e4 = st["edge1"], st["edge2"], st["edge3"], st["edge4"]
    c1, c2, c3, c4 = st["count1"], st["count2"], st["count3"], st["count4"]
    if not (e1 == e1 and e1 <= pos):
        e1, e2, e3, c1, c2, c3 = e2, e3, e4, c2, c3, c4
    st["pend_opr_ref"] = e1
    st["pend_opr_count"] = float(c1) if e1 == e1 else np.nan
    st["pend_opr_period"] = (e1 - e2) / (c1 - c2) if e2 == e2 else np.nan
    st["pend_opr_period0"] = (e2 - e3) / (c2 - c3) if e3 == e3 else np.nan
    st["pending"] = 1
    if ok:
        st["depth"] += DEPTH_GAIN * (st["top"] - code - st["depth"])
    if st["last_pos"] == st["last_pos"]:
        dt = pos - st["last_pos"]
        if PERIOD_LOW * st["period"] < dt < PERIOD_HIGH * st["period"]:
            st["period"] += PERIOD_GAIN * (dt - st["period"])
            st["rejects"] = 0
        else:  # a missed or doubled blade, or a wrong start: PERIOD_RESTARTS in a row restart it
            st["rejects"] += 1
            if st["period"] <= 0 or st["rejects"] >= PERIOD_RESTARTS:
                st["period"] = dt
                st["rejects"] = 0
    st["last_pos"] = pos
    return nb, ng


@njit(cache=True, nogil=True)
def lose_track(blades, nb, st, v):
    """Back to acquisition at code ``v``: the waiting blade is emitted without its gap after;
    returns the new number of blades."""
    if st["pending"]:
        nb = emit_blade(blades, nb, st, np.nan, F.NO_GAP_AFTER)
        st["pending"] = 0
    st["mode"] = ACQUIRE
    st["top"] = v
    st["bottom"] = v
    st.gap_stored = 0
    st["last_pos"] = np.nan
    return nb


@njit(cache=True, nogil=True)
def emit_blade(blades, nb, st, gap_after, extra_flags):
    """Write the waiting blade as ``blades[nb]``; returns ``nb + 1``."""
    b = blades[nb]
    pos = st["pend_pos"]
    index = math.floor(pos + 0.5)
    b["index"] = index
    b["frac"] = pos - index
    b["code"] = st["pend_code"]
    b["gap_before"] = st["pend_gap"]
    b["gap_after"] = gap_after
    b["flags"] = st["pend_flags"] | extra_flags
    b["opr_ref"] = st["pend_opr_ref"]
    b["opr_period"] = st["pend_opr_period"]
    b["opr_period0"] = st["pend_opr_period0"]
    b["opr_count"] = st["pend_opr_count"]
    return nb + 1
