"""Plain numpy/scipy reference of the FrequencyTracker: the same filters with ``lfilter`` over
blocks of samples between the tracker's events, the events in Python between them."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from scipy import signal

from stages.torque.acquire import ACQUIRE_PROMINENCE, ACQUIRE_STEP_REL, LOBE_BINS, MIN_AWAY
from stages.torque.resonators import (BAND_M2, BAND_NOISE, BAND_ORDER, LBR_WEIGHT, SIDE_REL,
                                      WIDTH_MIN_REL, WIDTH_UNKNOWN_REL)
from stages.torque.tracker import LBR_LOCK, READING_SETTLE

from ..chain_stages import batches
from ..timing import best_time
from .common import _set_up


def _ema(x, a, y0=0.0):
    """Exponential smoothing y ← y + a·(x − y), starting from y0."""
    y, _ = signal.lfilter([a], [1.0, a - 1.0], x, zi=[(1.0 - a) * y0])
    return y


def _one_pole(x, pole, gain, state):
    """y ← pole·y + gain·x from y = ``state``."""
    y, _ = signal.lfilter([gain], [1.0, -pole], x, zi=[pole * state])
    return y


def spectrum_peak(x, dt, f_min, f_max):
    """The Hann-windowed spectrum's peak over the search range (a DFT at each candidate) and its
    prominence over the candidates off its main lobe."""
    n = len(x)
    xw = x * (0.5 - 0.5 * np.cos(2 * np.pi * (np.arange(n) + 0.5) / n))
    k = np.arange(int(math.log(f_max / f_min) / math.log1p(ACQUIRE_STEP_REL)) + 1)
    f = f_min * (1.0 + ACQUIRE_STEP_REL) ** k
    power = np.abs(np.exp(-2j * np.pi * np.outer(f, np.arange(1, n + 1)) * dt) @ xw) ** 2
    best = int(np.argmax(power))
    frac = 0.0
    if 0 < best < len(k) - 1:
        a, b, c = np.log(power[best - 1:best + 2])
        if a - 2 * b + c < 0:
            frac = 0.5 * (a - c) / (a - 2 * b + c)
    f_peak = f_min * (1.0 + ACQUIRE_STEP_REL) ** (best + frac)
    away = power[np.abs(f - f_peak) * n * dt > LOBE_BINS]
    if len(away) < MIN_AWAY:
        return f_peak, 0.0
    return f_peak, power[best] / np.median(away)


class PlainTracker:
    """The tracker's state, and its filters run block by block."""

    def __init__(self, cfg, nu, acquire_n, ema_width):
        self.c, self.nu, self.acquire_n, self.ema_width = cfg, nu, acquire_n, ema_width
        self.restart()

    def restart(self):
        self.z, self.p_env = np.zeros(3, complex), np.zeros(3)
        self.band, self.y_int, self.last = np.zeros(BAND_ORDER, complex), 0j, np.zeros(2, complex)
        self.lag, self.b_pow = np.zeros(2, complex), 0.0
        self.side, self.side_pow = np.zeros(2, complex), np.zeros(2)
        self.msu, self.off_centre, self.settle = 0.0, 1.0, self.c.settle_n
        self.found = self.seeded = False
        self.window, self.age = [], 0
        self.band_settle = self._band_settle()
        if not hasattr(self, "width"):
            self.width = np.nan

    def _band_settle(self):
        return int(math.ceil(READING_SETTLE / (2 * math.pi * self.c.band_rel * self.nu * self.c.dt)))

    def poles(self):
        c, nu = self.c, self.nu
        r = math.exp(-math.pi * c.bandwidth_rel * nu * c.dt)
        om = nu * (1.0 + np.array([-1.0, 0.0, 1.0]) * c.delta_rel)
        k = np.arange(BAND_ORDER)
        s = 2 * math.pi * nu * (c.band_rel * np.exp(1j * math.pi * (2 * k + BAND_ORDER + 1) / (2 * BAND_ORDER)) + 1j)
        band = np.exp(s * c.dt)
        side = r * np.exp(2j * math.pi * nu * (1.0 + np.array([-1.0, 1.0]) * SIDE_REL) * c.dt)
        return r * np.exp(2j * math.pi * om * c.dt), 1.0 - r, band, 1.0 - band * np.exp(-2j * math.pi * nu * c.dt), side

    def run(self, x):
        """Filter the block ``x``; return per-sample arrays (envelope powers, lag products,
        band and side powers, input power, settle count) without keeping the state."""
        c = self.c
        res, g, band, band_g, side_p = self.poles()
        zs = np.array([_one_pole(x, res[q], g, self.z[q]) for q in range(3)])
        p_env = np.array([_ema(4 * np.abs(zs[q]) ** 2, c.ema_env, self.p_env[q]) for q in range(3)])
        y, bands = x.astype(complex), []
        for q in range(BAND_ORDER):
            y = _one_pole(y, band[q], band_g[q], self.band[q])
            bands.append(y)
        y_int = _one_pole(y, c.leak, c.dt, self.y_int)
        gated = self.age + np.arange(len(x)) >= self.band_settle
        lags = []
        for v, last, lag in ((y, self.last[0], self.lag[0]), (y_int, self.last[1], self.lag[1])):
            prod = v * np.conj(np.concatenate(([last], v[:-1])))
            k0 = int(np.argmax(gated)) if gated.any() else len(x)
            out = np.full(len(x), lag, complex)
            if k0 < len(x):
                out[k0:] = _ema(prod[k0:], c.ema_freq, lag)
            lags.append(out)
        sides = np.array([_one_pole(x, side_p[q], g, self.side[q]) for q in range(2)])
        side_pow = np.array([_ema(np.abs(sides[q]) ** 2, c.ema_freq, self.side_pow[q]) for q in range(2)])
        return dict(zs=zs, p_env=p_env, bands=np.array(bands), y=y, y_int=y_int, lag=np.array(lags),
                    b_pow=_ema(np.abs(y) ** 2, c.ema_freq, self.b_pow), sides=sides, side_pow=side_pow,
                    msu=_ema(x * x, c.ema_power, self.msu), settle=np.maximum(self.settle - np.arange(1, len(x) + 1), 0))

    def keep(self, r, x, k):
        """Keep the state after sample ``k`` of the block ``r`` was made from."""
        self.z, self.p_env = r["zs"][:, k].copy(), r["p_env"][:, k].copy()
        self.band = r["bands"][:, k].copy()
        self.y_int, self.last = r["y_int"][k], np.array([r["y"][k], r["y_int"][k]])
        self.lag, self.b_pow = r["lag"][:, k].copy(), r["b_pow"][k]
        self.side, self.side_pow = r["sides"][:, k].copy(), r["side_pow"][:, k].copy()
        self.msu, self.settle = r["msu"][k], int(r["settle"][k])
        self.age += k + 1
        if not self.seeded and self.acquire_n:
            self.window += list(x[:k + 1])

    def seed(self, nu):
        self.nu = min(max(nu, self.c.f_min), self.c.f_max)
        self.seeded = self.found = True
        self.off_centre, self.age, self.band_settle = 0.0, 0, self._band_settle()
        self.lag = np.zeros(2, complex)

    def reading(self, lag, side_pow):
        """The tilt-balanced, untilted reading (Hz) and the line-to-background ratio."""
        c, nu = self.c, self.nu
        b = 0.5 * math.pi * c.bandwidth_rel * nu
        fc = c.band_rel * nu
        tilt = np.exp(2j * math.pi * nu * c.dt) * 2j * math.pi * c.dt * (side_pow[1] - side_pow[0]) / b / (2 * SIDE_REL * nu) * BAND_M2 * fc ** 3
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(lag[0] != 0, (np.angle(lag[0] - tilt) + np.angle(lag[1])) / (4 * math.pi * c.dt), np.nan)
        return f

    def lbr(self, b_pow, side_pow):
        c, nu = self.c, self.nu
        side = 0.5 * (side_pow[0] + side_pow[1]) / (0.5 * math.pi * c.bandwidth_rel * nu)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(side > 0, (b_pow / (2 * c.band_rel * nu * BAND_NOISE)) / side, np.nan)


