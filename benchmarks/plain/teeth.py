"""Plain numpy/scipy reference of the phase stage's per-tooth twist: each gearbox tooth's phase
difference from every sample (the closed-form demodulation, all windows at once), the tooth-pitch
pattern learnt per tooth index (cumulative means, then exponential ones), and the twist on the
vibration grid with its band-passed rate."""

from __future__ import annotations

import numpy as np
from scipy import signal

from stages.torque.teeth import PATTERN_MIN_REVOLUTIONS


def window_phases(x1, x2, t_a, t_b):
    """arg(z_turbine·z_gearbox*) over each window [t_a, t_b] of the carriers' straight lines
    (``tooth_iq.tooth_phase``, every window at once)."""
    i0, i1 = np.floor(t_a).astype(np.int64), np.ceil(t_b).astype(np.int64)
    pieces = i1 - i0
    win = np.repeat(np.arange(len(t_a)), pieces)
    k = i0[win] + np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    w = 2 * np.pi / (t_b - t_a)
    u0 = np.maximum(k, t_a[win]) - t_a[win]
    u1 = np.minimum(k + 1, t_b[win]) - t_a[win]
    last = np.r_[np.diff(win) != 0, True]
    e1 = np.where(last, 1.0 + 0j, np.exp(-1j * w[win] * u1))   # one whole period: back to 1
    d = e1 - np.exp(-1j * w[win] * u0)
    starts = np.cumsum(pieces) - pieces
    z = []
    for x in (x1, x2):
        s = np.add.reduceat((x[k + 1] - x[k]) * d, starts)
        xa = x[i0] + (t_a - i0) * (x[i0 + 1] - x[i0])
        xb = x[i1 - 1] + (t_b - (i1 - 1)) * (x[i1] - x[i1 - 1])
        z.append(1j * (xb - xa) / w + s / w ** 2)
    return np.angle(z[1] * np.conj(z[0]))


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
