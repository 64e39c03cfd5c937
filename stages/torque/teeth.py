"""The twist of every tooth: the wheels' tooth-pitch pattern learnt and removed, and the result
on a uniform grid for the smoother and the phase route's tracker.

Each gearbox tooth window w gives a fine ψ_w (``tooth_iq.py``) that holds n·δα + ψ0, the noise
and the wheels' pattern p_{w mod n}: the tooth-pitch errors of both wheels, a function of the
tooth alone (seed 000's "per-tooth phase wobbles once per revolution"). The pattern lives at
harmonics of the rotation frequency, the torsional line is narrow and elsewhere, so a
synchronous average per tooth index converges to it: for the window centred in the last whole
revolution, r = ψ_c − (mean of ψ over the revolution around it) is its pattern plus the
non-synchronous rest; slot c mod n averages r over revolutions (a running mean, then an
exponential one over ``pattern_revolutions``). Kept zero-mean, the pattern leaves the revolution
mean as it is, and ψ_w − p_{w mod n} resolves the twist within the revolution (the
one-revolution average low-passes and delays the oscillation).

The corrected twist of each tooth, at its window's centre, is interpolated linearly onto the
vibration grid with a fixed delay (the teeth arrive a tooth or two late): ``/torque/phase/teeth``;
its rate, band-passed like the vibration component, feeds the phase route's tracker.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..iir import sos_section

PATTERN_MIN_REVOLUTIONS = 4   # the pattern corrects the twist once each slot holds 4 revolutions
GRID_TEETH = 256              # recent teeth kept for the grid's interpolation (the grid's delay
                              # spans 4 teeth at the least speed: up to 60 times that speed)
RATE_SECTIONS = 3             # the rate's band-pass: a 4th-order low-pass and a 2nd-order high-pass

#: the pattern learner's and the grid emitter's state (the field ``teeth`` of PHASE_STATE)
TEETH_STATE = np.dtype((np.record, [
    ("tau", np.float64, (GRID_TEETH,)),     # window centres of the recent teeth, sample index
    ("value", np.float64, (GRID_TEETH,)),   # their twist, rad (NaN: flagged)
    ("count", np.int64),                    # teeth pushed since the stage began
    ("cursor", np.int64),                   # the newest tooth at or before the last grid sample
    ("last", np.float64),                   # the previous grid value (NaN: none)
    ("z", np.float64, (RATE_SECTIONS, 2)),  # the rate band-pass's section states
    ("settle", np.int64),                   # grid samples before the band-passed rate is trusted
    ("fine_sum", np.float64),               # fine ψ summed over the last n windows
    ("pattern_sum", np.float64),            # the pattern's slots summed
    ("ready_slots", np.int64),              # slots holding PATTERN_MIN_REVOLUTIONS revolutions
]))

#: the grid emitter's settings (fields of PHASE_SETTINGS)
TEETH_SETTINGS = [
    ("grid", np.int64),                         # input samples per grid sample
    ("grid_delay", np.int64),                   # input samples the grid lags the input
    ("rate_sos", np.float64, (RATE_SECTIONS, 6)),   # the rate's band-pass at the grid rate
    ("rate_settle", np.int64),                  # grid samples it needs after a reset
    ("pattern_weight", np.float64),             # least weight of a revolution in the pattern
]


@njit(cache=True, nogil=True, inline="always")
def wrap(k, size):
    """``k`` mod ``size`` for −size ≤ k < 2·size: a ring's slot without an integer division."""
    return k + size if k < 0 else (k - size if k >= size else k)