def _line_width(p, nu, c):
    y = 1.0 / p
    curv = y[0] - 2 * y[1] + y[2]
    if not curv > 0:
        return np.nan
    v = 0.5 * (y[0] - y[2]) / curv
    d = c.delta_rel * nu
    w2 = 2 * d * d * y[1] / curv - v * v * d * d
    if abs(v) > 1 or w2 <= 0:
        return np.nan
    return max(math.sqrt(w2) - 0.5 * c.bandwidth_rel * nu, 0.0)


def _centre_step(p):
    y = 1.0 / p
    curv = y[0] - 2 * y[1] + y[2]
    if curv > 0 and abs(0.5 * (y[0] - y[2]) / curv) <= 1:
        return 0.5 * (y[0] - y[2]) / curv, True
    return (1.0 if p[2] > p[0] else -1.0), False


def frequency_tracker(u, start, c, nu, acquire_n, ema_width):
    """Envelopes, ν, the line's frequency, lock, spread and line-to-background on the output
    grid, from ν = ``nu``; ``c`` the kernel settings of a FrequencyTracker set up for u's rate.

    The filters run with ``lfilter`` over blocks ending at each step of eq. 20 (or at an
    untrusted sample, or where the acquisition window fills); the outputs inside a block are
    read off its arrays, in Python as the steps, seeds and lock are; a seed from the reading
    band ends the block where it happens (the block after it runs in the new band).
    """
    T = PlainTracker(c, nu, acquire_n, ema_width)
    n = len(u)
    idx = start + np.arange(n)
    out_first = -(-start // c.out_period)
    m_out = -(-(start + n) // c.out_period) - out_first
    env, nu_o, f_o = np.zeros((3, m_out)), np.zeros(m_out), np.full(m_out, np.nan)
    lock_o, spread_o, lbr_o = np.zeros(m_out, np.int32), np.full(m_out, np.nan), np.full(m_out, np.nan)
    k = 0
    while k < n:
        if not np.isfinite(u[k]):
            T.restart()
            end = k + 1
            if idx[k] % c.out_period == 0:
                _output(T, None, idx[k], out_first, env, nu_o, f_o, lock_o, spread_o, lbr_o)
            k = end
            continue
        bad = np.flatnonzero(~np.isfinite(u[k:]))
        end = k + (bad[0] if len(bad) else n - k)
        step_at = k + (-idx[k]) % c.step
        end = min(end, step_at + 1)
        if not T.seeded and acquire_n:
            end = min(end, k + acquire_n - len(T.window))
        x = u[k:end]
        r = T.run(x)
        seeded_inside = False
        for j in range(len(x)):
            last = j == len(x) - 1
            if last:
                T.keep(r, x, j)
                if not T.seeded and acquire_n and len(T.window) == acquire_n:
                    f_peak, prom = spectrum_peak(np.array(T.window), c.dt, c.f_min, c.f_max)
                    T.window = []
                    if prom >= ACQUIRE_PROMINENCE:
                        T.seed(f_peak)
                if idx[k + j] % c.step == 0 and T.settle == 0 and np.all(T.p_env > 0):
                    move, centred = _centre_step(T.p_env)
                    T.off_centre += c.ema_step * ((0.0 if centred else 1.0) - T.off_centre)
                    a = (c.reacquire_gain if T.found else c.search_gain) if T.off_centre > c.search_when else c.gain
                    T.nu = min(max(T.nu + a * c.delta_rel * T.nu * move, c.f_min), c.f_max)
            if idx[k + j] % c.out_period == 0:
                seeded_now = _output(T, None if last else (r, j), idx[k + j], out_first, env, nu_o,
                                     f_o, lock_o, spread_o, lbr_o)
                if seeded_now and not last:   # the rest of the block runs in the new band
                    T.keep(r, x, j)
                    T.seed(T.pending)
                    k, seeded_inside = k + j + 1, True
                    break
                if seeded_now:
                    T.seed(T.pending)
        if not seeded_inside:
            k = end
    return env.astype(np.float32), nu_o, f_o, lock_o, spread_o, lbr_o


def _output(T, at, i, out_first, env, nu_o, f_o, lock_o, spread_o, lbr_o):
    """The outputs of sample ``i`` from the kept state (``at`` None) or from sample j of a block's
    arrays (``at`` = (arrays, j)); True if the reading band seeds ν here (``T.pending``)."""
    c = T.c
    if at is None:
        p_env, lag, b_pow, side_pow, msu, settle, age = T.p_env, T.lag, T.b_pow, T.side_pow, T.msu, T.settle, T.age
    else:
        r, j = at
        p_env, lag, b_pow, side_pow = r["p_env"][:, j], r["lag"][:, j], r["b_pow"][j], r["side_pow"][:, j]
        msu, settle, age = r["msu"][j], int(r["settle"][j]), T.age + j + 1
    m = i // c.out_period - out_first
    e = np.sqrt(p_env)
    env[:, m], nu_o[m] = e, T.nu
    f = float(T.reading(lag, side_pow))
    f_o[m] = f
    settled = settle == 0 and c.f_min < T.nu < c.f_max
    locked = (settled and T.off_centre < c.lock_step and e[1] >= e[0] and e[1] >= e[2]
              and e[1] ** 2 >= c.power_share * 2 * msu)
    if not locked and settled and T.found:
        locked = abs(f / T.nu - 1) < c.delta_rel and (e ** 2).sum() >= c.power_share * 2 * msu
    lbr = float(T.lbr(b_pow, side_pow))
    seeds = (not T.seeded and T.acquire_n and age >= 2 * T.band_settle and lbr >= LBR_LOCK and f == f)
    if seeds:
        T.pending = f
    elif not locked and T.seeded and age >= 2 * T.band_settle:
        locked = abs(f / T.nu - 1) < c.delta_rel and lbr >= LBR_LOCK
    locked = locked and lbr >= LBR_LOCK
    lock_o[m] = int(locked)
    if locked:
        T.found = T.seeded = True
    if settle == 0 and np.all(p_env > 0):
        w = _line_width(p_env, T.nu, c)
        if w == w:
            T.width = w if T.width != T.width else T.width + T.ema_width * (w - T.width)
    if locked:
        gamma = max(T.width, WIDTH_MIN_REL * f) if T.width == T.width else WIDTH_UNKNOWN_REL * f
        spread_o[m] = gamma * (1 + LBR_WEIGHT / (lbr - 1))
    lbr_o[m] = lbr
    return bool(seeds)


def _settings(stage, seen) -> SimpleNamespace:
    cfg = _set_up(stage, seen).cfg[0]
    return SimpleNamespace(**{k: cfg[k].item() for k in cfg.dtype.names})


def tracker_args(stage, seen):
    """The decimated input, its start and the set-up stage's settings, as the stage runs them."""
    st = _set_up(stage, seen)
    chunks = [b[0] for b in batches(stage, seen)]
    x = np.concatenate([c.samples for c in chunks]).astype(np.float64)
    start, d = chunks[0].start, st.decim
    first = -(-start // d) * d
    return (x[first - start::d], first // d, _settings(stage, seen), float(stage.state[0].nu),
            len(st.window), float(st.cfg[0].ema_width))


def tracker(stage, seen):
    args = tracker_args(stage, seen)
    return len(args[0]) * args[2].out_period, best_time(lambda: frequency_tracker(*args), repeat=3, min_time=0.0)
