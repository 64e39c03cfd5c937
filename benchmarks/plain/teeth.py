"""Plain numpy/scipy reference of the phase stage's per-tooth twist: each gearbox tooth's phase
difference from every sample (the closed-form demodulation, all windows at once), the tooth-pitch
pattern learnt per tooth index (cumulative means, then exponential ones), and the twist on the
vibration grid with its band-passed rate."""

from __future__ import annotations

import numpy as np
from scipy import signal

from stages.torque.teeth import PATTERN_MIN_REVOLUTIONS


def window_phases(x1, x2, t_a, t_b, t_c):
    """arg(z_turbine·z_gearbox*) of each two-tooth Hann window centred on the crossing t_b
    (``tooth_iq``, every window at once): sin²(πu/2) on the samples t_a < k ≤ t_b, cos²(πu/2)
    on t_b < k ≤ t_c, each against e^{−j2πu} of its own segment."""
    z1 = z2 = 0.0
    for lo, hi, rising in ((t_a, t_b, True), (t_b, t_c, False)):
        i0 = np.floor(lo).astype(np.int64) + 1
        n = np.floor(hi).astype(np.int64) - i0 + 1
        starts = np.cumsum(n) - n
        win = np.repeat(np.arange(len(lo)), n)
        k = i0[win] + np.arange(n.sum()) - starts[win]
        u = (k - lo[win]) / (hi - lo)[win]
        e = (np.sin if rising else np.cos)(0.5 * np.pi * u) ** 2 * np.exp(-2j * np.pi * u)
        z1 = z1 + np.add.reduceat(x1[k] * e, starts)
        z2 = z2 + np.add.reduceat(x2[k] * e, starts)
    return np.angle(z2 * np.conj(z1))


def pattern_corrected(fine, n, weight_min):
    """Each window's ψ less its tooth's zero-mean pattern as learnt by then (NaN until every
    slot holds PATTERN_MIN_REVOLUTIONS revolutions), over one acquisition's windows."""
    W = len(fine)
    out = np.full(W, np.nan)
    if W <= n:
        return out
    cs = np.concatenate(([0.0], np.cumsum(fine)))
    w = np.arange(n, W)
    total = cs[w + 1] - cs[w + 1 - n]
    if n % 2 == 0:
        ref, c = (total - 0.5 * fine[w] + 0.5 * fine[w - n]) / n, w - n // 2
    else:
        ref, c = total / n, w - (n - 1) // 2
    r = fine[c] - ref
    slots = np.zeros((n, W))   # each slot's value as of each window
    counts = np.zeros((n, W), dtype=np.int64)
    for q in range(n):
        mine = np.flatnonzero(c % n == q)
        if not len(mine):
            continue
        rq, kq = r[mine], np.arange(1, len(mine) + 1)
        cut = min(len(rq), int(round(1.0 / weight_min)))
        p = np.empty(len(rq))
        p[:cut] = np.cumsum(rq[:cut]) / kq[:cut]           # weights 1/k: a running mean ...
        if len(rq) > cut:                                  # ... then an exponential one
            zi = [(1 - weight_min) * p[cut - 1]]
            p[cut:], _ = signal.lfilter([weight_min], [1.0, weight_min - 1.0], rq[cut:], zi=zi)
        at = np.searchsorted(w[mine], np.arange(W), side="right") - 1
        slots[q] = np.where(at >= 0, p[np.maximum(at, 0)], 0.0)
        counts[q] = at + 1
    ready = counts.min(0) >= PATTERN_MIN_REVOLUTIONS
    own = slots[np.arange(W) % n, np.arange(W)]
    out[ready] = (fine - (own - slots.sum(0) / n))[ready]
    return out


def tooth_grid(tau, value, g, rate_hz, sos, settle):
    """The twist at grid points ``g`` (sample indices), straight between the teeth around each
    (NaN without two), and its rate band-passed by ``sos``, restarted after each unknown one and
    NaN for ``settle`` samples after."""
    v = np.interp(g, tau, value)
    v[(g < tau[0]) | (g > tau[-1])] = np.nan
    rate = np.full(len(g), np.nan)
    ok = np.isfinite(v)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a > 1:
            y = signal.sosfilt(sos, np.diff(v[a:b]) * rate_hz)
            y[:settle] = np.nan
            rate[a + 1:b] = y
    return v, rate


def segments(new):
    """Start and stop of each run between the True entries of ``new`` (acquisitions)."""
    first = np.flatnonzero(new)
    return list(zip(first, np.r_[first[1:], len(new)]))


__all__ = ["pattern_corrected", "segments", "tooth_grid", "window_phases"]
