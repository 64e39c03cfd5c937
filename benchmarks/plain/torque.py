"""Plain numpy/scipy references of the torque stages Separate and PhaseDifference and of the
twist's fusion with the vibration EMF (the tracker's is ``tracker.py``, the readings' and the
twist's low-pass ``stiffness.py``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from scipy import ndimage, signal

from stages.torque.crossings import HYSTERESIS

from .teeth import pattern_corrected, segments, tooth_grid, window_phases

from ..chain_stages import batches
from ..timing import best_time
from .common import _joined, _set_up


def _settings(stage, seen) -> SimpleNamespace:
    """The kernel settings record of a set-up copy of ``stage``, as attributes."""
    cfg = _set_up(stage, seen).cfg[0]
    return SimpleNamespace(**{k: np.array(cfg[k]) if cfg[k].ndim else cfg[k].item() for k in cfg.dtype.names})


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


def phase_difference(x1, x2, start, *, teeth, psi0, period, fs, amp_window, amp_min, speed_min,
                     grid=None):
    """ψ (revolution mean, unwrapped), speed and twist of the carriers on the output grid (eq. 16),
    and with ``grid`` (the per-tooth twist's: grid, grid_delay, rate_sos, rate_settle,
    pattern_weight) the per-tooth twist and its band-passed rate on the vibration grid.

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
    if grid is None:
        return o_psi, o_speed, o_twist
    # each two-tooth window of an acquisition, centred on its second tooth on (as the stage)
    x1f, x2f = np.nan_to_num(x1), np.nan_to_num(x2)
    tau, value = [np.array([float(start)])], [np.array([np.nan])]   # no tooth before the start
    last_twist = np.full(len(psi), np.nan)   # the causal twist after each tooth
    for a, b in segments(new):
        if b - a < 3:
            continue
        # window w centred on tooth jm, from tooth ja to tooth jc (known at jc)
        ja, jm, jc = np.arange(a, b - 2), np.arange(a + 1, b - 1), np.arange(a + 2, b)
        d = window_phases(x1f, x2f, t1[ja], t1[jm], t1[jc])
        coarse = psi[jm]
        fine = d + 2 * np.pi * np.round((coarse - d) / (2 * np.pi))
        psi_fix = pattern_corrected(fine, teeth, grid.pattern_weight)
        ok = full[jc] & (speed[jc] >= speed_min) & (np.abs(psi_rev[jc] - psi0) <= math.pi)
        tau.append(start + t1[jm])
        value.append(np.where(ok, (psi_fix + 2 * np.pi * wraps[jc] - psi0) / teeth, np.nan))
        last_twist[jc] = np.where(ok, np.where(np.isfinite(value[-1]), value[-1], (psi_rev[jc] - psi0) / teeth), np.nan)
    tau, value = np.concatenate(tau), np.concatenate(value)
    gi = np.arange(-(-start // grid.grid), -(-(start + len(x1) - grid.grid_delay) // grid.grid))
    v, rate = tooth_grid(tau, value, gi * grid.grid, fs / grid.grid, grid.rate_sos, grid.rate_settle)
    o_tooth = np.where(have, last_twist[np.maximum(last, 0)], np.nan)
    o_tooth[np.isnan(o_twist)] = np.nan
    return o_psi, o_speed, o_tooth, v, rate


def _phase_args(stage, seen):
    cfg = _settings(stage, seen)
    x1, x2 = _joined(stage, seen, 0), _joined(stage, seen, 1)
    start = batches(stage, seen)[0][0].start
    kw = dict(teeth=cfg.teeth, psi0=cfg.psi0, period=cfg.out_period, fs=cfg.rate_hz,
              amp_window=int(cfg.max_gap), amp_min=cfg.amp_min, speed_min=cfg.speed_min, grid=cfg)
    return x1, x2, start, kw


def phase(stage, seen):
    x1, x2, start, kw = _phase_args(stage, seen)
    return 2 * len(x1), best_time(lambda: phase_difference(x1, x2, start, **kw), repeat=3, min_time=0.0)


# --- TwistSmoother's fusion -------------------------------------------------------------------

def fused_twist(teeth, rate, turbine, gearbox, start, fuse):
    """The per-tooth twist with the EMF's oscillation (``twist.fuse_kernel``, all at once): the
    sensors' polarity from the decaying correlation at the updates, the decaying sums by lfilter,
    the gain, delay and coherence at the updates, K by sosfilt, the correction ``lag`` samples
    back; the last ``lag`` samples uncorrected."""
    from stages.torque.twist import COHERENCE_FULL, COHERENCE_OFF, FUSE_UPDATE, POLARITY_CORR

    decay = lambda x: signal.lfilter([1.0], [1.0, -fuse.forget], x)   # noqa: E731
    g = start + np.arange(len(turbine))
    at = (g % FUSE_UPDATE == 0)
    both = np.isfinite(turbine) & np.isfinite(gearbox)
    tt, gg, tg = (decay(np.where(both, x, 0.0)) for x in (turbine * turbine, gearbox * gearbox, turbine * gearbox))
    decided = at & (tt * gg > 0) & (np.abs(tg) >= POLARITY_CORR * np.sqrt(tt * gg))
    last = np.maximum.accumulate(np.where(decided, np.arange(len(g)), -1))
    after = np.where(last >= 0, np.where(tg[np.maximum(last, 0)] < 0, 1.0, -1.0), 1.0)
    sign = np.concatenate([[1.0], after[:-1]])   # a sample uses the sign decided before it
    u = turbine - sign * gearbox
    u_prev = np.concatenate([[np.nan], turbine[:-1]]) - sign * np.concatenate([[np.nan], gearbox[:-1]])
    v = (u - u_prev) * fuse.rate_hz
    ok = np.isfinite(rate) & np.isfinite(v)
    uu, vv, rr = (np.where(ok, x, 0.0) for x in (u, v, rate))
    s = [decay(p) for p in (uu * uu, uu * vv, vv * vv, uu * rr, vv * rr, rr * rr)]
    det = s[0] * s[2] - s[1] * s[1]
    seen = np.cumsum(ok)
    use = bool(fuse.fused) & (seen > fuse.warm) & (det > 0) & (s[5] > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        a, b = (s[3] * s[2] - s[4] * s[1]) / det, (s[4] * s[0] - s[3] * s[1]) / det
        weight = np.clip(((a * s[3] + b * s[4]) / s[5] - COHERENCE_OFF) / (COHERENCE_FULL - COHERENCE_OFF), 0, 1)
        weight = np.minimum(weight, (seen - fuse.warm) / fuse.warm)
    # updated on the global grid every FUSE_UPDATE samples, held between (a, b kept when unused)
    last_at = np.maximum.accumulate(np.where(at, np.arange(len(u)), -1))
    kept = np.maximum.accumulate(np.where(at & use, np.arange(len(u)), -1))
    pick = lambda x, k: np.where(k >= 0, x[np.maximum(k, 0)], 0.0)   # noqa: E731
    a, b = pick(a, kept), pick(b, kept)
    weight = pick(np.where(use, weight, 0.0), last_at)
    d = np.where(ok, weight * (a * uu + b * vv - rr), 0.0)
    y = signal.sosfilt(fuse.sos, d)
    lag = int(fuse.lag)
    return teeth + np.concatenate([y[lag:], np.zeros(lag)])
