"""Plain numpy/scipy references of the torque chain's readings: the stiffness tracker (route
fusion, the trend Kalman filter and its fixed-lag smoother), the twist's zero-phase low-pass and
the torque with its validity bits."""

from __future__ import annotations

import math

from types import SimpleNamespace

import numpy as np
from scipy import signal

from stages.torque import flags as F

from ..chain_stages import batches
from ..timing import best_time
from .common import _joined, _set_up


# --- StiffnessTracker -------------------------------------------------------------------------

def fuse(readings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The routes' inverse-spread mean and the least spread (rows: f, spread, lbr per route)."""
    f, spread = readings[0::3], readings[1::3]
    ok = np.isfinite(f) & np.isfinite(spread)
    w = np.where(ok, 1.0 / np.where(ok, spread, 1.0), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        fused = np.where(w.sum(0) > 0, (w * np.where(ok, f, 0.0)).sum(0) / w.sum(0), np.nan)
    return fused, np.where(ok, spread, np.inf).min(0)


def trend_filter(z, r, d, q_level, q_slope, slope_sd):
    """The local-linear-trend filter over readings ``z`` (NaN: none) of variances ``r``, epochs
    ``d`` seconds apart: (updated states, covariances, predictions, their covariances), one row
    per epoch from the first reading on, and that first epoch's index."""
    first = int(np.flatnonzero(np.isfinite(z))[0])
    F_ = np.array([[1.0, d], [0.0, 1.0]])
    x = np.array([z[first], 0.0])
    P = np.diag([r[first], (slope_sd * z[first]) ** 2])
    xs, Ps, xp, Pp = [x], [P], [x], [np.full((2, 2), np.inf)]
    for k in range(first + 1, len(z)):
        f2 = x[0] ** 2
        Q = f2 * (q_level ** 2 * d * np.diag([1.0, 0.0])
                  + q_slope ** 2 * np.array([[d ** 3 / 3, d ** 2 / 2], [d ** 2 / 2, d]]))
        x, P = F_ @ x, F_ @ P @ F_.T + Q
        xp.append(x)
        Pp.append(P)
        if np.isfinite(z[k]):
            gain = P[:, 0] / (P[0, 0] + r[k])
            x = x + gain * (z[k] - x[0])
            P = P - np.outer(gain, P[0, :])
        xs.append(x)
        Ps.append(P)
    return np.array(xs), np.array(Ps), np.array(xp), np.array(Pp), first


def rts(xs, Ps, xp, Pp, d):
    """Rauch–Tung–Striebel over the filter's epochs: the smoothed states."""
    F_ = np.array([[1.0, d], [0.0, 1.0]])
    s = xs.copy()
    for k in range(len(xs) - 2, -1, -1):
        if np.linalg.det(Pp[k + 1]) > 0:
            C = Ps[k] @ F_.T @ np.linalg.inv(Pp[k + 1])
        else:  # a random walk: the slope neither kept nor predicted
            C = np.array([[Ps[k][0, 0] / Pp[k + 1][0, 0], 0.0], [0.0, 0.0]])
        s[k] = xs[k] + C @ (s[k + 1] - xp[k + 1])
    return s


def stiffness_tracker(readings, start, cfg):
    """Causal and smoothed frequency (Hz) and lock of the output samples ``start`` on, from the
    routes' readings (rows of the stage's inputs), with the stage's settings record ``cfg``.

    The filter runs once over all epochs; the smoothed value of sample j uses the epochs up to
    j + lag, so the backward pass is rerun over those for each epoch in turn (a ring's worth).
    """
    n = readings.shape[1]
    idx = start + np.arange(n)
    ep = np.flatnonzero(idx % cfg.epoch == 0)
    fused, var = fuse(readings[:, ep])
    z = fused
    r = var / (2 * math.pi * cfg.dt)
    xs, Ps, xp, Pp, first = trend_filter(z, r, cfg.dt, cfg.q_level, cfg.q_slope, cfg.slope_sd)
    ep, read = ep[first:], np.isfinite(z[first:])
    t_ep = idx[ep] - cfg.shift
    last_read = np.maximum.accumulate(np.where(read, idx[ep], -10 ** 9))
    at = np.searchsorted(idx[ep], idx, side="right") - 1   # the filter's epoch at each sample
    held = (at >= 0) & (idx - last_read[np.maximum(at, 0)] <= cfg.hold)
    causal = np.where(held, xs[np.maximum(at, 0), 0] + xs[np.maximum(at, 0), 1] * (idx - t_ep[np.maximum(at, 0)]) * cfg.out_dt, np.nan)
    smooth = np.full(n, np.nan)
    keep = int(math.ceil((cfg.lag + cfg.hold + cfg.shift) / cfg.epoch)) + 4
    for k in range(len(ep)):   # the epochs known when samples j with j + lag in this epoch are due
        lo = max(0, k - keep + 1)
        s = rts(xs[lo:k + 1], Ps[lo:k + 1], xp[lo:k + 1], Pp[lo:k + 1], cfg.dt)
        j = idx[(idx + cfg.lag >= idx[ep[k]]) & ((k + 1 == len(ep)) | (idx + cfg.lag < idx[ep[min(k + 1, len(ep) - 1)]]))]
        f = np.interp(j, t_ep[lo:k + 1], s[:, 0])
        after = j > t_ep[k]
        f[after] = s[-1, 0] + s[-1, 1] * (j[after] - t_ep[k]) * cfg.out_dt
        near = np.abs(t_ep[lo:k + 1][read[lo:k + 1]][None, :] - j[:, None]).astype(float).min(1, initial=np.inf) <= cfg.hold
        smooth[j - start] = np.where(near, f, np.nan)
    return causal, smooth


def _kf_args(stage, seen):
    readings = np.stack([_joined(stage, seen, k) for k in range(len(stage.inputs))])
    return readings, batches(stage, seen)[0][0].start, _set_up(stage, seen).cfg[0]


def kalman(stage, seen):
    readings, start, cfg = _kf_args(stage, seen)
    return readings.size, best_time(lambda: stiffness_tracker(readings, start, cfg), repeat=3, min_time=0.0)


# --- TwistSmoother ----------------------------------------------------------------------------

def twist_smoother(x, taps, ratio, min_weight):
    """The zero-phase low-pass at every ``ratio``-th sample, taps on NaN left out and the rest
    renormalised (NaN with less than ``min_weight`` of the window known)."""
    ok = np.isfinite(x)
    acc = signal.fftconvolve(np.where(ok, x, 0.0), taps, mode="same")[::ratio]
    w = signal.fftconvolve(ok.astype(float), taps, mode="same")[::ratio]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(w >= min_weight, acc / w, np.nan)


def twist(stage, seen):
    from stages.torque.twist import MIN_WEIGHT

    from .torque import fused_twist
    teeth, rate, vg, vt = (_joined(stage, seen, k) for k in range(4))
    st = _set_up(stage, seen)
    fuse = SimpleNamespace(**{k: st.fuse[0][k] for k in st.fuse.dtype.names})

    def run():
        return twist_smoother(fused_twist(teeth, rate, vt, vg, batches(stage, seen)[0][0].start, fuse), st.taps, int(st.cfg[0].ratio), MIN_WEIGHT)
    return len(teeth), best_time(run, repeat=3, min_time=0.0)


# --- StiffnessTorque --------------------------------------------------------------------------

def torque_valid(twist, pflags, c, lock):
    """M = c·δα (eq. 17) where valid, and the validity bits."""
    valid = pflags.astype(np.int32) | np.where(lock > 0, 0, F.NOT_LOCKED)
    valid |= np.where(np.isnan(twist) & ((valid & F.PHASE_BITS_FOR_TWIST) == 0), F.ACQUIRING, 0)
    return np.where(valid == 0, c * twist, np.nan), valid


def torque(stage, seen):
    args = [_joined(stage, seen, k) for k in range(4)]
    return 4 * len(args[0]), best_time(lambda: torque_valid(*args), repeat=3, min_time=0.0)


__all__ = ["kalman", "stiffness_tracker", "torque", "torque_valid", "twist", "twist_smoother"]
