"""Plain numpy/scipy references of the torque stages (Separate, PhaseDifference, FrequencyTracker)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from scipy import ndimage, signal

from stages.torque.crossings import HYSTERESIS
from stages.torque.tracker import BAND_ORDER

from ..chain_stages import batches
from ..timing import best_time
from .common import _joined, _set_up


def _settings(stage, seen) -> SimpleNamespace:
    """The kernel settings record of a set-up copy of ``stage``, as attributes."""
    cfg = _set_up(stage, seen).cfg[0]
    return SimpleNamespace(**{k: cfg[k].tolist() if cfg[k].ndim else cfg[k].item() for k in cfg.dtype.names})


# --- Separate ---------------------------------------------------------------------------------

def separate(stage, seen):
    """Carrier high-pass and vibration low-pass/decimate/high-pass with sosfilt."""
    x = np.nan_to_num(_joined(stage, seen))
    cfg = _settings(stage, seen)
    hp = np.array([cfg.carrier_hp])
    vhp = np.array([cfg.vibration_hp])
    lp = np.array(cfg.vibration_lp)

    def run():
        car = signal.sosfilt(hp, x).astype(np.float32)
        w = signal.sosfilt(lp, x)[::cfg.decim]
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
    cfg = _settings(stage, seen)
    x1, x2 = _joined(stage, seen, 0), _joined(stage, seen, 1)
    start = batches(stage, seen)[0][0].start
    kw = dict(teeth=cfg.teeth, psi0=cfg.psi0, period=cfg.out_period, fs=cfg.rate_hz,
              amp_window=int(cfg.max_gap), amp_min=cfg.amp_min, speed_min=cfg.speed_min)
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
    """Envelopes, ν, the line's frequency and lock on the output grid from ν = ``nu``; ``st`` the
    kernel settings of a FrequencyTracker set up for u's rate (``_settings``).

    The three resonant filters (eq. 18, complex one-pole form), the envelope smoothing, the
    reading band (complex one-pole sections in cascade), its leaky integral and their two lag
    products run with ``lfilter`` over each block of ``step`` samples;
    between blocks ν moves by eq. 19-20 (the Newton step on 1/x̄² of the stage, search and
    re-search gains, clamp). The update is sequential, so the blocks are a Python loop. The
    input power's smoothing does not depend on ν and is one ``lfilter`` per run of trusted
    samples.
    """
    dt, n = st.dt, len(u)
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
    poles, g, band, band_g = _poles(nu, st.delta_rel, st.bandwidth_rel, st.band_rel, dt)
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
            centred = ok_nu & (ema_r < st.lock_step) & (e[1] >= e[0]) & (e[1] >= e[2]) & (e[1] ** 2 >= power)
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
            poles, g, band, band_g = _poles(nu, st.delta_rel, st.bandwidth_rel, st.band_rel, dt)
            if at_end:
                lk[-1] = locks(nu, ema_r)[-1]
                nu_out[o1 - 1] = nu
                found |= bool(lk[-1])
        env[:, o0:o1] = e
        lock_out[o0:o1] = lk
        a, o0 = b, o1
    return env.astype(np.float32), nu_out, f_out, lock_out


def _tracker_args(stage, seen):
    return _joined(stage, seen), batches(stage, seen)[0][0].start, _settings(stage, seen), float(stage.state[0].nu)


def tracker(stage, seen):
    args = _tracker_args(stage, seen)
    return len(args[0]), best_time(lambda: frequency_tracker(*args), repeat=3, min_time=0.0)
