"""Calibration of a probe from a calibration recording (seed 001: curves at nominal temperature).

A calibration device steps the clearance; its set-point travels as ``/calibration/clearance_mm``
(NaN while it moves). The chain's own detection measures C_I and the gap codes of every passage;
each plateau of the set-point gives one point of the curves (a margin at both ends excluded):

* over a whole rotor of equal blades, the mean C_I and C̄_II of the passages inside it;
* over a rotor fragment (the seed's device: a few blades, the rest of the rim empty), the single
  blade's field fitted to the plateau's mean waveform (:mod:`.field`), summed over a whole rotor
  of equal blades at its blades (C_I) and in the middle of its gaps (C_II); the same fields give
  the response along the rim (:mod:`.response`), so the curves and the response are those of
  the joint model. A whole rotor cannot give a response (its waveform is periodic in the pitch
  and does not tell a blade's field from its neighbours').

The calibration's slow, well-sampled dips (or the fitted field's core, over a fragment) also give
the exponent ``p`` of the dip shape ``(1 + (z/w)²)^-p`` (``dip_shape_exponent``), which lets the
chain fit the bottom of dips that span only a few samples at speed.

:func:`calibrate` is the chain's ``CHAIN.calibrate``: the new values of a probe's table.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares

from pipeline import Chunk, EventChunk, Pipeline
from pipeline.errors import UserError
from pipeline.mcap_source import McapSource
from pipeline.rig import ProbeRig

from . import field as FF
from .circuit import circuit_code, invert_code
from .detect import PassageDetector
from .response import reading_kernel, shift_kernel

SETPOINT_TOPIC = "/calibration/clearance_mm"
MARGIN = 0.1          # fraction of each plateau left out at both ends (the device settling)
MIN_PASSAGES = 5      # a plateau with fewer passages inside its margins gives no point
DIP_FITS = 60         # dips fitted for the exponent, spread over the recording
DIP_LEVEL = 0.4       # each fitted over the part deeper than this fraction of its depth ...
DIP_MIN_SAMPLES = 13  # ... if that part has at least this many samples (else skipped)
MIN_DIP_FITS = 5      # fewer successful fits: no exponent
P_START, P_BOUNDS = 1.0, (0.1, 10.0)   # the exponent's start and bounds in each fit
W_MIN = 1e-3          # samples: the dip's width W stays positive in each fit
DOUBLED = 0.5         # a passage closer than this many blade periods to the one before: doubled
MIN_FRAGMENT = 3      # a fragment shows at least this many blades (the seed's device: three or more)
MIN_REVOLUTIONS = 3   # a plateau over a fragment spans at least this many revolutions
MISFIT = 5.0          # a set-point whose field misfits its waveform by this many times the median is left out
SMOOTH_POINTS = 7     # the curves over a fragment: local cubics (in clearance, of their logarithms)
SMOOTH_DEGREE = 3     # through this many set-points
RESPONSE_DEGREE = 3   # the log of the field at each distance: a polynomial of this degree in clearance
FIELD_FLOOR = 1e-12   # relative to the field at the blade: the smallest value taken (its logarithm)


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


def detections(recording, probe: ProbeRig, start_s: float | None, end_s: float | None):
    """The chain's detection over a calibration recording: (passage columns, the first stretch
    of the code without a gap as (samples, start), the set-point chunks, the code's rate). Doubled detections
    (closer than DOUBLED blade periods to the one before) are left out."""
    stage = PassageDetector(dataclasses.replace(probe, opr_topic=None))
    src = McapSource(recording, topics=[probe.topic, SETPOINT_TOPIC], start_s=start_s, end_s=end_s)
    sp: list[Chunk] = []
    ev: list[EventChunk] = []
    code: list[Chunk] = []
    pipe = Pipeline([stage])
    for item in src:
        if item.signal == SETPOINT_TOPIC:
            sp.append(item)
            continue
        code.append(item)
        ev += [o for o in pipe.push(item) if o.signal == stage.outputs[0]]
    ev += [o for o in pipe.finish() if o.signal == stage.outputs[0]]
    if not sp:
        raise UserError(f"{recording}: no {SETPOINT_TOPIC} channel: not a calibration recording")
    if not ev or not sum(len(e) for e in ev):
        raise UserError(f"{recording}: no blade passages found on {probe.topic}")
    cols = {k: np.concatenate([e.fields[k] for e in ev]) for k in ev[0].fields}
    cols["pos"] = cols["index"] + cols["frac"]
    step = np.diff(cols["pos"])
    keep = np.r_[True, step > DOUBLED * np.median(step)]
    cols = {k: v[keep] for k, v in cols.items()}
    run = [code[0]]  # the first stretch of the code without a gap
    for c in code[1:]:
        if c.start != run[-1].stop:
            break
        run.append(c)
    return cols, (np.concatenate([c.samples for c in run]), run[0].start), sp, code[0].rate_hz


def merged(chunks: list[Chunk]) -> list[Chunk]:
    """Abutting chunks of one signal joined (a plateau may span several)."""
    out = [chunks[0]]
    for c in chunks[1:]:
        last = out[-1]
        if c.start == last.stop:
            out[-1] = Chunk(last.signal, last.start, last.rate_hz, np.concatenate([last.samples, c.samples]),
                            last.unit, last.origin_ns)
        else:
            out.append(c)
    return out


def whole_rotor_point(cols, sel) -> tuple[float, float] | None:
    """(C_I, C̄_II) of a plateau of a whole rotor: the means over its passages with gap codes."""
    sel = sel & np.isfinite(cols["gap_mean"])
    if sel.sum() < MIN_PASSAGES:
        return None
    return float(cols["code_blade"][sel].mean()), float(cols["gap_mean"][sel].mean())


def fragment_point(x: np.ndarray, probe: ProbeRig):
    """(l_I, l_II, field) of a plateau over a fragment (its codes ``x``, through the inverted
    circuit at nominal temperature, eq. 5/7): the field fitted to the waveform folded at its
    revolution (:mod:`.field`), summed over a whole rotor of equal blades at whole and half
    pitches. None when the folded waveform shows fewer than MIN_FRAGMENT blades (a whole rotor)."""
    d, k, n = probe.ld_over_l0, probe.circuit_gain_codes, probe.blades
    q = invert_code(x.astype(float), d, k)
    period = FF.revolution_period(q[np.isfinite(q)])
    if not period > 0 or len(q) < MIN_REVOLUTIONS * period:
        return None
    z, qm, cnt = FF.mean_waveform(q, period, n)
    at = FF.fragment_blades(z, qm, n)
    if len(at) < MIN_FRAGMENT:
        return None
    f = FF.fit_field(z, qm, cnt, at, n)
    return (*FF.full_rotor(f, n), f)


def smoothed(ys: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` of a smooth positive function of clearance, their noise averaged: each
    replaced by the local least-squares cubic in clearance of the logarithms of its SMOOTH_POINTS
    nearest set-points."""
    out = np.empty(len(ys))
    half = SMOOTH_POINTS // 2
    for i in range(len(ys)):
        lo = min(max(0, i - half), max(0, len(ys) - SMOOTH_POINTS))
        sl = slice(lo, lo + SMOOTH_POINTS)
        deg = min(SMOOTH_DEGREE, len(ys[sl]) - 1)
        out[i] = np.exp(np.polyval(np.polyfit(ys[sl] - ys[i], np.log(values[sl]), deg), 0.0))
    return out


