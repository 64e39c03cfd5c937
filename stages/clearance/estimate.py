"""Stage: clearance per passage through the inverted circuit transfer (seed 001 eq. 5/7) and the
calibration curves, the sensor temperature indicator and per-blade means."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.interpolate import PchipInterpolator

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from pipeline import Chunk, EventChunk, Stage
from pipeline.rig import ProbeRig
from pipeline.settings import settings_record, state_record

from . import flags as F
from .circuit import invert_code
from .settings import EstimateSettings

TEMPERATURE_RATE_HZ = 1000.0  # rate of /temperature: means over windows of 1 ms

#: settings of the estimator's kernels (from the rig and :class:`.settings.EstimateSettings`)
ESTIMATE_SETTINGS = np.dtype([
    ("d", np.float64),               # L_d*/L0 of the circuit (eq. 5)
    ("k", np.float64),               # K of the circuit, codes (eq. 5)
    ("blades", np.int64),            # N, blades on the rotor
    ("revs_per_block", np.int64),    # per-blade means over blocks of this many revolutions
    ("decim", np.int64),             # temperature windows of this many samples (0: rate unknown yet)
], align=True)
#: state of :func:`window_mean_kernel`
WINDOW_STATE = np.dtype([
    ("end", np.int64),       # end of the open window on the global grid (-1: before the first event)
    ("sum", np.float64),     # sum and count of the finite values in it
    ("count", np.int64),
], align=True)
#: state of :func:`block_mean_kernel` (with one BLADE_SUMS per blade)
BLOCK_STATE = np.dtype([
    ("block", np.int64),       # the open block of revolutions (-1: none yet)
    ("last_index", np.int64),  # sample of its last passage
], align=True)
#: one blade's sums in the open block
BLADE_SUMS = np.dtype([("clearance", np.float64), ("delta_code", np.float64), ("count", np.int64)],
                      align=True)
#: one blade's means over a block of revolutions
BLADE_MEAN = np.dtype([("index", np.int64), ("blade", np.int32), ("revolution", np.int64),
                       ("clearance", np.float64), ("delta_code", np.float64)], align=True)


class CalibrationInverse(NamedTuple):
    """The calibration of a probe as the estimator uses it."""

    breaks: np.ndarray        # the PCHIP of clearance against Δq: breakpoints (Δq, increasing)
    coefs: np.ndarray         # and coefficients (scipy PPoly layout, [4, len(breaks) - 1])
    clearance_mm: np.ndarray  # the calibration's clearances
    gap_l: np.ndarray         # l_II = -q_II of its gap codes (a = 0), at each clearance


def calibration_inverse(probe: ProbeRig) -> CalibrationInverse:
    """Clearance against Δq = q_II - q_I, and the gap's l_II(y).

    q = a - l per code (:func:`.circuit.invert_code`); the calibration is at nominal
    temperature, so its Δq is the same function of clearance at any ``a``. The rig's check
    (``CHAIN.check``) made sure Δq is monotone in clearance.
    """
    clearance_mm, code_blade, code_gap = probe.calibration.arrays()
    d, k = probe.ld_over_l0, probe.circuit_gain_codes
    qi, qii = invert_code(code_blade, d, k), invert_code(code_gap, d, k)
    dq = qii - qi
    order = np.argsort(dq)
    p = PchipInterpolator(dq[order], clearance_mm[order])
    return CalibrationInverse(np.ascontiguousarray(p.x), np.ascontiguousarray(p.c), clearance_mm, -qii)


@njit(cache=True, nogil=True)
def pchip_eval(x, breaks, coefs):
    """A piecewise cubic at one point.

    Parameters
    ----------
    x : float
    breaks : ndarray of float64, shape (m,)
        Increasing breakpoints.
    coefs : ndarray of float64, shape (4, m - 1)
        Coefficients in scipy's ``PPoly`` layout (highest power first).

    Returns
    -------
    float
        The cubic at ``x``; NaN outside ``[breaks[0], breaks[-1]]``.
    """
    if not (x >= breaks[0] and x <= breaks[-1]):
        return np.nan
    j = np.searchsorted(breaks, x, side="right") - 1
    if j >= len(breaks) - 1:
        j = len(breaks) - 2
    dx = x - breaks[j]
    return ((coefs[0, j] * dx + coefs[1, j]) * dx + coefs[2, j]) * dx + coefs[3, j]


@njit(cache=True, nogil=True)
def clearance_kernel(code_blade, gap_before, gap_after, prm, breaks, coefs):
    """Clearance per passage: Δq = mean(q_II) − q_I, exactly free of ``a``, through the
    calibration.

    Parameters
    ----------
    code_blade, gap_before, gap_after : ndarray of float64
        C_I and the gap codes on both sides of each passage (NaN: none).
    prm : ESTIMATE_SETTINGS record
        Reads ``d`` and ``k``.
    breaks, coefs : ndarray
        The monotone (PCHIP) inverse of the calibration, clearance against Δq
        (:class:`CalibrationInverse`).

    Returns
    -------
    clearance : ndarray of float64
        mm; NaN without a gap code or outside the calibration.
    q_gap : ndarray of float64
        The mean gap q_II (for the temperature indicator); NaN without a gap code.
    flags : ndarray of int64
        OUT_OF_RANGE where Δq is outside the calibration.
    """
    d, k = prm["d"], prm["k"]
    n = len(code_blade)
    y = np.empty(n)
    qgap = np.empty(n)
    flags = np.zeros(n, dtype=np.int64)
    for e in range(n):
        qi = invert_code(code_blade[e], d, k)
        s = 0.0
        m = 0
        if gap_before[e] == gap_before[e]:
            s += invert_code(gap_before[e], d, k)
            m += 1
        if gap_after[e] == gap_after[e]:
            s += invert_code(gap_after[e], d, k)
            m += 1
        if m == 0:
            y[e] = np.nan
            qgap[e] = np.nan
            continue
        qgap[e] = s / m
        y[e] = pchip_eval(qgap[e] - qi, breaks, coefs)
        if y[e] != y[e]:
            flags[e] = F.OUT_OF_RANGE
    return y, qgap, flags


@njit(cache=True, nogil=True)
def window_mean_kernel(index, value, watermark, prm, st):
    """Mean of ``value`` over each window [g − decim, g) of the global grid g = m·decim.

    Parameters
    ----------
    index : ndarray of int64
        Sample index of each event, increasing.
    value : ndarray of float64
        Its value (NaN: left out).
    watermark : int
        Every event before this sample is known.
    prm : ESTIMATE_SETTINGS record
        Reads ``decim``.
    st : WINDOW_STATE record
        Updated: every field.

    Returns
    -------
    ends : ndarray of int64
        The end g of each window closed: those whose end the watermark or a later event reached.
    means : ndarray of float64
        The mean in each (NaN for a window without events).
    """
    decim = prm["decim"]
    n = len(index)
    cap = n + 2
    if st["end"] >= 0:
        cap += max(0, (watermark - st["end"]) // decim + 1)
    else:
        cap += 1
    ends = np.empty(cap, dtype=np.int64)
    means = np.empty(cap)
    m = 0
    for e in range(n):
        i = index[e]
        if st["end"] < 0:
            st["end"] = (i // decim + 1) * decim
        ends, means, m = _close_windows(i, decim, st, ends, means, m)
        if value[e] == value[e]:
            st["sum"] += value[e]
            st["count"] += 1
    ends, means, m = _close_windows(watermark, decim, st, ends, means, m)
    return ends[:m], means[:m]


@njit(cache=True, nogil=True)
def _close_windows(until, decim, st, ends, means, m):
    """Emit the mean of every open window whose end is at or before ``until`` (growing the
    outputs as needed); returns them and their new length."""
    while st["end"] >= 0 and st["end"] <= until:
        if m >= len(ends):
            ends = np.concatenate((ends, np.empty(len(ends), dtype=np.int64)))
            means = np.concatenate((means, np.empty(len(means))))
        ends[m] = st["end"]
        means[m] = st["sum"] / st["count"] if st["count"] > 0 else np.nan
        st["sum"] = 0.0
        st["count"] = 0
        st["end"] += decim
        m += 1
    return ends, means, m


@njit(cache=True, nogil=True)
def block_mean_kernel(index, blade, rev, y, dc, prm, st, sums):
    """Per-blade means of clearance and ΔC over blocks of ``revs_per_block`` revolutions.

    A block is emitted (one row per blade) when the first passage of a later block comes.

    Parameters
    ----------
    index, blade, rev : ndarray
        Sample index, blade and revolution of each passage (−1: unnumbered, left out).
    y, dc : ndarray of float64
        Its clearance (NaN: left out) and ΔC.
    prm : ESTIMATE_SETTINGS record
        Reads ``blades`` and ``revs_per_block``.
    st : BLOCK_STATE record
        Updated: every field.
    sums : ndarray of BLADE_SUMS, one per blade
        The open block's sums; updated.

    Returns
    -------
    ndarray of BLADE_MEAN
        Per blade of each block closed: the block's last passage index, the blade, the block's
        first revolution and the means (NaN for a blade without a passage).
    """
    blades, revs = prm["blades"], prm["revs_per_block"]
    n = len(index)
    out = np.empty((n // blades + 2) * blades, BLADE_MEAN)
    m = 0
    for e in range(n):
        if blade[e] < 0 or rev[e] < 0:
            continue
        blk = rev[e] // revs
        if st["block"] >= 0 and blk != st["block"]:
            for b in range(blades):
                s = sums[b]
                row = out[m]
                row["index"] = st["last_index"]
                row["blade"] = b
                row["revolution"] = st["block"] * revs
                row["clearance"] = s["clearance"] / s["count"] if s["count"] > 0 else np.nan
                row["delta_code"] = s["delta_code"] / s["count"] if s["count"] > 0 else np.nan
                s["clearance"] = 0.0
                s["delta_code"] = 0.0
                s["count"] = 0
                m += 1
        st["block"] = blk
        st["last_index"] = index[e]
        if y[e] == y[e]:
            s = sums[blade[e]]
            s["clearance"] += y[e]
            s["delta_code"] += dc[e]
            s["count"] += 1
    return out[:m]


class ClearanceEstimator(Stage):
    """``/clearance/<p>/delta_code`` -> ``/clearance/<p>/passages`` (the contract result),
    ``/clearance/<p>/temperature`` (sensor temperature indicator ``a`` = q_II + l_II(y) from the gap
    codes, means at TEMPERATURE_RATE_HZ on the global grid) and ``/clearance/<p>/blade_mean``
    (per-blade means over blocks of ``summary_revolutions`` revolutions).
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs = (f"{p}/delta_code",)
        self.outputs = (f"{p}/passages", f"{p}/temperature", f"{p}/blade_mean")
        self.settings = settings_record(
            ESTIMATE_SETTINGS, d=probe.ld_over_l0, k=probe.circuit_gain_codes, blades=probe.blades,
            revs_per_block=probe.setting(EstimateSettings).summary_revolutions, decim=0)
        self.cal = calibration_inverse(probe) if probe.calibration is not None else None
        self.window = state_record(WINDOW_STATE, end=-1)
        self.block = state_record(BLOCK_STATE, block=-1)
        self.sums = np.zeros(probe.blades, BLADE_SUMS)

    def process(self, ev: EventChunk) -> list:
        f = ev.fields
        prm = self.settings
        if not prm["decim"]:
            prm["decim"] = max(1, round(ev.rate_hz / TEMPERATURE_RATE_HZ))
        n = len(ev)
        if self.cal is None:
            y, a = np.full(n, np.nan), np.full(n, np.nan)
            flags = f["flags"] | F.NO_CALIBRATION
        else:
            y, qgap, fl = clearance_kernel(f["c_blade"], f["gap_before"], f["gap_after"], prm,
                                           self.cal.breaks, self.cal.coefs)
            flags = f["flags"] | fl
            y[(flags & F.NOT_FITTED) != 0] = np.nan  # an extreme not fitted
            a = qgap + np.interp(y, self.cal.clearance_mm, self.cal.gap_l)
        org, rate = ev.origin_ns, ev.rate_hz
        passages = EventChunk(self.outputs[0], {
            "index": f["index"], "blade": f["blade"], "revolution": f["revolution"],
            "code_blade": f["c_blade"], "code_gap": f["c_gap"], "delta_code": f["delta_code"],
            "clearance_mm": y, "flags": flags}, rate, ev.stop, "BladePassages", org, "mm")
        out = [passages]
        ends, means = window_mean_kernel(f["index"], a, ev.stop, prm, self.window)
        if len(ends):
            decim = int(prm["decim"])
            out.append(Chunk(self.outputs[1], int(ends[0]) // decim, rate / decim, means, "", org))
        rows = block_mean_kernel(f["index"], f["blade"], f["revolution"], y, f["delta_code"], prm,
                                 self.block, self.sums)
        out.append(EventChunk(self.outputs[2], {
            "index": rows["index"].copy(), "blade": rows["blade"].copy(),
            "revolution": rows["revolution"].copy(), "clearance_mm": rows["clearance"].copy(),
            "delta_code": rows["delta_code"].copy()}, rate, ev.stop, "BladePassages", org, "mm"))
        return out
