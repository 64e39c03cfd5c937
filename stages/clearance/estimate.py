"""Stage: the uncorrected clearance per passage through the inverted circuit transfer (seed 001
eq. 5/7) and the calibration curves, and the sensor temperature indicator."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from pipeline import Chunk, EventChunk, Stage
from pipeline.designs import kept
from pipeline.rig import ProbeRig
from pipeline.settings import settings_record, state_record

from . import flags as F
from .circuit import invert_code

TEMPERATURE_RATE_HZ = 1000.0  # rate of /temperature: means over windows of 1 ms

#: settings of the estimator's kernels (records of type np.record, whose fields read by name in
#: Python as in numba)
ESTIMATE_SETTINGS = np.dtype((np.record, [
    ("d", np.float64),               # L_d*/L0 of the circuit (eq. 5)
    ("k", np.float64),               # K of the circuit, codes (eq. 5)
    ("decim", np.int64),             # temperature windows of this many samples (0: rate unknown yet)
]))
#: state of :func:`window_mean_kernel`
WINDOW_STATE = np.dtype((np.record, [
    ("end", np.int64),       # end of the open window on the global grid (-1: before the first event)
    ("total", np.float64),   # sum and count of the finite values in it
    ("count", np.int64),
]))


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
    x, y = dq[order], clearance_mm[order]
    packed = kept(f"PchipInterpolator {x.tobytes().hex()} {y.tobytes().hex()}", lambda: _pchip(x, y))
    m = len(x)
    return CalibrationInverse(packed[:m].copy(), packed[m:].reshape(4, m - 1).copy(), clearance_mm, -qii)


def _pchip(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """scipy's PCHIP of ``y`` against ``x``: its breakpoints, then its [4, m - 1] coefficients."""
    from scipy.interpolate import PchipInterpolator

    p = PchipInterpolator(x, y)
    return np.concatenate([p.x, p.c.ravel()])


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
def clearance_kernel(code_blade, gap_before, gap_after, settings, breaks, coefs):
    """Clearance per passage: Δq = mean(q_II) − q_I, exactly free of ``a``, through the
    calibration.

    Parameters
    ----------
    code_blade, gap_before, gap_after : ndarray of float64
        C_I and the gap codes on both sides of each passage (NaN: none).
    settings : ndarray of one ESTIMATE_SETTINGS record
        Reads ``d`` and ``k``.
    breaks, coefs : ndarray
        The monotone (PCHIP) inverse of the calibration, clearance against Δq
        (:class:`CalibrationInverse`).

    Returns
    -------
    clearance : ndarray of float64
        mm; NaN without a gap code or outside the calibration.
    dq : ndarray of float64
        Δq; NaN without a gap code.
    q_gap : ndarray of float64
        The mean gap q_II (for the temperature indicator); NaN without a gap code.
    flags : ndarray of int64
        OUT_OF_RANGE where Δq is outside the calibration.
    """
    prm = settings[0]
    d, k = prm.d, prm.k
    n = len(code_blade)
    y = np.empty(n)
    dq = np.empty(n)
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
            dq[e] = np.nan
            qgap[e] = np.nan
            continue
        qgap[e] = s / m
        dq[e] = qgap[e] - qi
        y[e] = pchip_eval(dq[e], breaks, coefs)
        if y[e] != y[e]:
            flags[e] = F.OUT_OF_RANGE
    return y, dq, qgap, flags


@njit(cache=True, nogil=True)
def window_mean_kernel(index, value, watermark, settings, state):
    """Mean of ``value`` over each window [g − decim, g) of the global grid g = m·decim.

    Parameters
    ----------
    index : ndarray of int64
        Sample index of each event, increasing.
    value : ndarray of float64
        Its value (NaN: left out).
    watermark : int
        Every event before this sample is known.
    settings : ndarray of one ESTIMATE_SETTINGS record
        Reads ``decim``.
    state : ndarray of one WINDOW_STATE record
        Updated: every field.

    Returns
    -------
    ends : ndarray of int64
        The end g of each window closed: those whose end the watermark or a later event reached.
    means : ndarray of float64
        The mean in each (NaN for a window without events).
    """
    decim, st = settings[0].decim, state[0]
    n = len(index)
    if st.end < 0 and n:
        st.end = (index[0] // decim + 1) * decim
    last = max(watermark, index[n - 1]) if n else watermark
    cap = max(0, (last - st.end) // decim + 1) if st.end >= 0 else 0
    ends = np.empty(cap, dtype=np.int64)
    means = np.empty(cap)
    m = 0
    for e in range(n + 1):
        until = index[e] if e < n else watermark
        while st.end >= 0 and st.end <= until:   # the windows this event (or the watermark) closes
            ends[m] = st.end
            means[m] = st.total / st.count if st.count > 0 else np.nan
            st.total, st.count = 0.0, 0
            st.end += decim
            m += 1
        if e < n and value[e] == value[e]:
            st.total += value[e]
            st.count += 1
    return ends[:m], means[:m]


class ClearanceEstimator(Stage):
    """``/clearance/<p>/delta_code`` -> ``/clearance/<p>/uncorrected`` (t_ns, blade, revolution,
    clearance_mm, flags: the clearance of each passage through the calibration curves, its
    neighbours' influence not compensated; in memory also the codes, Δq and the sub-sample
    position ``frac``) and ``/clearance/<p>/temperature`` (sensor temperature indicator ``a`` =
    q_II + l_II(y) from the gap codes, means at TEMPERATURE_RATE_HZ on the global grid).
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs = (f"{p}/delta_code",)
        self.outputs = (f"{p}/uncorrected", f"{p}/temperature")
        self.settings = settings_record(ESTIMATE_SETTINGS, d=probe.ld_over_l0, k=probe.circuit_gain_codes,
                                        decim=0).base
        self.cal = calibration_inverse(probe) if probe.calibration is not None else None
        self.window = state_record(WINDOW_STATE, end=-1).base

    def process(self, ev: EventChunk) -> list:
        f = ev.fields
        prm = self.settings[0]
        if not prm.decim:
            prm.decim = max(1, round(ev.rate_hz / TEMPERATURE_RATE_HZ))
        n = len(ev)
        if self.cal is None:
            y, dq, a = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
            flags = f["flags"] | F.NO_CALIBRATION
        else:
            y, dq, qgap, fl = clearance_kernel(f["c_blade"], f["gap_before"], f["gap_after"], self.settings,
                                               self.cal.breaks, self.cal.coefs)
            flags = f["flags"] | fl
            a = qgap + np.interp(y, self.cal.clearance_mm, self.cal.gap_l)
        org, rate = ev.origin_ns, ev.rate_hz
        out = [EventChunk(self.outputs[0], {
            "index": f["index"], "frac": f["frac"], "blade": f["blade"], "revolution": f["revolution"],
            "c_blade": f["c_blade"], "c_gap": f["c_gap"], "dc": f["delta_code"],
            "clearance_mm": y, "flags": flags, "dq": dq, "doubled": f["doubled"],
            "spurious": f["spurious"]}, rate, ev.stop, "BladePassages", org, "mm")]
        ends, means = window_mean_kernel(f["index"], a, ev.stop, self.settings, self.window)
        if len(ends):
            decim = int(prm.decim)
            out.append(Chunk(self.outputs[1], int(ends[0]) // decim, rate / decim, means, "", org))
        return out
