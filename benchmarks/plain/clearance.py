"""Plain numpy/scipy references of the clearance stages (detection, numbering, estimation,
neighbour compensation)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage, signal
from scipy.interpolate import PchipInterpolator

from stages.clearance import detect_blade as DK
from stages.clearance.circuit import invert_code
from stages.clearance.compensate import SHIFT_MIN_BLADES, SHIFT_REVOLUTIONS
from stages.clearance.numbering_kernel import LEARN_REVOLUTIONS, PITCH_TOLERANCE

from ..chain_stages import batches
from ..timing import best_time
from .common import _fields, _joined, _set_up

# --- PassageDetector --------------------------------------------------------------------------

def _windows(x, centre, half):
    """Rows x[centre − half … centre + half] (centres clipped to the signal)."""
    c = np.clip(centre, half, len(x) - 1 - half)
    return x[c[:, None] + np.arange(-half, half + 1)[None, :]], c


def _parabolas(x, centre, half):
    """Least-squares parabolas (a·t² + b·t + c, t from the centre) over ±half around each centre."""
    rows, c = _windows(x, centre, half)
    a, b, c0 = np.polyfit(np.arange(-half, half + 1.0), rows.T, 2)
    return a, b, c0, c


def _dip_fit(x, c, t0, bottom, curv, base, p, half, iters=3):
    """Gauss-Newton fit of ``B − A·(1 + ((t − t0)/W)²)^-p`` over ±half samples around each c.

    Batched over all passages (one 4 × 4 solve each per step), from the parabola's vertex and
    curvature and the gap level ``base``; returns (ok, t0, bottom B − A).
    """
    rows, c = _windows(x, c, half)
    t = c[:, None] + np.arange(-half, half + 1.0)[None, :]
    B, A = base.copy(), base - bottom
    ok = (A > 0) & (curv > 0)
    W = np.sqrt(np.where(ok, A * p / np.where(ok, curv, 1.0), 1.0))
    t0 = t0.copy()
    for _ in range(iters):
        v = (t - t0[:, None]) / W[:, None]
        q = 1.0 + v * v
        sh = q ** -p
        gr = A[:, None] * 2.0 * p * v * sh / q / W[:, None]
        J = np.stack([np.ones_like(sh), -sh, -gr, -gr * v], axis=-1)
        e = rows - (B[:, None] - A[:, None] * sh)
        JtJ = np.einsum("nmi,nmj->nij", J, J)
        step = np.linalg.solve(JtJ + np.eye(4) * 1e-12, np.einsum("nmi,nm->ni", J, e)[..., None])[..., 0]
        B, A, t0, W = B + step[:, 0], A + step[:, 1], t0 + step[:, 2], W + step[:, 3]
        ok &= (A > 0) & (W > 0) & (np.abs(t0 - c) <= half + 1)
        W = np.where(W > 0, W, 1.0)
    return ok, t0, B - A


def _opr_edges(o, hi, lo):
    """Rising edges (sub-sample, at the mid level) of the once-per-revolution TTL and their
    revolution counts (advancing by timing, so a lost pulse does not shift the count)."""
    k = np.flatnonzero((o[1:] > hi) & (o[:-1] <= hi)) + 1
    last_low = np.maximum.accumulate(np.where(o < lo, np.arange(len(o)), -1))
    prev = np.concatenate(([-1], k[:-1]))
    k = k[(last_low[k] > prev) | (prev < 0)]
    mid = 0.5 * (hi + lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(o[k - 1] < mid, k - 1 + (mid - o[k - 1]) / (o[k] - o[k - 1]), k)
    d = np.diff(e)
    steps = np.ones(len(e))
    steps[2:] = np.maximum(1.0, np.floor(d[1:] / d[:-1] + 0.5))
    return e, np.cumsum(steps)


def passage_detector(x, opr, start, *, enter, leave, fit_blade, fit_gap, opr_hi, opr_lo, shape_p, decim):
    """Blade passages of a code stream from sample ``start``: positions, fitted C_I, gap codes on
    both sides, the last once-per-revolution edge before each, and the baseline/threshold on the
    global grid of ``decim``.

    The blade period comes from the spectrum's strongest line; the gap maximum (baseline) and
    the dip depth from moving maximum/minimum filters over three periods; passages are the
    minima of the code more than ``enter``·depth below the baseline (``find_peaks`` on −code,
    half a period apart). Extremes as in the stage: least-squares parabolas around the lowest
    sample (half-width ``fit_blade``·dip width) refined by the dip-shape fit when ``shape_p``
    is set, and the code in the middle of each gap from a parabola (``fit_gap``·gap length).
    """
    n0 = min(len(x), 1 << 16)
    spec = np.abs(np.fft.rfft(x[:n0] - x[:n0].mean()))
    period = n0 / (np.argmax(spec[4:]) + 4)
    w = int(3 * period) | 1
    top = ndimage.maximum_filter1d(x, w)
    depth = top - ndimage.minimum_filter1d(x, w)
    threshold = top - enter * depth
    c, props = signal.find_peaks(-x, height=-threshold, distance=max(1, int(0.5 * period)),
                                 width=0, rel_height=leave, wlen=w)
    width = np.median(props["widths"])
    h = max(2, int(fit_blade * width + 0.5))
    a, b, c0, cc = _parabolas(x, c, h)
    ok = a > 0
    tv = np.where(ok, -b / np.where(ok, 2.0 * a, 1.0), 0.0)
    ok &= np.abs(tv) <= h + 0.5
    pos = np.where(ok, cc + tv, c)
    code = np.where(ok, c0 - b * tv / 2.0, x[c])
    if shape_p > 0:
        half = max(DK.DIP_FIT_MIN_HALF, int(DK.DIP_FIT_FRACTION * width + 0.5))
        ok2, pos2, val2 = _dip_fit(x, c, pos, code, a, top[c], shape_p, half)
        ok2 &= ok & (np.abs(pos2 - pos) < DK.DIP_FIT_MAX_SHIFT)
        ok2 &= np.abs(val2 - code) < DK.DIP_FIT_MAX_CHANGE * (top[c] - code)
        pos, code = np.where(ok2, pos2, pos), np.where(ok2, val2, code)
    mid = 0.5 * (pos[1:] + pos[:-1])
    hg = max(2, int(fit_gap * (period - width) + 0.5))
    cm = np.floor(mid + 0.5).astype(np.int64)
    ga, gb, gc, cm2 = _parabolas(x, cm, hg)
    d = mid - cm2
    gap = gc + gb * d + ga * d * d
    gap_before = np.concatenate(([np.nan], gap))
    gap_after = np.concatenate((gap, [np.nan]))
    if len(opr):
        e, count = _opr_edges(opr, opr_hi, opr_lo)
        m = np.searchsorted(e, pos, side="right") - 1
        have = m >= 0
        ref = np.where(have, e[np.maximum(m, 0)], np.nan)
        t_rev = np.where(m >= 1, ref - e[np.maximum(m - 1, 0)], np.nan)
        rev_n = np.where(have, count[np.maximum(m, 0)], np.nan)
    else:
        ref = t_rev = rev_n = np.full(len(pos), np.nan)
    on_grid = slice((-start) % decim, None, decim)
    return (start + pos, code, gap_before, gap_after, start + ref, t_rev, rev_n,
            top[on_grid].astype(np.float32), threshold[on_grid].astype(np.float32))


def _detector_args(stage, seen):
    st = _set_up(stage, seen)
    x = _joined(stage, seen, 0)
    opr = _joined(stage, seen, 1) if len(stage.inputs) > 1 else np.empty(0)
    p = st.settings[0]
    kw = dict(enter=p.enter, leave=p.exit, fit_blade=p.fit_blade, fit_gap=p.fit_gap,
              opr_hi=p.opr_high, opr_lo=p.opr_low, shape_p=p.dip_p, decim=int(p.decim))
    return x, opr, batches(stage, seen)[0][0].start, kw


def detector(stage, seen):
    x, opr, start, kw = _detector_args(stage, seen)
    n = len(x) * len(stage.inputs)
    return n, best_time(lambda: passage_detector(x, opr, start, **kw), repeat=3, min_time=0.0)


# --- BladeNumbering ---------------------------------------------------------------------------

def blade_numbering(f, blades, use_opr, blade0=np.nan, rotation=0):
    """Blade and revolution of each detection, the keep mask, and ΔC = C̄_II − C_I (eq. 9).

    With the pulse: ph = the pitches since the last edge (the speed at it and its change over
    the two revolutions before it), its fractional phase φ the circular mean over the first
    LEARN_REVOLUTIONS revolutions, blade = round(ph − φ) rotated (passages before the first edge
    placed from it); detections more than a quarter pitch off a blade position, and repeats of
    the previous blade, are dropped. Without it: steps of round(Δt/T_blade) from the first
    blade, T_blade the median of the nine nearest intervals.
    """
    pos = f["index"] + f["frac"]
    gaps = np.diff(pos)
    pitch = np.concatenate(([np.nan], ndimage.median_filter(gaps, 9, mode="nearest") if len(gaps) else gaps))
    if use_opr:
        known = np.isfinite(f["opr_ref"]) & np.isfinite(f["opr_period"])
        first_edge = f["opr_ref"][np.isfinite(f["opr_ref"])][0]
        t1 = np.where(np.isfinite(f["opr_period"]), f["opr_period"], f["opr_period"][known][0])
        t0 = f["opr_period0"]
        ref = np.where(np.isfinite(f["opr_ref"]), f["opr_ref"], first_edge)
        count = np.where(np.isfinite(f["opr_count"]), f["opr_count"], 1.0)
        with np.errstate(invalid="ignore"):
            fdot = np.where(np.isfinite(t0), (1 / t1 - 1 / t0) / (0.5 * (t0 + t1)), 0.0)
        tau = pos - ref
        ph = (tau * (1 / t1 + 0.5 * fdot * t1) + 0.5 * fdot * tau ** 2) * blades
        learn = ph[known][:LEARN_REVOLUTIONS * blades]
        phi = np.angle(np.exp(2j * np.pi * learn).sum()) / (2 * np.pi) % 1.0
        shift = int(np.floor(phi - blade0 + 0.5)) if np.isfinite(blade0) else 0
        kk = np.floor(ph - phi + 0.5)
        keep = np.abs(ph - phi - kk) <= PITCH_TOLERANCE
        kk = kk.astype(np.int64) + shift
        rev = count.astype(np.int64) - 1 + kk // blades
        blade = (kk - rotation) % blades
        num = np.flatnonzero(keep)
        same = np.zeros(len(pos), bool)
        same[num[1:]] = (blade[num[1:]] == blade[num[:-1]]) & (rev[num[1:]] == rev[num[:-1]])
        keep &= ~same
    else:
        k = np.floor(gaps / pitch[1:] + 0.5).astype(np.int64)
        keep = np.concatenate(([True], k > 0))
        steps = np.concatenate(([0], k))[keep]
        b = np.cumsum(steps)
        blade, rev = np.full(len(pos), -1), np.full(len(pos), -1)
        blade[keep], rev[keep] = b % blades, b // blades
    dc = f["gap_mean"] - f["code_blade"]
    return blade[keep], rev[keep], dc[keep], keep


def numbering(stage, seen):
    f, _ = _fields(stage, seen)
    f["index"] = f["index"].astype(np.float64)
    p = stage.settings[0]
    args = (int(p.blades), bool(p.use_opr), float(p.blade0), int(p.rotation))
    return len(f["index"]), best_time(lambda: blade_numbering(f, *args), repeat=3, min_time=0.0)


# --- ClearanceEstimator -----------------------------------------------------------------------

def calibration_points(stage):
    """(Δq, clearance) of the rig's calibration, sorted by Δq: the breakpoints of the stage's
    interpolant (set up from the rig in its constructor) and its values there."""
    bp, coef = stage.cal.breaks, stage.cal.coefs
    dx = bp[-1] - bp[-2]
    last = ((coef[0, -1] * dx + coef[1, -1]) * dx + coef[2, -1]) * dx + coef[3, -1]
    return bp, np.append(coef[3], last)


def clearance_estimator(f, cal, d, k, decim):
    """The uncorrected clearance per passage (Δq = mean(q_II) − q_I through the PCHIP inverse)
    and the temperature indicator a = q_II + l_II(y) averaged per ``decim`` samples
    (``bincount``)."""
    qb, qa = invert_code(f["gap_before"], d, k), invert_code(f["gap_after"], d, k)
    qgap = np.where(np.isnan(qb), qa, np.where(np.isnan(qa), qb, 0.5 * (qb + qa)))
    if cal is None:  # no calibration in the rig: no clearance
        return np.full(len(qgap), np.nan), np.full(0, np.nan)
    inv, cal_y, cal_lii = cal
    y = inv(qgap - invert_code(f["c_blade"], d, k))
    a = qgap + np.interp(y, cal_y, cal_lii)
    win = f["index"] // decim
    win -= win[0]
    fin = np.isfinite(a)
    cnt = np.bincount(win[fin], minlength=win[-1] + 1)
    with np.errstate(invalid="ignore"):
        temperature = np.bincount(win[fin], a[fin], minlength=win[-1] + 1) / cnt
    return y, temperature


def _estimator_args(stage, seen):
    f, _ = _fields(stage, seen)
    cal = None
    if stage.cal is not None:
        dq, y = calibration_points(stage)
        cal = (PchipInterpolator(dq, y, extrapolate=False), stage.cal.clearance_mm, stage.cal.gap_l)
    p = _set_up(stage, seen).settings[0]
    return f, (cal, float(p.d), float(p.k), int(p.decim))


def estimator(stage, seen):
    f, args = _estimator_args(stage, seen)
    return len(f["index"]), best_time(lambda: clearance_estimator(f, *args), repeat=3, min_time=0.0)


# --- NeighbourCompensation ------------------------------------------------------------------

def neighbour_compensation(f, cal, response, blades, revs):
    """The joint solve per revolution (:mod:`stages.clearance.compensate`) with numpy: the
    displacements from a quadratic fit (``np.polyfit``) of the revolution's passage times, each
    blade's averaged over SHIFT_REVOLUTIONS; their share (shift kernel) off Δq; the circulant
    inverse of the reading kernel by FFT; clearance through the PCHIP inverse; and per-blade
    block means (``bincount``)."""
    inv, (ys, kernels, shifts) = cal, response
    y = f["clearance_mm"].copy()
    last = np.full(blades, np.nan)
    disp = np.full(blades, np.nan)
    numbered = np.flatnonzero(f["blade"] >= 0)
    rev = f["revolution"][numbered]
    revs_solved = 0
    for sel in np.split(numbered, np.flatnonzero(np.diff(rev)) + 1):
        b, dq = f["blade"][sel], f["dq"][sel]
        ok = np.isfinite(dq)
        if not ok.any():
            continue
        last[b[ok]] = dq[ok]
        mean_dq = dq[ok].mean()
        ybar = inv(np.clip(mean_dq, inv.x[0], inv.x[-1]))
        taps = np.array([np.interp(ybar, ys, kernels[:, j]) for j in range(kernels.shape[1])])
        sigma = np.array([np.interp(ybar, ys, shifts[:, j]) for j in range(shifts.shape[1])])
        if len(sel) >= SHIFT_MIN_BLADES:
            slot = (b - b[0]) % blades
            p = f["index"][sel] + f["frac"][sel] - (f["index"][sel[0]] + f["frac"][sel[0]])
            c = np.polyfit(slot, p, 2)
            dz = (p - np.polyval(c, slot)) / np.polyval(np.polyder(c), slot)
            disp[b] = np.where(np.isnan(disp[b]), dz, disp[b] + (dz - disp[b]) / SHIFT_REVOLUTIONS)
        revs_solved += 1
        u = np.where(np.isnan(last), 0.0 if revs_solved >= 2 else mean_dq, last)   # never seen: no tip, after a whole revolution
        d = np.nan_to_num(disp)
        for k, sk in enumerate(sigma, start=1):
            u = u - mean_dq * sk * (np.roll(d, -k) - np.roll(d, k))
        kern = np.zeros(blades)
        kern[0] = 1.0 - 2.0 * taps.sum()
        kern[1:len(taps) + 1] += taps
        kern[blades - len(taps):] += taps[::-1]
        solved = np.real(np.fft.ifft(np.fft.fft(u) / np.fft.fft(kern)))
        y[sel[ok]] = inv(solved[b[ok]])
    num = f["blade"] >= 0
    cell = (f["revolution"][num] // revs - f["revolution"][num].min() // revs) * blades + f["blade"][num]
    fin = np.isfinite(y[num])
    with np.errstate(invalid="ignore"):
        blade_y = np.bincount(cell[fin], y[num][fin]) / np.bincount(cell[fin])
    return y, blade_y


def _compensation_args(stage, seen):
    f, _ = _fields(stage, seen)
    dq, y = calibration_points(stage)
    ys, _, shifts = stage.table
    return f, (PchipInterpolator(dq, y, extrapolate=False), (ys, stage.kernels, shifts), int(stage.settings[0].blades),
               int(stage.settings[0].revs_per_block))


def compensation(stage, seen):
    f, args = _compensation_args(stage, seen)
    return len(f["index"]), best_time(lambda: neighbour_compensation(f, *args), repeat=3, min_time=0.0)
