"""Calibration of a probe from a calibration recording (seed 001: curves at nominal temperature).

A calibration device steps the clearance; its set-point travels as ``/calibration/clearance_mm``
(NaN while it moves). The chain's own detection measures C_I and the gap extremes of every
passage; each plateau of the set-point gives one point of the curves: the mean C_I and the mean
C_II of the passages inside it (a margin at both ends excluded). The calibration's slow,
well-sampled dips also give the exponent ``p`` of the dip shape ``(1 + (z/w)²)^-p``
(``dip_shape_exponent``), which lets the chain fit the bottom of dips that span only a few
samples at speed.

:func:`calibrate` is the chain's ``CHAIN.calibrate``: the new values of a probe's table.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from pipeline import Chunk, EventChunk, Pipeline
from pipeline.errors import UserError
from pipeline.mcap_source import McapSource
from pipeline.rig import ProbeRig

from .detect import PassageDetector
from .numbering import BladeNumbering

SETPOINT_TOPIC = "/calibration/clearance_mm"
MARGIN = 0.1          # fraction of each plateau left out at both ends (the device settling)
MIN_PASSAGES = 5      # a plateau with fewer passages inside its margins gives no point
DIP_FITS = 60         # dips fitted for the exponent, spread over the recording
DIP_LEVEL = 0.4       # each fitted over the part deeper than this fraction of its depth ...
DIP_MIN_SAMPLES = 13  # ... if that part has at least this many samples (else skipped)
MIN_DIP_FITS = 5      # fewer successful fits: no exponent
P_START, P_BOUNDS = 1.0, (0.1, 10.0)   # the exponent's start and bounds in each fit
W_MIN = 1e-3          # samples: the dip's width W stays positive in each fit


def plateaus(setpoint: np.ndarray, rate_hz: float, start: int) -> list[tuple[float, float, float]]:
    """(clearance, t_start_s, t_end_s) of each run of one finite set-point value."""
    x = np.asarray(setpoint, float)
    out = []
    k = 0
    while k < len(x):
        if not np.isfinite(x[k]):
            k += 1
            continue
        j = k
        while j + 1 < len(x) and x[j + 1] == x[k]:
            j += 1
        out.append((float(x[k]), (start + k) / rate_hz, (start + j + 1) / rate_hz))
        k = j + 1
    return out


def dip_exponent(code: np.ndarray, start: int, index: np.ndarray, blade: np.ndarray,
                 gap: np.ndarray) -> float:
    """Median exponent p of up to DIP_FITS dips, each fitted by least squares over the part of
    it deeper than DIP_LEVEL of its depth: ``B + B1·t - A·(1 + ((t - t0)/W)²)^-p``."""
    ps = []
    pick = np.flatnonzero(np.isfinite(gap))
    for e in pick[np.linspace(0, len(pick) - 1, min(DIP_FITS, len(pick))).astype(int)] if len(pick) else []:
        c, depth = index[e] - start, gap[e] - blade[e]
        lo, hi = c, c
        level = gap[e] - DIP_LEVEL * depth
        while lo > 0 and code[lo - 1] < level:
            lo -= 1
        while hi < len(code) - 1 and code[hi + 1] < level:
            hi += 1
        if hi - lo + 1 < DIP_MIN_SAMPLES:
            continue
        t = np.arange(lo, hi + 1, dtype=float) - c
        y = code[lo:hi + 1].astype(float)
        half = 0.5 * (hi - lo)

        def model(v):
            b, b1, a, t0, w, p = v
            return b + b1 * t - a * (1 + ((t - t0) / w) ** 2) ** (-p)

        fit = least_squares(lambda v: model(v) - y, [gap[e], 0.0, depth, 0.0, half, P_START],
                            bounds=([-np.inf, -np.inf, 0, -half, W_MIN, P_BOUNDS[0]],
                                    [np.inf, np.inf, np.inf, half, np.inf, P_BOUNDS[1]]))
        if fit.success:
            ps.append(fit.x[5])
    if len(ps) < MIN_DIP_FITS:
        raise UserError("too few well-sampled dips to measure the dip shape")
    return float(np.median(ps))


def measure_curves(recording, probe: ProbeRig, start_s: float | None = None,
                   end_s: float | None = None) -> tuple[dict[str, list[float]], float]:
    """The calibration table of ``probe`` measured from ``recording`` (between ``start_s`` and
    ``end_s``, if given) and its dip exponent."""
    pipe = Pipeline([PassageDetector(probe), BladeNumbering(probe)])
    topics = [probe.topic] + ([probe.opr_topic] if probe.opr_topic else []) + [SETPOINT_TOPIC]
    src = McapSource(recording, topics=topics, start_s=start_s, end_s=end_s)
    sp: list[Chunk] = []
    ev: list[EventChunk] = []
    code: list[Chunk] = []
    for item in src:
        if item.signal == SETPOINT_TOPIC:
            sp.append(item)
            continue
        if item.signal == probe.topic:
            code.append(item)
        ev += [o for o in pipe.push(item) if o.signal.endswith("/delta_code")]
    ev += [o for o in pipe.finish() if o.signal.endswith("/delta_code")]
    if not sp:
        raise UserError(f"{recording}: no {SETPOINT_TOPIC} channel: not a calibration recording")
    if not ev or not sum(len(e) for e in ev):
        raise UserError(f"{recording}: no blade passages found on {probe.topic}")
    t = np.concatenate([e.fields["index"] for e in ev]) / ev[0].rate_hz
    cb = np.concatenate([e.fields["c_blade"] for e in ev])
    cg = np.concatenate([e.fields["c_gap"] for e in ev])
    points: dict[float, list[tuple[float, float]]] = {}
    for c in sp:
        for y, t0, t1 in plateaus(c.samples, c.rate_hz, c.start):
            m = (t1 - t0) * MARGIN
            sel = (t >= t0 + m) & (t < t1 - m) & np.isfinite(cg)
            if sel.sum() >= MIN_PASSAGES:
                points.setdefault(y, []).append((float(cb[sel].mean()), float(cg[sel].mean())))
    if len(points) < 2:
        raise UserError(f"{recording}: fewer than two set-points with passages; cannot calibrate")
    ys = sorted(points)
    run = [code[0]]  # the first stretch of the code without a gap, for the dip shape
    for c in code[1:]:
        if c.start != run[-1].stop:
            break
        run.append(c)
    x = np.concatenate([c.samples for c in run])
    idx = np.concatenate([e.fields["index"] for e in ev])
    inside = (idx >= run[0].start + 1) & (idx < run[0].start + len(x) - 1)
    p = dip_exponent(x, run[0].start, idx[inside], cb[inside], cg[inside])
    return {"clearance_mm": ys,
            "code_blade": [round(float(np.mean([p_[0] for p_ in points[y]])), 3) for y in ys],
            "code_gap": [round(float(np.mean([p_[1] for p_ in points[y]])), 3) for y in ys]}, round(p, 4)


def calibrate(probe: ProbeRig, recording, options: dict) -> tuple[dict, str]:
    """The new ``calibration`` table and ``dip_shape_exponent`` of ``probe`` measured from the
    calibration ``recording``, and a line saying what was measured (``CHAIN.calibrate``).

    ``options``: ``start_s``, ``end_s`` limit the recording, if given.
    """
    table, p = measure_curves(recording, probe, options.get("start_s"), options.get("end_s"))
    y = table["clearance_mm"]
    line = (f"probe {probe.name}: calibration of {len(y)} set-points, {y[0]:g}-{y[-1]:g} mm; "
            f"dip_shape_exponent = {p:g}")
    return {"calibration": table, "dip_shape_exponent": p}, line