@njit(cache=True, nogil=True, error_model="numpy")
def add_window(ts, rings, w, w_n, w_m, fine, teeth, weight_min):
    """Window ``w``'s fine ψ into the ring, and the pattern slot of the window centred in the
    revolution that ``w`` ends updated.

    Parameters
    ----------
    ts : TEETH_STATE record
        Updates ``fine_sum`` (ψ over the last n windows), ``pattern_sum``, ``ready_slots``.
    rings : TOOTH_RINGS array (of the phase stage)
        ``fine`` of windows w−n … w (window v in slot v mod (n+1)); updates ``pattern`` and
        ``pattern_n`` of the centred window's slot.
    w : int
        The window (0 for the first of an acquisition).
    w_n, w_m : int
        ``w`` mod n and mod n+1.
    fine : float
        Its fine ψ, rad.
    teeth : int
    weight_min : float
        The exponential average's weight once a slot holds 1/weight_min revolutions.
    """
    n, m = teeth, teeth + 1
    rings[w_m].fine = fine
    if w_n == 0:   # a revolution: the running sum afresh (no drift of rounding)
        ts.fine_sum = 0.0
        for v in range(max(0, w - n + 1), w + 1):
            ts.fine_sum += rings[v % m].fine
    else:
        ts.fine_sum += fine - (rings[wrap(w_m + 1, m)].fine if w >= n else 0.0)   # w − n ≡ w + 1
    if w < n:
        return
    if n % 2 == 0:   # centred at w − n/2: the means ending at w and at w − 1, averaged
        ref = (ts.fine_sum - 0.5 * fine + 0.5 * rings[wrap(w_m + 1, m)].fine) / n
        back = n // 2
    else:
        ref = ts.fine_sum / n
        back = (n - 1) // 2
    c_n, c_m = wrap(w_n - back, n), wrap(w_m - back, m)   # the centred window w − back
    slot = rings[c_n]
    slot.pattern_n += 1
    if slot.pattern_n == PATTERN_MIN_REVOLUTIONS:
        ts.ready_slots += 1
    step = max(1.0 / slot.pattern_n, weight_min) * (rings[c_m].fine - ref - slot.pattern)
    slot.pattern += step
    ts.pattern_sum += step


@njit(cache=True, nogil=True, error_model="numpy")
def clear_pattern(ts, rings):
    """A new acquisition: the tooth indices start afresh, and so does the pattern."""
    rings["pattern"][:] = 0.0
    rings["pattern_n"][:] = 0
    ts.fine_sum = ts.pattern_sum = 0.0
    ts.ready_slots = 0


@njit(cache=True, nogil=True, error_model="numpy")
def corrected(ts, rings, w_n, fine, teeth):
    """The ψ of window w (``w_n`` = w mod n) less its tooth's zero-mean pattern, once every slot
    holds PATTERN_MIN_REVOLUTIONS revolutions (NaN before)."""
    if ts.ready_slots < teeth:
        return np.nan
    return fine - (rings[w_n].pattern - ts.pattern_sum / teeth)


@njit(cache=True, nogil=True, error_model="numpy")
def push(ts, tau, value):
    """A tooth's twist ``value`` at window centre ``tau`` into the TEETH_STATE ``ts``."""
    k = ts.count % GRID_TEETH
    ts.tau[k] = tau
    ts.value[k] = value
    ts.count += 1


@njit(cache=True, nogil=True, error_model="numpy")
def _at(ts, g):
    """The twist at sample index ``g`` (not before the last call's), linear between the two
    teeth around it; NaN if none brackets it or either is flagged. Advances ``ts.cursor``."""
    c = max(ts.cursor, ts.count - GRID_TEETH)
    while c + 1 < ts.count and ts.tau[(c + 1) % GRID_TEETH] <= g:
        c += 1
    ts.cursor = c
    if c < 0 or c + 1 >= ts.count or ts.tau[c % GRID_TEETH] > g:
        return np.nan
    a, b = c % GRID_TEETH, (c + 1) % GRID_TEETH
    f = (g - ts.tau[a]) / (ts.tau[b] - ts.tau[a])
    return ts.value[a] + f * (ts.value[b] - ts.value[a])


@njit(cache=True, nogil=True, error_model="numpy")
def emit(ts, cfg, g):
    """The grid sample at input index ``g``: (twist, band-passed twist rate), NaN where unknown.

    Parameters
    ----------
    ts : TEETH_STATE record
        Updated: ``last``, ``z``, ``settle``.
    cfg : PHASE_SETTINGS record
        ``grid``, ``rate_sos``, ``rate_settle``.
    g : int
        The grid sample's input index (a multiple of ``grid``).
    """
    v = _at(ts, g)
    if not (v == v and ts.last == ts.last):
        ts.z[:, :] = 0.0
        ts.settle = cfg.rate_settle
        ts.last = v
        return v, np.nan
    x = (v - ts.last) * (cfg.rate_hz / cfg.grid)
    ts.last = v
    sos = cfg.rate_sos
    for s in range(RATE_SECTIONS):
        x, ts.z[s, 0], ts.z[s, 1] = sos_section(sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4],
                                                sos[s, 5], ts.z[s, 0], ts.z[s, 1], x)
    if ts.settle > 0:
        ts.settle -= 1
        return v, np.nan
    return v, x