def response_table(ys: list[float], fields: list, blades: int) -> dict:
    """The ``[response]`` table: the reading kernel at each set-point from the clearance
    derivative of the fitted fields, through a polynomial in clearance of the logarithm of each
    field's value at every half pitch (smooth in clearance, as the field's amplitude and width),
    and the shift kernel from their slopes along the rim (a polynomial in clearance per tap)."""
    half = np.arange(blades + 1) / 2.0
    g = np.array([f(half) for f in fields])
    log_g = np.log(np.maximum(g, FIELD_FLOOR * g[:, :1]))
    coef = np.polyfit(ys, log_g, RESPONSE_DEGREE)
    slope = coef[:-1] * np.arange(RESPONSE_DEGREE, 0, -1)[:, None]
    rows = []
    for y in ys:
        powers = y ** np.arange(RESPONSE_DEGREE, -1, -1)
        g1 = np.exp(powers @ coef) * (powers[1:] @ slope)
        rows.append(reading_kernel(lambda z, g1=g1: np.interp(z, half, g1), blades))
    taps = max(len(r) for r in rows)
    shift = np.array([shift_kernel(f.slope, np.subtract(*FF.full_rotor(f, blades)), blades, taps)
                      for f in fields])
    if len(ys) > RESPONSE_DEGREE:   # smooth in clearance, as the kernel
        shift = np.polyval(np.polyfit(ys, shift, RESPONSE_DEGREE), np.asarray(ys)[:, None])
    return {"clearance_mm": list(ys), "taps": taps,
            "kernel": [round(float(v), 9) for r in rows for v in np.pad(r, (0, taps - len(r)))],
            "shift": [round(float(v), 9) for v in shift.ravel()]}


