"""Plain numpy/scipy implementations of the chains' computations, for the benchmark table only.

Each ``REFERENCES[stage class name](stage, seen) -> (samples, seconds)`` does what the stage does
with the vectorised tools an engineer would reach for first (``scipy.signal`` filters, numpy
crossings and interpolation, ``scipy.ndimage`` moving filters, ``find_peaks``, batched least
squares). They are timed, not used: accuracy comes from the stages. Each works offline on the
whole input at once (``_joined``), so it is timed without the stage's chunking or its checks for
gaps in the input; ``tests/test_benchmarks_plain.py`` checks each computes what its stage does.
The stage parameters are read from a copy of the stage (set up outside the timed call).
"""

from __future__ import annotations

import copy
import math

import numpy as np
from scipy import ndimage, signal
from scipy.interpolate import PchipInterpolator

from stages.clearance import kernels as CK
from stages.clearance.estimate import TEMPERATURE_RATE_HZ
from stages.torque.phase import HYSTERESIS
from stages.torque.tracker import BAND_ORDER

from .chain_stages import batches
from .timing import best_time


def _joined(stage, seen, k=0):
    return np.concatenate([b[k].samples for b in batches(stage, seen)]).astype(np.float64)


def _fields(stage, seen):
    evs = [b[0] for b in batches(stage, seen)]
    return {k: np.concatenate([e.fields[k] for e in evs]) for k in evs[0].fields}, evs[0].rate_hz


def _set_up(stage, seen):
    """A copy of ``stage`` whose rate-dependent parameters are set (one chunk processed)."""
    stage = copy.deepcopy(stage)
    stage.process(*batches(stage, seen)[0])
    return stage


# --- Separate ---------------------------------------------------------------------------------

def separate(stage, seen):
    """Carrier high-pass and vibration low-pass/decimate/high-pass with sosfilt."""
    x = np.nan_to_num(_joined(stage, seen))
    stage = _set_up(stage, seen)
    hp = stage.hp[None, :]
    vhp = stage.vhp[None, :]

    def run():
        car = signal.sosfilt(hp, x).astype(np.float32)
        w = signal.sosfilt(stage.lp, x)[::stage.decim]
        return car, signal.sosfilt(vhp, w).astype(np.float32)
    return len(x), best_time(run, repeat=3, min_time=0.0)


# --- PhaseDifference --------------------------------------------------------------------------

