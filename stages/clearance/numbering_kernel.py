"""The numbering kernels: the pulse-to-blade phase learnt from the data, and each passage's blade
and revolution.

With the once-per-revolution pulse, a passage's position after the last rising edge, in pitches,
is ``ph = N·x`` with ``x`` the revolutions since the edge: from the speed at the edge and its
change over the two revolutions before it (exact for a steady acceleration). The pulse sits at
whatever phase to the blades the rig's assembly gave it; the fractional part of ``ph`` is common
to every blade. Its circular mean over the first LEARN_REVOLUTIONS revolutions is the phase
``φ`` ∈ [0, 1): blade 0 is the first blade after the pulse, in arrival order (DESIGN.md), and a
passage is blade ``round(ph − φ)``. ``φ`` then follows the passages (a delay of the pulse moves it
with speed); it is not wrapped again, so the numbering never jumps.

Without the pulse, the first blade seen is blade 0 and each passage advances by
``round(Δt/T_blade)``; ``T_blade`` starts as the median of the first three intervals.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

WARMUP = 4              # passages whose three intervals give the first blade period (their median)
PITCH_TOLERANCE = 0.25  # a passage further than this (pitches) off the blade positions is spurious
RESTART_AFTER = 3       # this many spurious steps in a row mean the period itself was wrong
LEARN_REVOLUTIONS = 2   # the pulse phase is the circular mean over this many revolutions' passages
TRACK_REVOLUTIONS = 1   # then it follows the passages with this time constant, revolutions

#: settings of the numbering kernels (records of type np.record, whose fields read by name in
#: Python as in numba)
NUMBER_SETTINGS = np.dtype((np.record, [
    ("blades", np.int64),      # N, blades on the rotor
    ("use_opr", np.int64),     # 1: number from the once-per-revolution pulse (else from timing)
    ("blade0", np.float64),    # the rig's opr_blade0_pitches (NaN: none; blade 0 is learnt)
    ("rotation", np.int64),    # the blade numbered 0 is this many after the first after the pulse
]))

#: state of the numbering kernels
NUMBER_STATE = np.dtype((np.record, [
    ("seen", np.int64),                     # passages seen, up to WARMUP
    ("first", np.float64, (WARMUP,)),       # positions of the first WARMUP passages
    ("last_pos", np.float64),               # position of the last passage kept
    ("period", np.float64),                 # T_blade, samples (0: not measured yet)
    ("blade", np.int64),                    # blade and revolution of the last numbered passage
    ("revolution", np.int64),               # (-1: none yet)
    ("off_pitch", np.int64),                # spurious steps lately, in halves: +2 each, -1 per good step
    ("phase", np.float64),                  # φ, pitches (NaN: not learnt yet)
    ("shift", np.int64),                    # blades between the first after the pulse and blade0's
    ("learn_cos", np.float64),              # the circular sums of frac(ph) while learning φ
    ("learn_sin", np.float64),
    ("learnt", np.int64),                   # passages in them
    ("first_edge", np.float64),             # the first pulse edge and the first revolution period
    ("first_period", np.float64),           # known (for passages before them), samples (NaN: none)
    ("doubled", np.int64),                  # detections dropped since the last passage kept:
    ("spurious", np.int64),                 # a repeat of a blade, or off the blade positions
]))


@njit(cache=True, nogil=True)
def revolutions_since(tau, t1, t0):
    """Revolutions in ``tau`` samples after a pulse edge, the revolution ending at it lasting
    ``t1`` samples and the one before ``t0`` (NaN: unknown, steady speed): the speed
    ``f(t) = f1 + ḟ·t`` whose mean over each revolution is ``1/t`` (exact for a steady
    acceleration)."""
    if t0 != t0:
        return tau / t1
    fdot = (1.0 / t1 - 1.0 / t0) / (0.5 * (t0 + t1))
    return tau * (1.0 / t1 + 0.5 * fdot * t1) + 0.5 * fdot * tau * tau


@njit(cache=True, nogil=True)
def learn_kernel(pos, ref, period, period0, settings, state):
    """Accumulate the pulse phase over passages (in order) whose edge and revolution period
    are known; set ``phase`` once LEARN_REVOLUTIONS revolutions' worth are in.

    Parameters
    ----------
    pos : ndarray of float64
        Passage positions, samples of the global grid, increasing.
    ref, period, period0 : ndarray of float64
        The last pulse edge before each passage and the periods of the two revolutions
        ending at it (NaN: unknown).
    settings : ndarray of one NUMBER_SETTINGS record
    state : ndarray of one NUMBER_STATE record
        Updated: the learning sums, ``first_edge``, ``first_period``, ``phase`` and ``shift``.

    Returns
    -------
    int
        The number of passages of ``pos`` read before the phase was learnt, or -1.
    """
    prm, st = settings[0], state[0]
    n_blades = prm.blades
    for e in range(len(pos)):
        if ref[e] == ref[e] and st.first_edge != st.first_edge:
            st.first_edge = ref[e]
        if period[e] == period[e] and st.first_period != st.first_period:
            st.first_period = period[e]
        if ref[e] != ref[e] or period[e] != period[e]:
            continue
        ph = revolutions_since(pos[e] - ref[e], period[e], period0[e]) * n_blades
        st.learn_cos += math.cos(2.0 * math.pi * ph)
        st.learn_sin += math.sin(2.0 * math.pi * ph)
        st.learnt += 1
        if st.learnt >= LEARN_REVOLUTIONS * n_blades:
            phi = math.atan2(st.learn_sin, st.learn_cos) / (2.0 * math.pi)
            st.phase = phi - math.floor(phi)
            if prm.blade0 == prm.blade0:  # the rig's blade 0: the blade nearest its position
                st.shift = int(math.floor(st.phase - prm.blade0 + 0.5))
            return e + 1
    return -1


@njit(cache=True, nogil=True)
def number_kernel(pos, ref, period, period0, count, settings, state):
    """Blade number and revolution of each passage, whether to keep it, and the detections
    dropped before it.

    With the pulse (``phase`` learnt): blade = round(ph − φ) rotated by ``rotation``; passages
    before the first edge are placed from it (revolution −1). Without: steps of round(Δt/T_blade)
    from the first blade seen; the first WARMUP passages, given in one call, are numbered once
    their intervals give T_blade. A detection that repeats the previous blade (doubled) or falls
    more than PITCH_TOLERANCE off the blade positions (spurious) is dropped and counted.

    Parameters
    ----------
    pos, ref, period, period0 : ndarray of float64
        As :func:`learn_kernel`.
    count : ndarray of float64
        The revolution count of each passage's edge, from 1 (NaN: no edge yet).
    settings : ndarray of one NUMBER_SETTINGS record
    state : ndarray of one NUMBER_STATE record
        Updated: every field but the learning sums.

    Returns
    -------
    blade : ndarray of int32
        Blade number (−1: unnumbered).
    revolution : ndarray of int64
        Revolution (−1: unnumbered, or before the first pulse).
    keep : ndarray of bool
        False for a dropped detection.
    doubled, spurious : ndarray of int64
        The detections dropped since the previous numbered passage, at each numbered passage.
    """
    prm, st = settings[0], state[0]
    blades = prm.blades
    n = len(pos)
    blade = np.full(n, -1, dtype=np.int32)
    rev = np.full(n, -1, dtype=np.int64)
    keep = np.ones(n, dtype=np.bool_)
    doubled = np.zeros(n, dtype=np.int64)
    spurious = np.zeros(n, dtype=np.int64)
    gain = 1.0 / (blades * TRACK_REVOLUTIONS)
    for e in range(n):
        p = pos[e]
        seen = st.seen
        k = 0
        if seen < WARMUP:
            st.first[seen] = p
            st.seen = seen + 1
            if seen + 1 == WARMUP:
                first = st.first
                d1, d2, d3 = first[1] - first[0], first[2] - first[1], first[3] - first[2]
                st.period = max(min(d1, d2), min(max(d1, d2), d3))  # the median
                st.last_pos = p
                if not prm.use_opr:  # number the warm-up passages from the first
                    b = 0
                    for j in range(WARMUP):
                        if j:
                            b += int(math.floor((first[j] - first[j - 1]) / st.period + 0.5))
                        if e - WARMUP + 1 + j >= 0:
                            blade[e - WARMUP + 1 + j] = b % blades
                            rev[e - WARMUP + 1 + j] = b // blades
                    st.blade, st.revolution = b % blades, b // blades
                    continue
            elif not prm.use_opr:
                continue
        else:
            dt = p - st.last_pos
            ratio = dt / st.period
            k = int(math.floor(ratio + 0.5))
            if abs(ratio - k) > PITCH_TOLERANCE:
                # far from a whole number of pitches: a spurious detection (dropped), unless such
                # steps keep coming: then the period itself was wrong (it started on a missed or
                # doubled passage)
                st.off_pitch += 2
                if st.off_pitch < 2 * RESTART_AFTER:
                    keep[e] = False
                    st.spurious += 1
                    continue
                st.period, st.off_pitch, k = dt, 0, 1
            else:
                st.off_pitch = max(0, st.off_pitch - 1)
            if k == 0:
                keep[e] = False
                st.doubled += 1
                continue
            if k == 1:
                st.period += (dt - st.period) / blades
            st.last_pos = p
        if prm.use_opr:
            if not _pulse_number(e, p, (ref[e], period[e], period0[e], count[e]), prm, st, gain,
                                 (blade, rev, keep)):
                continue
        else:
            b = st.blade + k
            st.revolution += b // blades
            st.blade = b % blades
            blade[e], rev[e] = st.blade, st.revolution
        doubled[e], spurious[e] = st.doubled, st.spurious
        st.doubled, st.spurious = 0, 0
    return blade, rev, keep, doubled, spurious


@njit(cache=True, nogil=True)
def _pulse_number(e, p, edge, prm, st, gain, out):
    """Number passage ``e`` at ``p`` from the pulse (``st.phase`` learnt): ``edge`` its last
    edge (ref, period, period0, count), ``out`` the (blade, rev, keep) arrays it writes; returns
    False when it is dropped (spurious or doubled; counted) or cannot be numbered (no edge known)."""
    ref, period, period0, count = edge
    blade, rev, keep = out
    blades = prm.blades
    if ref != ref:  # before the first edge: placed from it, in the revolution before it
        ref, count, period, period0 = st.first_edge, 1.0, st.first_period, np.nan
    if period != period:
        period = st.first_period if st.first_period == st.first_period else st.period * blades
    if ref != ref or period != period or not period > 0:
        return False
    ph = revolutions_since(p - ref, period, period0) * blades - st.phase
    kk = int(math.floor(ph + 0.5))
    if abs(ph - kk) > PITCH_TOLERANCE:  # between two blade positions: a spurious detection
        keep[e] = False
        st.spurious += 1
        return False
    kk += st.shift
    r = int(count) - 1 + kk // blades
    b = (kk - prm.rotation) % blades
    if r == st.revolution and b == st.blade:
        keep[e] = False
        st.doubled += 1
        return False
    st.phase += gain * (ph - (kk - st.shift))
    blade[e], rev[e] = b, r
    st.blade, st.revolution = b, r
    return True