def measure(recording, probe: ProbeRig, start_s: float | None = None, end_s: float | None = None):
    """The calibration table of ``probe`` measured from ``recording`` (between ``start_s`` and
    ``end_s``, if given), its response table (None over a whole rotor), the dip exponent and the
    fragment's blade count (0: a whole rotor)."""
    cols, code, sp, rate = detections(recording, probe, start_s, end_s)
    t = cols["pos"] / rate
    whole: dict[float, list] = {}
    frag: dict[float, list] = {}
    for c in merged(sp):
        for y, t0, t1 in plateaus(c.samples, c.rate_hz, c.start):
            m = (t1 - t0) * MARGIN
            sel = (t >= t0 + m) & (t < t1 - m)
            lo, hi = (int(round(v * rate)) - code[1] for v in (t0 + m, t1 - m))
            pt = fragment_point(code[0][lo:hi], probe) if 0 <= lo < hi <= len(code[0]) else None
            if pt is not None:
                frag.setdefault(y, []).append(pt)
            pt = whole_rotor_point(cols, sel)
            if pt is not None:
                whole.setdefault(y, []).append(pt)
    fragment = len(frag) >= len(whole) / 2
    if fragment:   # a fit that failed misfits its waveform by far more than the others
        typical = np.median([p_[2].residual for pts in frag.values() for p_ in pts])
        frag = {y: v for y, v in ((y, [p_ for p_ in pts if p_[2].residual <= MISFIT * typical])
                                  for y, pts in frag.items()) if v}
    points = frag if fragment else whole
    if len(points) < 2:
        raise UserError(f"{recording}: fewer than two set-points with passages; cannot calibrate")
    ys = sorted(points)
    first, second = (np.array([np.mean([p_[i] for p_ in points[y]]) for y in ys]) for i in (0, 1))
    if fragment:   # l_I, l_II: their noise averaged along the curve, then the codes at nominal temperature
        y_arr = np.asarray(ys)
        dq = smoothed(y_arr, first - second)
        l_ii = smoothed(y_arr, second)
        d, k = probe.ld_over_l0, probe.circuit_gain_codes
        first, second = circuit_code(0.0, l_ii + dq, d, k), circuit_code(0.0, l_ii, d, k)
    table = {"clearance_mm": ys, "code_blade": [round(float(v), 3) for v in first],
             "code_gap": [round(float(v), 3) for v in second]}
    if fragment:
        fields = [points[y][0][2] for y in ys]
        return table, response_table(ys, fields, probe.blades), field_exponent(fields), len(fields[0].blades_at)
    x, start = code
    inside = (cols["index"] >= start + 1) & (cols["index"] < start + len(x) - 1)
    p = dip_exponent(x, start, cols["index"][inside], cols["code_blade"][inside], cols["gap_mean"][inside])
    return table, None, round(p, 4), 0


def field_exponent(fields: list) -> float:
    """The dip exponent ``p`` of fitted fields: the median over them of the least-squares
    ``(1 + (z/w)²)^-p`` through each field's part above DIP_LEVEL of its peak."""
    ps = []
    for f in fields:
        z = np.linspace(0.0, 1.0, 2001) * f.widths[f.weights > 0].max()
        s = f(z) / f(0.0)
        z, s = z[s >= DIP_LEVEL], s[s >= DIP_LEVEL]
        fit = least_squares(lambda v: (1 + (z / v[0]) ** 2) ** (-v[1]) - s, [z[-1], P_START],
                            bounds=([W_MIN, P_BOUNDS[0]], [np.inf, P_BOUNDS[1]]))
        ps.append(fit.x[1])
    return round(float(np.median(ps)), 4)


def calibrate(probe: ProbeRig, recording, options: dict) -> tuple[dict, str]:
    """The new ``calibration`` and ``response`` tables and ``dip_shape_exponent`` of ``probe``
    measured from the calibration ``recording``, and a line saying what was measured
    (``CHAIN.calibrate``).

    ``options``: ``start_s``, ``end_s`` limit the recording, if given.
    """
    table, response, p, fragment = measure(recording, probe, options.get("start_s"), options.get("end_s"))
    y = table["clearance_mm"]
    line = (f"probe {probe.name}: calibration of {len(y)} set-points, {y[0]:g}-{y[-1]:g} mm; "
            f"dip_shape_exponent = {p:g}")
    updates = {"calibration": table, "dip_shape_exponent": p}
    if response is not None:
        k1 = response["kernel"][::response["taps"]]
        line += (f"; over a fragment of {fragment} blades: response κ_1 {k1[0]:+.4f} … {k1[-1]:+.4f}, "
                 f"{response['taps']} taps")
        updates["response"] = response
    else:
        line += "; a whole rotor: no response (neighbours not compensated; calibrate over a fragment)"
    return updates, line
