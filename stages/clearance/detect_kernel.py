"""The passage detection kernel: blade passages and gap codes on a probe's code stream, with
the fits of :mod:`.fits` and the once-per-revolution edges.

The thresholds are relative to the current gap, so a drifting baseline does not move them: a
blade starts when the code falls ``enter·D`` below the running maximum of the gap (``D``: the
mean dip depth of the last passages, so dips may shrink tenfold) and ends when it has recovered
``exit`` of the way from the blade's running minimum back to that gap maximum (hysteresis: one
detection per passage). Acquisition (at the start, after a gap in the input, or when nothing
passed for LOST_AFTER_PERIODS blade periods) arms once the code has spanned ``min_span`` codes.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from pipeline.settings import state_record

from . import flags as F
from .detect_blade import (ACQUIRE, BLADE_EVENT, GAP_EVENT, IN_BLADE, IN_GAP, MIN_FIT_HALF, blade_exit, emit_blade,
                           lose_track)
from .fits import SHAPE_STEPS

LOST_AFTER_PERIODS = 4     # no transition for this many blade periods: back to acquisition

#: settings of :func:`detect_kernel` (from :class:`.settings.DetectSettings`; records of type
#: np.record, whose fields read by name in Python as in numba)
DETECT_SETTINGS = np.dtype((np.record, [
    ("enter", np.float64),       # a blade starts this fraction of D below the gap's maximum
    ("exit", np.float64),        # ... and ends this fraction of the way back to it
    ("min_span", np.float64),    # codes the input must span to arm the detection
    ("fit_blade", np.float64),   # half-width of the blade's parabola, fraction of its width
    ("fit_gap", np.float64),     # half-width of the gap's parabola, fraction of its length
    ("opr_high", np.float64),    # once-per-revolution TTL: a rising edge above this, V
    ("opr_low", np.float64),     # ... re-armed below this, V
    ("use_opr", np.int64),       # 1: the probe has a once-per-revolution channel
    ("decim", np.int64),         # baseline and threshold every this many samples of the grid
    ("dip_p", np.float64),       # the dip exponent p; 0: parabola fits only
    ("dip_table", np.float64, (2, SHAPE_STEPS + 1)),  # fits.shape_table(dip_p)
]))

#: state of :func:`detect_kernel`
DETECT_STATE = np.dtype((np.record, [
    ("mode", np.int64),              # ACQUIRE, IN_GAP or IN_BLADE
    ("region", np.int64),            # first sample of the current gap or blade
    ("ext_idx", np.int64),           # sample of the region's extreme so far
    ("ext_val", np.float64),         # the region's extreme so far: maximum of a gap, minimum of a blade
    ("top", np.float64),             # acquiring: the maximum so far; in a blade: its gap's maximum
    ("bottom", np.float64),          # acquiring: the minimum so far
    ("depth", np.float64),           # D, the mean dip depth
    ("period", np.float64),          # blade period, samples (0: not measured yet)
    ("rejects", np.int64),           # blade intervals in a row off the period
    ("last_pos", np.float64),        # position of the last blade (NaN: none since acquiring)
    ("gap_whole", np.int64),         # 1: the current gap began at a blade's exit
    ("gap_stored", np.int64),        # 1: the last whole gap waits for the blade after it to end:
    ("gap_lo", np.int64),            # its first sample,
    ("gap_hi", np.int64),            # the first sample after it,
    ("gap_ext_idx", np.int64),       # its highest sample
    ("gap_ext_val", np.float64),     # and that sample's code
    ("pending", np.int64),           # 1: a blade waits for the gap after it
    ("pend_pos", np.float64),        # the waiting blade: position (fitted, absolute index),
    ("pend_code", np.float64),       # fitted C_I,
    ("pend_gap", np.float64),        # code of the gap before it,
    ("pend_flags", np.int64),        # flags,
    ("pend_opr_ref", np.float64),    # the last once-per-revolution edge before it,
    ("pend_opr_period", np.float64),  # the revolution period then (the one ending at the edge), samples,
    ("pend_opr_period0", np.float64),  # the one before it,
    ("pend_opr_count", np.float64),  # and the edge's revolution count (NaN: no edge yet)
    ("opr_prev", np.float64),        # the last once-per-revolution sample of the last chunk
    ("opr_high", np.int64),          # 1: the pulse is high (an edge was seen, not yet re-armed)
    ("edge1", np.float64),           # the last four rising edges, newest first (NaN: none)
    ("edge2", np.float64),
    ("edge3", np.float64),
    ("edge4", np.float64),
    ("count1", np.int64),            # their revolution counts
    ("count2", np.int64),
    ("count3", np.int64),
    ("count4", np.int64),
]))

#: the detector's levels on the output grid: the state before sample ``index``
LEVELS = np.dtype([("index", np.int64), ("baseline", np.float64), ("threshold", np.float64)], align=True)


def new_state() -> np.ndarray:
    """The detector's state before any sample (one DETECT_STATE record)."""
    nan = np.nan
    return state_record(DETECT_STATE, top=nan, bottom=nan, last_pos=nan, pend_gap=nan,
                        edge1=nan, edge2=nan, edge3=nan, edge4=nan).base


