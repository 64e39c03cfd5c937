"""The phase stage's steps at each crossing: a gearbox tooth waits for its turbine bracket, a
bracketed tooth gives ψ_j (the revolution ring, its mean, the speed, the acquisition), and the
two-tooth window it ends (centred on the tooth before) gives the fine ψ from every sample and
the tooth-resolved twist (``phase.py`` holds the records, the kernel and the stage).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import flags as F
from .teeth import add_window, clear_pattern, corrected, push, wrap
from .tooth_iq import segment_sums, window_phase
from .tooth_tables import align

PENDING = 8            # gearbox crossings waiting for the turbine crossing after them; more:
                       # the turbine sensor is silent
SLIP_RAD = math.pi     # ψ jumping by more than half a tooth between teeth: a tooth was lost
RANGE_RAD = math.pi    # |ψ − ψ0| beyond half a tooth pitch is ambiguous (TWIST_RANGE)


@njit(cache=True, nogil=True, error_model="numpy")
def reset_acquisition(st, bits):
    """Start a new acquisition: counts and rings empty, tables unaligned, ``bits`` held.

    Parameters
    ----------
    st : PHASE_STATE record
        Updated: ``count_*``, ``pending_n``, ``ring_n``, the ``*_slot``s, ``acquired``,
        ``align_*`` and ``held_flags`` (ORed with ``bits``).
    bits : int
        Flags of ``flags.py`` to hold until the next acquisition (0: none).
    """
    st.count_gearbox = 0
    st.count_turbine = 0
    st.pending_n = 0
    st.ring_n = 0
    st.psi_slot = st.time_slot = st.turbine_slot = 0
    st.acquired = 0
    st.align_gearbox = -1
    st.align_turbine = -1
    st.held_flags |= bits


@njit(cache=True, nogil=True, error_model="numpy")
def restart(st, start):
    """Before the first chunk and after a gap: crossings on both sides do not pair up.

    Parameters
    ----------
    st : PHASE_STATE record
        Updated: a new acquisition (``reset_acquisition``), both detectors' ``seen`` (0) and
        ``last_t`` (``start``), and the grid's start (``grid_from``).
    start : int
        Global index of the chunk's first sample.
    """
    reset_acquisition(st, 0)
    st.gearbox.seen = 0
    st.turbine.seen = 0
    push(st.teeth, float(start), np.nan)  # no tooth bridges a gap
    st.grid_from = start
    st.gearbox.last_t = start
    st.turbine.last_t = start


@njit(cache=True, nogil=True, error_model="numpy")
def _tooth(st, cfg, rings, tables, psi_raw, t1, frac):
    """One ψ_j: slip check, revolution ring, average and speed once a revolution is in.

    Parameters
    ----------
    st : PHASE_STATE record
        Updates ``last_psi``, ``ring_n``, ``psi_slot``, ``psi_sum``, ``time_slot``; once a revolution is in
        ``acquired``, ``wraps``, ``held_flags`` (at the acquisition), ``psi_rev``, ``speed``; with
        tables ``align_*`` and ``psi_tooth``; ``prev_*``/``last_*`` of the window it ends. A slip
        starts a new acquisition instead.
    cfg : PHASE_SETTINGS record
    rings : TOOTH_RINGS array
        Writes this tooth's ``psi`` and ``t_gearbox``.
    tables : TOOTH_ERRORS array, len n or 0 (none)
        With tables, the tooth's own ψ is corrected too: each crossing's count moves by −e/2π of
        its tooth, the turbine sensor's interpolated at ``frac`` between its bracketing crossings.
    psi_raw : float
        ψ_j before the wraps, rad.
    t1 : float
        The gearbox crossing's time, sample index.
    frac : float
        Its position between the bracketing turbine crossings, 0 … 1.
    """
    teeth = cfg.teeth
    n_ring = st.ring_n
    if n_ring > 0 and abs(psi_raw - st.last_psi) > SLIP_RAD:
        reset_acquisition(st, 0)  # a tooth was lost on one sensor: re-acquire
        return
    if n_ring == 0:
        clear_pattern(st.teeth, rings)
        st.psi_sum = 0.0
    st.prev_psi, st.prev_t1 = st.last_psi, st.last_t1
    st.last_psi, st.last_t1 = psi_raw, t1
    slot = st.psi_slot
    st.psi_sum += psi_raw - (rings[slot].psi if n_ring >= teeth else 0.0)   # tooth j − n leaves
    rings[slot].psi = psi_raw
    rings[st.time_slot].t_gearbox = t1
    n_ring += 1
    st.ring_n = n_ring
    st.psi_slot, st.time_slot = wrap(slot + 1, teeth), wrap(st.time_slot + 1, teeth + 1)
    if n_ring >= teeth + 1:
        if slot == teeth - 1:   # once a revolution the running sum afresh (no drift of rounding)
            st.psi_sum = 0.0
            for q in range(teeth):
                st.psi_sum += rings[q].psi
        mean = st.psi_sum / teeth
        if st.acquired == 0:
            st.wraps = int(np.round((cfg.psi0 - mean) / (2.0 * math.pi)))
            st.acquired = 1
            st.held_flags = 0
        st.psi_rev = mean + 2.0 * math.pi * st.wraps
        t_old = rings[st.time_slot].t_gearbox  # the slot about to be overwritten: j − n
        st.speed = 2.0 * math.pi * cfg.rate_hz / (t1 - t_old)
        n2 = st.count_turbine  # the bracket is turbine crossings n2−2, n2−1
        if len(tables) and n2 >= teeth + 1:
            if st.align_gearbox < 0:
                st.align_gearbox = align(rings["t_gearbox"], n_ring - 1, tables["gearbox"])
                st.align_turbine = align(rings["t_turbine"], n2 - 1, tables["turbine"])
            m1, m2 = st.align_gearbox, st.align_turbine
            e1 = tables[(n_ring - 1 + m1) % teeth].gearbox
            e2 = ((1.0 - frac) * tables[(n2 - 2 + m2) % teeth].turbine
                  + frac * tables[(n2 - 1 + m2) % teeth].turbine)
            st.psi_tooth = psi_raw - e2 + e1 + 2.0 * math.pi * st.wraps


@njit(cache=True, nogil=True, error_model="numpy")
def _twist_ok(st, cfg):
    """Whether the twist is trustworthy now (none of the twist's bits of ``flags.py``)."""
    return (st.held_flags == 0 and st.acquired != 0 and st.speed >= cfg.speed_min
            and abs(st.psi_rev - cfg.psi0) <= RANGE_RAD)


@njit(cache=True, nogil=True, error_model="numpy")
def _window(st, cfg, rings, samples, newest):
    """The segment the last tooth ends completes the two-tooth window centred on the tooth
    before: its fine ψ from every sample (``tooth_iq.py``, made continuous with that tooth's
    crossings' ψ), the pattern learnt over the revolutions (``teeth.py``), and its twist with
    the pattern removed pushed to the grid (NaN while flagged or until the pattern is learnt;
    the last tooth's twist ``twist_teeth`` is the revolution mean's until then).

    Parameters
    ----------
    st : PHASE_STATE record
        Reads ``prev_*``, ``last_*``, ``ring_n``, the slots, ``wraps``; updates ``rise_*``,
        ``twist_teeth``, ``teeth``.
    cfg : PHASE_SETTINGS record
    rings : TOOTH_RINGS array
        Updates ``fine``, ``pattern``, ``pattern_n``.
    samples : ndarray of float64, shape (R, 2)
        The carriers' recent samples.
    newest : int
        Global index of the newest sample.
    """
    if st.ring_n < 2:   # no segment yet in this acquisition
        return
    rise_g, fall_g, rise_t, fall_t = segment_sums(samples, st.prev_t1, st.last_t1, newest)
    d = window_phase(st.rise_gearbox + fall_g, st.rise_turbine + fall_t)
    st.rise_gearbox, st.rise_turbine = rise_g, rise_t
    teeth, w = cfg.teeth, st.ring_n - 3
    if w < 0:
        return
    coarse = st.prev_psi   # the crossings' ψ of the window's centre
    fine = coarse if d != d else d + 2.0 * math.pi * np.round((coarse - d) / (2.0 * math.pi))
    w_n, w_m = wrap(st.psi_slot - 3, teeth), wrap(st.time_slot - 3, teeth + 1)  # w mod n, mod n+1
    add_window(st.teeth, rings, w, w_n, w_m, fine, teeth, cfg.pattern_weight)
    value = np.nan  # the grid's twist: none until the pattern is learnt
    st.twist_teeth = np.nan
    if _twist_ok(st, cfg):
        psi = corrected(st.teeth, rings, w_n, fine, teeth)
        value = (psi + 2.0 * math.pi * st.wraps - cfg.psi0) / teeth
        st.twist_teeth = value if value == value else (st.psi_rev - cfg.psi0) / teeth  # the revolution's until then
    push(st.teeth, st.prev_t1, value)


@njit(cache=True, nogil=True, error_model="numpy")
def gearbox_crossing(st, t):
    """A gearbox tooth at time ``t`` (sample index) waits for the turbine crossing after it.

    Updates ``count_gearbox`` and ``pending_*`` of the PHASE_STATE record ``st``; when PENDING
    teeth already wait (the turbine sensor is silent) a new acquisition flagged NO_CARRIER.
    """
    st.count_gearbox += 1
    p = st.pending_n
    if p < PENDING:
        st.pending_t[p] = t
        st.pending_j[p] = st.count_gearbox
        st.pending_n = p + 1
    else:
        reset_acquisition(st, F.NO_CARRIER)  # turbine sensor silent


@njit(cache=True, nogil=True, error_model="numpy")
def turbine_crossing(st, cfg, rings, tables, samples, t, newest):
    """A turbine tooth at time ``t`` (sample index): each pending gearbox tooth it brackets with
    the turbine tooth before gives a ψ_j (``_tooth``) and ends a tooth window (``_window``);
    later ones keep waiting, earlier ones (no bracket) are dropped.

    Updates ``t_turbine_*``, ``count_turbine``, ``turbine_slot`` and ``pending_*`` of the
    PHASE_STATE record ``st`` and the ring ``rings.t_turbine``, and what ``_tooth`` and
    ``_window`` update (``cfg``, ``tables``, ``samples``, ``newest`` as there).
    """
    st.t_turbine_prev = st.t_turbine_last
    st.t_turbine_last = t
    rings[st.turbine_slot].t_turbine = t
    st.count_turbine += 1
    st.turbine_slot = wrap(st.turbine_slot + 1, cfg.teeth + 1)
    if st.count_turbine >= 2:
        pend_t, pend_j = st.pending_t, st.pending_j
        keep = 0
        for q in range(st.pending_n):
            t1 = pend_t[q]
            if t1 >= st.t_turbine_last:
                pend_t[keep] = t1
                pend_j[keep] = pend_j[q]
                keep += 1
            elif t1 >= st.t_turbine_prev:
                frac = (t1 - st.t_turbine_prev) / (st.t_turbine_last - st.t_turbine_prev)
                psi_raw = 2.0 * math.pi * (st.count_turbine - 1.0 + frac - pend_j[q])
                n_before = st.ring_n
                _tooth(st, cfg, rings, tables, psi_raw, t1, frac)
                if st.ring_n == n_before + 1:  # taken (not a slip)
                    _window(st, cfg, rings, samples, newest)
        st.pending_n = keep