def upward_crossings(x, amp_window, amp_min, hyst=HYSTERESIS):
    """Sub-sample times of the upward zero crossings of ``x`` (NaN: untrusted), with hysteresis.

    A crossing between samples k−1 and k counts if the signal went below −``hyst``·amplitude
    since the previous candidate crossing (which equals "since the previous counted one": a
    rejected candidate had no such dip before it either); amplitude = moving maximum of |x| over
    the last ``amp_window`` samples. The crossing is the root of the cubic through samples
    k−2 … k+1 (Newton from the straight line between k−1 and k; the line where that fails).
    """
    ok = np.isfinite(x)
    x = np.where(ok, x, 0.0)
    amp = ndimage.maximum_filter1d(np.abs(x), amp_window, origin=(amp_window - 1) // 2)
    below = ok & (x < -hyst * amp)
    idx = np.arange(len(x))
    last_below = np.maximum.accumulate(np.where(below, idx, -1))
    k = np.flatnonzero((x[1:] >= 0.0) & (x[:-1] < 0.0) & ok[1:] & ok[:-1]) + 1
    k = k[(k >= 2) & (k < len(x) - 1)]
    k = k[ok[k - 2] & ok[k + 1] & (amp[k + 1] >= amp_min)]
    prev = np.concatenate(([-1], k[:-1]))
    k = k[last_below[k - 1] > prev]
    y0, y1, y2, y3 = x[k - 2], x[k - 1], x[k], x[k + 1]
    lin = -y1 / (y2 - y1)
    c1 = -y0 / 3.0 - 0.5 * y1 + y2 - y3 / 6.0
    c2 = 0.5 * y0 - y1 + 0.5 * y2
    c3 = (y3 - y0) / 6.0 + 0.5 * (y1 - y2)
    u = lin.copy()
    good = np.ones(len(k), bool)
    for _ in range(4):
        d = c1 + u * (2.0 * c2 + 3.0 * c3 * u)
        good &= d > 0.0
        u = np.where(good, u - (y1 + u * (c1 + u * (c2 + c3 * u))) / np.where(good, d, 1.0), lin)
    u = np.where(good & (u >= 0.0) & (u <= 1.0), u, lin)
    return k - 1 + u, amp


def phase_difference(x1, x2, start, *, teeth, psi0, period, fs, amp_window, amp_min, speed_min):
    """ψ (revolution mean, unwrapped), speed and twist of the carriers on the output grid (eq. 16).

    At each gearbox tooth j the turbine crossing count is interpolated between its bracketing
    crossings, ψ_j = 2π·(c2(t1_j) − j); a jump of more than π between teeth or untrusted samples
    start a new acquisition, whose first whole revolution puts ψ within π of ψ0. The revolution
    mean is a difference of cumulative sums. Each output sample holds the last tooth completed
    by then (its turbine crossing detected, one sample of look-ahead).
    """
    t1, amp1 = upward_crossings(x1, amp_window, amp_min)
    t2, amp2 = upward_crossings(x2, amp_window, amp_min)
    b = np.searchsorted(t2, t1, side="right")
    inside = (b >= 1) & (b < len(t2))
    t1, j, b = t1[inside], np.flatnonzero(inside), b[inside]
    frac = (t1 - t2[b - 1]) / (t2[b] - t2[b - 1])
    psi = 2.0 * math.pi * (b + frac - j)
    done = start + np.floor(t2[b]).astype(np.int64) + 2  # the global sample the tooth is known at
    # a new acquisition after a slip (the slipped tooth itself is dropped) or untrusted samples
    bad = np.cumsum(~(np.isfinite(x1) & np.isfinite(x2)))
    slip = np.concatenate(([False], np.abs(np.diff(psi)) > math.pi))
    new = slip | np.concatenate(([True], bad[done[1:] - 1 - start] != bad[done[:-1] - 1 - start]))
    seg = np.cumsum(new)
    first = np.flatnonzero(new)
    pos = np.arange(len(psi)) - first[seg - 1] - slip[first[seg - 1]]  # teeth in the ring before j
    cs = np.concatenate(([0.0], np.cumsum(psi)))
    full = pos >= teeth
    jj = np.flatnonzero(full)
    mean = np.full(len(psi), np.nan)
    mean[jj] = (cs[jj + 1] - cs[jj + 1 - teeth]) / teeth
    speed = np.full(len(psi), np.nan)
    speed[jj] = 2.0 * math.pi * fs / (t1[jj] - t1[jj - teeth])
    first_full = np.full(seg[-1] + 1 if len(seg) else 1, -1)
    first_full[seg[jj][::-1]] = jj[::-1]  # the first whole revolution of each acquisition
    wraps = np.round((psi0 - mean[first_full[seg]]) / (2.0 * math.pi))
    psi_rev = mean + 2.0 * math.pi * wraps
    # the output grid
    g = np.arange(-(-start // period), -(-(start + len(x1)) // period)) * period
    last = np.searchsorted(done, g, side="right") - 1
    have = last >= 0
    o_psi = np.where(have, psi_rev[np.maximum(last, 0)], np.nan)
    o_speed = np.where(have, speed[np.maximum(last, 0)], np.nan)
    carrier = (amp1[g - start] >= amp_min) & (amp2[g - start] >= amp_min)
    o_speed[~carrier] = np.nan
    o_twist = (o_psi - psi0) / teeth
    o_twist[~(o_speed >= speed_min) | (np.abs(o_psi - psi0) > math.pi)] = np.nan
    return o_psi, o_speed, o_twist


def _phase_args(stage, seen):
    st = _set_up(stage, seen)
    x1, x2 = _joined(stage, seen, 0), _joined(stage, seen, 1)
    start = batches(stage, seen)[0][0].start
    tooth_at_min = st.rate * 2 * math.pi / (st.teeth * st.speed_min)
    kw = dict(teeth=st.teeth, psi0=st.psi0, period=st.period, fs=st.rate,
              amp_window=int(2 * tooth_at_min), amp_min=st.amp_min, speed_min=st.speed_min)
    return x1, x2, start, kw


def phase(stage, seen):
    x1, x2, start, kw = _phase_args(stage, seen)
    return 2 * len(x1), best_time(lambda: phase_difference(x1, x2, start, **kw), repeat=3, min_time=0.0)


# --- FrequencyTracker -------------------------------------------------------------------------

def _ema(x, a, y0=0.0, axis=-1):
    """Exponential smoothing y ← y + a·(x − y) along ``axis``, starting from y0."""
    zi = np.expand_dims(np.asarray((1.0 - a) * y0, dtype=np.result_type(x, np.float64)), axis)
    y, _ = signal.lfilter([a], [1.0, a - 1.0], x, axis=axis, zi=zi)
    return y


def _poles(nu, delta_rel, bw_rel, band_rel, dt):
    """The three resonant filters' poles and input gain, and the reading band's poles and gains
    (a Butterworth low-pass of cut-off band_rel·ν shifted up to ν, each section unit gain at ν)."""
    om = nu * (1.0 + np.array([-1.0, 0.0, 1.0]) * delta_rel)
    r = math.exp(-math.pi * bw_rel * nu * dt)
    poles, g = r * np.exp(2j * math.pi * om * dt), 1.0 - r
    k = np.arange(BAND_ORDER)
    unit = np.exp(1j * math.pi * (2 * k + BAND_ORDER + 1) / (2 * BAND_ORDER))  # Butterworth poles
    s = 2 * math.pi * nu * (band_rel * unit + 1j)
    band = np.exp(s * dt)
    return poles, g, band, 1.0 - band * np.exp(-2j * math.pi * nu * dt)


def _centre_step(p1, p2, p3):
    """ν's step in units of Δ (the vertex of the parabola 1/P through the three envelope powers,
    limited to ±1) and whether the line is centred; else one Δ towards the larger outer one."""
    y1, y2, y3 = 1.0 / p1, 1.0 / p2, 1.0 / p3
    curv = y1 - 2.0 * y2 + y3
    if curv > 0.0 and abs(0.5 * (y1 - y3) / curv) <= 1.0:
        return 0.5 * (y1 - y3) / curv, True
    return (1.0 if p3 > p1 else -1.0), False


def frequency_tracker(u, start, st, nu):
    """Envelopes, ν, the line's frequency and lock on the output grid from ν = ``nu``; ``st`` a
    FrequencyTracker set up for u's rate (its parameters only).

    The three resonant filters (eq. 18, complex one-pole form), the envelope smoothing, the
    reading band (complex one-pole sections in cascade), its leaky integral and their two lag
    products run with ``lfilter`` over each block of ``step`` samples;
    between blocks ν moves by eq. 19-20 (the Newton step on 1/x̄² of the stage, search and
    re-search gains, clamp). The update is sequential, so the blocks are a Python loop. The
    input power's smoothing does not depend on ν and is one ``lfilter`` per run of trusted
    samples.
    """
    dt, n = 1.0 / st.rate, len(u)
    ok = np.isfinite(u)
    msu = np.zeros(n)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        msu[a:b] = _ema(u[a:b] ** 2, st.ema_power)
    # block ends: after each step sample, and around untrusted samples (they restart the filters)
    steps = np.flatnonzero((start + np.arange(n)) % st.step == 0) + 1
    ends = np.union1d(np.union1d(steps, edges), [n])
    ends = ends[ends > 0]
    out_i = np.arange(-(-start // st.out_period), -(-(start + n) // st.out_period)) * st.out_period - start
    env = np.zeros((3, len(out_i)))
    nu_out = np.empty(len(out_i))
    f_out = np.full(len(out_i), np.nan)
    lock_out = np.zeros(len(out_i), dtype=np.int32)
    ema_r, settle, found = 1.0, st.settle_n, False
    z, p_env = np.zeros(3, complex), np.zeros(3)
    yb, last, lag = np.zeros(BAND_ORDER + 1, complex), np.zeros(2, complex), np.zeros(2, complex)
    poles, g, band, band_g = _poles(nu, st.delta_rel, st.bw_rel, st.band_rel, dt)
    o0 = 0
    a = 0
    for b in ends:
        o1 = np.searchsorted(out_i, b)
        if not ok[a]:  # a run of untrusted samples: the filters restart, ν is kept
            z[:], p_env[:], ema_r, settle, found = 0.0, 0.0, 1.0, st.settle_n, False
            yb[:], last[:], lag[:] = 0.0, 0.0, 0.0
            nu_out[o0:o1] = nu
            a, o0 = b, o1
            continue
        x = u[a:b]
        zs = np.empty((3, b - a), complex)
        for q in range(3):
            zs[q], _ = signal.lfilter([g], [1.0, -poles[q]], x, zi=[poles[q] * z[q]])
        z = zs[:, -1].copy()
        pw = _ema(4.0 * (zs.real ** 2 + zs.imag ** 2), st.ema_env, p_env)
        p_env = pw[:, -1].copy()
        y = x.astype(complex)
        for q in range(BAND_ORDER):
            y, _ = signal.lfilter([band_g[q]], [1.0, -band[q]], y, zi=[band[q] * yb[q]])
            yb[q] = y[-1]
        yx, _ = signal.lfilter([dt], [1.0, -st.leak], y, zi=[st.leak * yb[-1]])
        yb[-1] = yx[-1]
        both = np.stack([y, yx])
        lags = _ema(both * np.conj(np.concatenate((last[:, None], both[:, :-1]), axis=1)), st.ema_freq, lag)
        last, lag = both[:, -1].copy(), lags[:, -1].copy()
        settled = settle - np.arange(1, b - a + 1) <= 0
        settle = max(0, settle - (b - a))
        k = out_i[o0:o1] - a
        e = np.sqrt(pw[:, k])
        with np.errstate(invalid="ignore"):
            f = np.where(lags[0, k] != 0.0, np.angle(lags[:, k]).sum(axis=0) / (4 * math.pi * dt), np.nan)
        f_out[o0:o1] = f

        def locks(nu, ema_r):
            ok_nu = settled[k] & (st.f_min < nu < st.f_max)
            power = 2.0 * st.power_share * msu[a + k]
            centred = ok_nu & (ema_r < st.r_lock) & (e[1] >= e[0]) & (e[1] >= e[2]) & (e[1] ** 2 >= power)
            seen = found | (np.concatenate(([0], np.cumsum(centred)[:-1])) > 0)  # locked before
            with np.errstate(invalid="ignore"):
                near = (np.abs(f / nu - 1.0) < st.delta_rel) & ((e ** 2).sum(axis=0) >= power)
            return centred | (ok_nu & seen & near)
        step_now = (start + b - 1) % st.step == 0 and settle == 0 and np.all(p_env > 0.0)
        at_end = len(k) and k[-1] == b - a - 1
        before = slice(0, len(k) - 1 if step_now and at_end else len(k))
        lk = locks(nu, ema_r)
        nu_out[o0:o1] = nu
        found |= bool(lk[before].any())
        if step_now:
            move, centred = _centre_step(*p_env)
            ema_r += st.ema_step * ((0.0 if centred else 1.0) - ema_r)
            gain = (st.reacquire_gain if found else st.search_gain) if ema_r > st.search_when else st.gain
            nu = min(max(nu + gain * st.delta_rel * nu * move, st.f_min), st.f_max)
            poles, g, band, band_g = _poles(nu, st.delta_rel, st.bw_rel, st.band_rel, dt)
            if at_end:
                lk[-1] = locks(nu, ema_r)[-1]
                nu_out[o1 - 1] = nu
                found |= bool(lk[-1])
        env[:, o0:o1] = e
        lock_out[o0:o1] = lk
        a, o0 = b, o1
    return env.astype(np.float32), nu_out, f_out, lock_out


def _tracker_args(stage, seen):
    return _joined(stage, seen), batches(stage, seen)[0][0].start, _set_up(stage, seen), float(stage.st[0])


def tracker(stage, seen):
    args = _tracker_args(stage, seen)
    return len(args[0]), best_time(lambda: frequency_tracker(*args), repeat=3, min_time=0.0)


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
        ok2, pos2, val2 = _dip_fit(x, c, pos, code, a, top[c], shape_p, max(3, int(0.2 * width + 0.5)))
        ok2 &= ok & (np.abs(pos2 - pos) < 1.0) & (np.abs(val2 - code) < 0.03 * (top[c] - code))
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
    p = st.prm
    kw = dict(enter=p[0], leave=p[1], fit_blade=p[3], fit_gap=p[4], opr_hi=p[5], opr_lo=p[6],
              shape_p=p[7], decim=st.decim)
    return x, opr, batches(stage, seen)[0][0].start, kw


def detector(stage, seen):
    x, opr, start, kw = _detector_args(stage, seen)
    n = len(x) * len(stage.inputs)
    return n, best_time(lambda: passage_detector(x, opr, start, **kw), repeat=3, min_time=0.0)


# --- BladeNumbering ---------------------------------------------------------------------------

def blade_numbering(f, blades, use_opr, offset):
    """Blade and revolution of each detection, the keep mask, and ΔC = C̄_II − C_I (eq. 9).

    With the pulse: blade = round((t − t_pulse)/T_rev·N − offset); detections more than a
    quarter pitch off a blade position, and repeats of the previous blade, are dropped. Without
    it: steps of round(Δt/T_blade) from the first blade, T_blade the median of the nine nearest
    intervals (T_blade·N also stands in for the revolution period until a second pulse is seen).
    """
    pos = f["index"] + f["frac"]
    gaps = np.diff(pos)
    pitch = np.concatenate(([np.nan], ndimage.median_filter(gaps, 9, mode="nearest") if len(gaps) else gaps))
    if use_opr:  # one revolution period not yet measured (a single pulse so far): N blade pitches
        t_rev = np.where(np.isnan(f["opr_period"]), blades * pitch, f["opr_period"])
        ph = (pos - f["opr_ref"]) / t_rev * blades - offset
        kk = np.floor(ph + 0.5)
        keep = ~(np.abs(ph - kk) > 0.25)
        have = np.isfinite(kk)
        kk = np.where(have, kk, 0).astype(np.int64)
        rev = np.where(have, np.nan_to_num(f["opr_count"]).astype(np.int64) - 1 + kk // blades, -1)
        blade = np.where(have, kk % blades, -1)
        num = np.flatnonzero(keep & have)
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
    args = (stage.blades, stage.use_opr, stage.offset)
    return len(f["index"]), best_time(lambda: blade_numbering(f, *args), repeat=3, min_time=0.0)


# --- ClearanceEstimator -----------------------------------------------------------------------

def calibration_points(stage):
    """(Δq, clearance) of the rig's calibration, sorted by Δq: the breakpoints of the stage's
    interpolant (set up from the rig in its constructor) and its values there."""
    bp, coef, _, _ = stage.cal
    dx = bp[-1] - bp[-2]
    last = ((coef[0, -1] * dx + coef[1, -1]) * dx + coef[2, -1]) * dx + coef[3, -1]
    return bp, np.append(coef[3], last)


def _q(c, d, k):
    r = np.asarray(c, float) * (1.0 - d) / k
    return (d - r) / (r - 1.0)


def clearance_estimator(f, cal, d, k, blades, revs, decim):
    """Clearance per passage (Δq = mean(q_II) − q_I through the PCHIP inverse), the temperature
    indicator a = q_II + l_II(y) averaged per ``decim`` samples, and per-blade means over blocks
    of ``revs`` revolutions (``bincount``)."""
    qb, qa = _q(f["gap_before"], d, k), _q(f["gap_after"], d, k)
    qgap = np.where(np.isnan(qb), qa, np.where(np.isnan(qa), qb, 0.5 * (qb + qa)))
    if cal is None:  # no calibration in the rig: no clearance
        return np.full(len(qgap), np.nan), np.full(0, np.nan), np.full(0, np.nan), np.full(0, np.nan)
    inv, cal_y, cal_lii = cal
    y = inv(qgap - _q(f["c_blade"], d, k))
    fit_failed = (f["flags"] & (CK.FLAG_BLADE_FIT | CK.FLAG_GAP_FIT)) != 0
    y[fit_failed] = np.nan
    a = qgap + np.interp(y, cal_y, cal_lii)
    win = f["index"] // decim
    win -= win[0]
    fin = np.isfinite(a)
    cnt = np.bincount(win[fin], minlength=win[-1] + 1)
    with np.errstate(invalid="ignore"):
        temperature = np.bincount(win[fin], a[fin], minlength=win[-1] + 1) / cnt
    num = (f["blade"] >= 0) & (f["revolution"] >= 0) & np.isfinite(y)
    cell = (f["revolution"][num] // revs) * blades + f["blade"][num]
    cnt = np.bincount(cell)
    with np.errstate(invalid="ignore"):
        blade_y = np.bincount(cell, y[num]) / cnt
        blade_dc = np.bincount(cell, f["delta_code"][num]) / cnt
    return y, temperature, blade_y, blade_dc


def _estimator_args(stage, seen):
    f, rate = _fields(stage, seen)
    cal = None
    if stage.cal is not None:
        dq, y = calibration_points(stage)
        _, _, cal_y, cal_lii = stage.cal
        cal = (PchipInterpolator(dq, y, extrapolate=False), cal_y, cal_lii)
    decim = max(1, round(rate / TEMPERATURE_RATE_HZ))
    return f, (cal, stage.d, stage.k, stage.blades, stage.revs, decim)


def estimator(stage, seen):
    f, args = _estimator_args(stage, seen)
    return len(f["index"]), best_time(lambda: clearance_estimator(f, *args), repeat=3, min_time=0.0)


REFERENCES = {"Separate": separate, "PhaseDifference": phase, "FrequencyTracker": tracker,
              "PassageDetector": detector, "BladeNumbering": numbering, "ClearanceEstimator": estimator}