@njit(cache=True, nogil=True)
def detect_kernel(x, start, opr, jumped, settings, state, ring):
    """Blade passages, gap codes and the detector's levels on a chunk of a code stream.

    At each blade's exit a parabola over ``±fit_blade·width`` samples around its lowest sample
    gives C_I, refined by the dip-shape fit when ``dip_p`` is set; then a parabola over
    ``±fit_gap·length`` samples of the gap before it gives the code midway between the two
    blades' fitted centres (position II; blades off their nominal pitch move it). A blade is
    emitted with the gap codes on both sides once the blade after it ends; it carries the last
    once-per-revolution edge before it, the revolution periods and the edge's count.

    Parameters
    ----------
    x : ndarray
        Codes of samples ``start, start + 1, ...``; NaN samples (untrusted) are skipped.
    start : int
        Global index of ``x[0]``.
    opr : ndarray
        Once-per-revolution TTL samples aligned with ``x`` (read only if ``prm["use_opr"]``).
    jumped : bool
        ``x`` follows a gap in the input: the waiting blade loses its gap after, and the
        detection re-acquires.
    prm : ndarray of one DETECT_SETTINGS record
    state : ndarray of one DETECT_STATE record
        Updated: every field.
    ring : ndarray of float64
        The last ``len(ring)`` samples (a power of two, longer than a blade and its fit), by
        global index; updated.

    Returns
    -------
    blades : ndarray of BLADE_EVENT
        The blades whose gap after ended (or was lost) in this chunk.
    gaps : ndarray of GAP_EVENT
        The gap codes fitted in this chunk.
    levels : ndarray of LEVELS
        The gap maximum the thresholds refer to (baseline) and the current threshold (blade
        entry in a gap, blade exit in a blade), at each multiple of ``prm["decim"]`` in the chunk.
    held : int
        The first sample whose events are not final yet (a blade in progress or waiting for
        its gap after), or -1.
    """
    prm, st = settings[0], state[0]
    n = len(x)
    f_in, f_out, min_span = prm.enter, prm.exit, prm.min_span
    opr_hi, opr_lo, use_opr, decim = prm.opr_high, prm.opr_low, prm.use_opr, prm.decim
    mask = len(ring) - 1
    blades = np.empty(n // 2 + 2, BLADE_EVENT)
    gaps = np.empty(n // 2 + 2, GAP_EVENT)
    next_level = ((start + decim - 1) // decim) * decim
    n_levels = 0 if next_level >= start + n else (start + n - 1 - next_level) // decim + 1
    levels = np.empty(n_levels, LEVELS)
    nb = 0
    ng = 0
    nl = 0
    if jumped:
        nb = lose_track(blades, nb, st, float(x[0]))
    # the fields the loop reads at every sample, as locals (stored back after it, and before a
    # helper that reads them)
    mode, region, ext_idx, ext_val = st["mode"], st["region"], st["ext_idx"], st["ext_val"]
    top, bottom, depth, period = st["top"], st["bottom"], st["depth"], st["period"]
    # the pulse's next transition: above opr_high while low, below opr_low while high
    high = st.opr_high
    thr, sgn = (opr_lo, -1.0) if high else (opr_hi, 1.0)
    # the current region's way out (a blade's start in a gap, its end in a blade) and the sample
    # after which nothing passed for too long
    out = ext_val - f_in * depth if mode == IN_GAP else ext_val + f_out * (top - ext_val)
    lost = region + LOST_AFTER_PERIODS * period if period > 0 else np.inf
    for k in range(n):
        i = start + k
        v = float(x[k])
        ring[i & mask] = v
        if i == next_level:  # the state before sample i, on the global grid
            next_level += decim
            lv = levels[nl]
            lv["index"] = i
            lv["baseline"] = ext_val if mode == IN_GAP else top
            if mode == IN_GAP:
                lv["threshold"] = ext_val - f_in * depth
            elif mode == IN_BLADE:
                lv["threshold"] = ext_val + f_out * (top - ext_val)
            else:
                lv["threshold"] = bottom + f_in * (top - bottom)
            nl += 1
        if use_opr:
            o = float(opr[k])
            if (o - thr) * sgn > 0.0:
                _opr_edge(st, prm, o, float(opr[k - 1]) if k > 0 else st.opr_prev, i)
                high = st.opr_high
                thr, sgn = (opr_lo, -1.0) if high else (opr_hi, 1.0)
        if v != v:  # an untrusted sample (NaN from the source's checks): no state update
            continue
        if mode == IN_GAP:
            if v > ext_val:
                ext_val = v
                ext_idx = i
                out = v - f_in * depth
            if i > lost:
                nb = lose_track(blades, nb, st, v)
                mode, top, bottom = ACQUIRE, v, v
            elif v < out:  # the gap ends, a blade begins
                st.gap_stored = st.gap_whole
                st.gap_lo, st.gap_hi, st.gap_ext_idx, st.gap_ext_val = region, i, ext_idx, ext_val
                top = ext_val
                mode, region, ext_idx, ext_val = IN_BLADE, i, i, v
                out = v + f_out * (top - v)
                lost = i + LOST_AFTER_PERIODS * period if period > 0 else np.inf
        elif mode == IN_BLADE:
            if v < ext_val:
                ext_val = v
                ext_idx = i
                out = v + f_out * (top - v)
            if i > lost:
                nb = lose_track(blades, nb, st, v)
                mode, top, bottom = ACQUIRE, v, v
            elif v > out:  # the blade ends, a gap begins
                st["region"], st["ext_idx"], st["ext_val"], st["top"] = region, ext_idx, ext_val, top
                st["depth"], st["period"] = depth, period
                nb, ng = blade_exit(ring, st, prm, i, blades, nb, gaps, ng)
                depth, period = st["depth"], st["period"]
                mode, region, ext_idx, ext_val = IN_GAP, i, i, v
                out = v - f_in * depth
                lost = i + LOST_AFTER_PERIODS * period if period > 0 else np.inf
                st["gap_whole"] = 1
        else:  # ACQUIRE
            if top != top:
                top = v
                bottom = v
            top = max(top, v)
            bottom = min(bottom, v)
            span = top - bottom
            if span > min_span and v > bottom + f_out * span:
                depth = span
                mode, region, ext_idx, ext_val = IN_GAP, i, i, v
                out = v - f_in * depth
                lost = i + LOST_AFTER_PERIODS * period if period > 0 else np.inf
                st["gap_whole"] = 0
    st["mode"], st["region"], st["ext_idx"], st["ext_val"] = mode, region, ext_idx, ext_val
    st["top"], st["bottom"], st["depth"], st["period"] = top, bottom, depth, period
    if use_opr and n:
        st.opr_prev = opr[n - 1]
    held = -1
    if mode == IN_BLADE:
        held = region
    if st["pending"]:
        p = math.floor(st["pend_pos"] + 0.5)
        held = p if held < 0 else min(held, p)
    return blades[:nb], gaps[:ng], levels[:nl], held


@njit(cache=True, nogil=True)
def detect_finish(settings, state, ring, end):
    """The blades still open when the stream ends before sample ``end``: the one in progress,
    if its lowest sample lies at least MIN_FIT_HALF samples before the end (its dip is whole
    enough to fit), and the one waiting for its gap after; both without that gap.

    Parameters
    ----------
    settings, state, ring
        As :func:`detect_kernel`; ``state`` is updated.
    end : int
        The first sample after the stream.

    Returns
    -------
    ndarray of BLADE_EVENT
    """
    prm, st = settings[0], state[0]
    blades = np.empty(2, BLADE_EVENT)
    nb = 0
    if st.mode == IN_BLADE and st.ext_idx + MIN_FIT_HALF < end:
        nb, _ = blade_exit(ring, st, prm, end, blades, nb, np.empty(1, GAP_EVENT), 0)
        st.mode = ACQUIRE
    if st.pending:
        nb = emit_blade(blades, nb, st, np.nan, F.NO_GAP_AFTER)
        st.pending = 0
    return blades[:nb]


@njit(cache=True, nogil=True)
def _opr_edge(st, prm, o, prev, i):
    """A once-per-revolution transition at sample ``i`` (value ``o``, ``prev`` before it): a
    rising edge (sub-sample position, at the mid level) and its count, or the fall that
    re-arms it.

    The count advances by the number of revolutions since the last edge (by timing), so edges
    lost in a gap of the input do not shift the revolution numbers.
    """
    if st["opr_high"] == 0 and o > prm["opr_high"]:
        mid = 0.5 * (prm["opr_high"] + prm["opr_low"])
        pos = i - 1 + (mid - prev) / (o - prev) if prev < mid else float(i)
        count = 1
        if st["edge1"] == st["edge1"] and st["edge2"] == st["edge2"]:
            period = (st["edge1"] - st["edge2"]) / (st["count1"] - st["count2"])
            count = max(1, math.floor((pos - st["edge1"]) / period + 0.5))
        st["edge4"], st["edge3"], st["edge2"], st["edge1"] = st["edge3"], st["edge2"], st["edge1"], pos
        st["count4"], st["count3"], st["count2"] = st["count3"], st["count2"], st["count1"]
        st["count1"] = (st["count2"] if st["edge2"] == st["edge2"] else 0) + count
        st["opr_high"] = 1
    elif st["opr_high"] == 1 and o < prm["opr_low"]:
        st["opr_high"] = 0


