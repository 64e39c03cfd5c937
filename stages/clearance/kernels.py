"""numba kernels of the clearance chain: passage detection with extremum fits, blade numbering,
clearance through the inverted circuit transfer and the calibration curves.

Each kernel is a pure function of (input arrays, explicit state arrays, parameters) -> output
arrays; the state arrays are updated in place, so a stream cut anywhere gives the same outputs.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

# --- detector state: float slots -------------------------------------------------------------
TOP, BOTTOM, EXT_VAL, PB_VAL, PB_POS, PB_GAP, LAST_GAP, PERIOD, LAST_POS = 0, 1, 2, 3, 4, 5, 6, 7, 8
E1, E2, E3, C1, C2, C3, OPR_PREV, PB_OPR_REF, PB_OPR_T, PB_OPR_N, PB_FLAGS, DEPTH = range(9, 21)
N_FSTATE = 21
# --- detector state: int slots ---------------------------------------------------------------
MODE, EXT_IDX, REGION, PENDING, NEXT, GAP_FULL, OPR_HIGH, STARTED, REJECTS = range(9)
N_ISTATE = 9
ACQUIRE, IN_GAP, IN_BLADE = 0, 1, 2
# --- blade event columns ---------------------------------------------------------------------
B_INDEX, B_FRAC, B_CODE, B_GAP_BEFORE, B_GAP_AFTER, B_FLAGS, B_OPR_REF, B_OPR_T, B_OPR_N = range(9)
N_BCOLS = 9
# --- flag bits (blade events and passages) ---------------------------------------------------
FLAG_BLADE_FIT = 1       # blade extremum: parabola failed, raw sample extreme used
FLAG_GAP_FIT = 2         # a gap extremum: parabola failed, raw sample extreme used
FLAG_NO_GAP_BEFORE = 4   # no gap extremum before the blade (start, or after a gap in the input)
FLAG_NO_GAP_AFTER = 8    # no gap extremum after the blade (a gap in the input followed)
FLAG_UNNUMBERED = 16     # blade number unknown (before the first once-per-revolution pulse)
FLAG_OUT_OF_RANGE = 32   # ΔC outside the calibration curves: clearance NaN
FLAG_NO_CALIBRATION = 64  # the rig has no calibration table: clearance NaN
# --- the dip shape (1 + u)^-p, u = v², tabulated for the fit ----------------------------------
SHAPE_U_MAX = 16.0
SHAPE_STEPS = 4096


def shape_table(p: float) -> np.ndarray:
    """(1 + u)^-p on SHAPE_STEPS + 1 points of u in [0, SHAPE_U_MAX] (linear interpolation of it
    is exact to 2e-6 relative); empty when p is 0 (no shape fit)."""
    if p <= 0:
        return np.empty(0)
    return (1.0 + np.linspace(0.0, SHAPE_U_MAX, SHAPE_STEPS + 1)) ** -p


def new_detector_state():
    f = np.zeros(N_FSTATE)
    f[[TOP, BOTTOM, PB_GAP, LAST_GAP, LAST_POS, E1, E2, E3, C1, C2, C3]] = np.nan
    i = np.zeros(N_ISTATE, dtype=np.int64)
    return f, i


@njit(cache=True)
def fit_parabola(ring, mask, lo, hi, c):
    """Least-squares parabola through ring[lo..hi] (absolute indices, centred on c).

    Returns (ok, vertex offset from c, vertex value); not ok when fewer than 3 samples, a flat or
    wrongly curved fit is left to the caller to judge by the sign of the returned curvature.
    """
    s0 = s1 = s2 = s3 = s4 = 0.0
    y0 = y1 = y2 = 0.0
    for j in range(lo, hi + 1):
        t = float(j - c)
        v = ring[j & mask]
        t2 = t * t
        s0 += 1.0
        s1 += t
        s2 += t2
        s3 += t2 * t
        s4 += t2 * t2
        y0 += v
        y1 += v * t
        y2 += v * t2
    # normal equations [s4 s3 s2; s3 s2 s1; s2 s1 s0] [A B C] = [y2 y1 y0]
    det = s4 * (s2 * s0 - s1 * s1) - s3 * (s3 * s0 - s1 * s2) + s2 * (s3 * s1 - s2 * s2)
    if s0 < 3 or det == 0.0:
        return 0.0, 0.0, 0.0
    a = (y2 * (s2 * s0 - s1 * s1) - s3 * (y1 * s0 - s1 * y0) + s2 * (y1 * s1 - s2 * y0)) / det
    b = (s4 * (y1 * s0 - s1 * y0) - y2 * (s3 * s0 - s1 * s2) + s2 * (s3 * y0 - y1 * s2)) / det
    cc = (s4 * (s2 * y0 - y1 * s1) - s3 * (s3 * y0 - y1 * s2) + y2 * (s3 * s1 - s2 * s2)) / det
    if a == 0.0:
        return 0.0, 0.0, 0.0
    tv = -b / (2.0 * a)
    return a, tv, cc - b * b / (4.0 * a)


@njit(cache=True)
def solve_in_place(m, r):
    """Solve m·x = r by Gaussian elimination with partial pivoting; x replaces r (small systems)."""
    n = len(r)
    for col in range(n):
        piv = col
        for row in range(col + 1, n):
            if abs(m[row, col]) > abs(m[piv, col]):
                piv = row
        if m[piv, col] == 0.0:
            return False
        if piv != col:
            for k in range(n):
                m[col, k], m[piv, k] = m[piv, k], m[col, k]
            r[col], r[piv] = r[piv], r[col]
        for row in range(col + 1, n):
            f = m[row, col] / m[col, col]
            for k in range(col, n):
                m[row, k] -= f * m[col, k]
            r[row] -= f * r[col]
    for row in range(n - 1, -1, -1):
        acc = r[row]
        for k in range(row + 1, n):
            acc -= m[row, k] * r[k]
        r[row] = acc / m[row, row]
    return True


@njit(cache=True)
def fit_dip(ring, mask, lo, hi, t0, vertex, curvature, base, p, tab, iters, m, r):
    """Least-squares fit of the sensor's dip shape ``B - A·(1 + ((t - t0)/W)²)^(-p)`` over
    ring[lo..hi] (Gauss-Newton from a parabola's vertex and curvature and the gap level
    ``base``); returns (ok, t0, B - A), the bottom of the dip.

    Where a dip spans only a few samples a parabola is a poor model of its bottom (biased by a
    fixed fraction of the depth); the shape model is not, given the exponent ``p`` of the probe.
    ``tab``: :func:`shape_table` of ``p``; ``m`` (4, 4) and ``r`` (4) are work arrays.
    """
    inv_step = SHAPE_STEPS / SHAPE_U_MAX
    b = base
    a = base - vertex
    if a <= 0.0 or curvature <= 0.0 or hi - lo < 4:
        return False, t0, vertex
    w = math.sqrt(a * p / curvature)
    for _ in range(iters):
        s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = 0.0
        r0 = r1 = r2 = r3 = 0.0
        for j in range(lo, hi + 1):
            v = (j - t0) / w
            u = v * v
            q = 1.0 + u
            if u < SHAPE_U_MAX:
                x = u * inv_step
                k = int(x)
                sh = tab[k] + (x - k) * (tab[k + 1] - tab[k])
            else:
                sh = math.exp(-p * math.log(q))
            g = a * 2.0 * p * v * sh / q / w
            e = ring[j & mask] - (b - a * sh)
            j1, j2, j3 = -sh, -g, -g * v
            s00 += 1.0
            s01 += j1
            s02 += j2
            s03 += j3
            s11 += j1 * j1
            s12 += j1 * j2
            s13 += j1 * j3
            s22 += j2 * j2
            s23 += j2 * j3
            s33 += j3 * j3
            r0 += e
            r1 += j1 * e
            r2 += j2 * e
            r3 += j3 * e
        m[0, 0], m[0, 1], m[0, 2], m[0, 3] = s00, s01, s02, s03
        m[1, 0], m[1, 1], m[1, 2], m[1, 3] = s01, s11, s12, s13
        m[2, 0], m[2, 1], m[2, 2], m[2, 3] = s02, s12, s22, s23
        m[3, 0], m[3, 1], m[3, 2], m[3, 3] = s03, s13, s23, s33
        r[0], r[1], r[2], r[3] = r0, r1, r2, r3
        if not solve_in_place(m, r):
            return False, t0, vertex
        b += r[0]
        a += r[1]
        t0 += r[2]
        w += r[3]
        if not (a > 0.0 and w > 0.0 and t0 >= lo - 1.0 and t0 <= hi + 1.0):
            return False, t0, vertex
        if abs(r[0] - r[1]) < 0.05 and abs(r[2]) < 0.01:  # the bottom moved < 0.05 code
            break
    return True, t0, b - a


@njit(cache=True)
def fit_value_at(ring, mask, lo, hi, t):
    """Value at ``t`` of the least-squares parabola through ring[lo..hi] (NaN if < 3 samples)."""
    a, tv, val = fit_parabola(ring, mask, lo, hi, t)
    if a == 0.0:
        return np.nan
    return val + a * tv * tv


@njit(cache=True)
def _extremum(ring, mask, lo, hi, c, cval, sign):
    """Fitted extremum (sign +1: minimum, -1: maximum) over [lo, hi]; falls back to the sample.

    Returns (ok, position, value, curvature)."""
    a, tv, val = fit_parabola(ring, mask, lo, hi, c)
    if a * sign > 0.0 and c + tv >= lo - 0.5 and c + tv <= hi + 0.5:
        return True, c + tv, val, a
    return False, float(c), cval, a


@njit(cache=True)
def detect_kernel(x, start, opr, has_opr, fs, ist, ring, prm, decim, shape_tab):
    """Blade passages on a code stream: adaptive hysteresis thresholds, fitted extremes.

    The thresholds are relative to the current gap, so a drifting baseline does not move them:
    a blade starts when the code falls ``prm[0]·D`` below the running maximum of the gap (``D``:
    the mean dip depth of the last passages, so dips may shrink tenfold), and ends when it has
    recovered ``prm[1]`` of the way from the blade's running minimum back to that gap maximum
    (hysteresis). Acquisition (at the start, after a gap in the input, or when nothing passed
    for four blade periods) arms once the code has spanned ``prm[2]`` codes. At each blade exit
    a parabola is fitted over ``±prm[3]·width`` samples around the lowest sample (the extreme of
    noisy samples is biased, the vertex of the fit is not), refined by the dip-shape fit
    :func:`fit_dip` when the probe's exponent ``prm[7]`` is known (``shape_tab``: its
    :func:`shape_table`); at each gap end a parabola over ``±prm[4]·length`` samples gives the
    code in the middle of the gap (position II). A blade event is emitted with the gap codes on
    both sides once the gap after it ends. ``opr``: once-per-revolution TTL, rising edges at
    ``prm[5]`` V with hysteresis to ``prm[6]`` V; each blade carries the last edge before it, the
    revolution period and count.

    Returns (blade events [n, N_BCOLS], gap events [n, 3] (index, frac, code), decimated
    [n, 3] (index, top, enter level), watermark).
    """
    n = len(x)
    mask = len(ring) - 1
    f_in, f_out, min_span, h_blade, h_gap = prm[0], prm[1], prm[2], prm[3], prm[4]
    opr_hi, opr_lo, shape_p = prm[5], prm[6], prm[7]
    nbmax = n // 2 + 2
    bev = np.empty((nbmax, N_BCOLS))
    gev = np.empty((nbmax, 3))
    first_dec = ((start + decim - 1) // decim) * decim
    ndec = 0 if first_dec >= start + n else (start + n - 1 - first_dec) // decim + 1
    next_dec = first_dec
    opr_prev = fs[OPR_PREV]
    work_m = np.empty((4, 4))
    work_r = np.empty(4)
    dec = np.empty((ndec, 3))
    nb = 0
    ng = 0
    nd = 0
    if n > 0 and ist[STARTED] and start != ist[NEXT]:
        # a gap in the input: the pending blade loses its gap after, detection re-acquires
        nb = _lose_track(bev, nb, fs, ist, float(x[0]))
    if n > 0:
        ist[STARTED] = 1
    for k in range(n):
        i = start + k
        v = float(x[k])
        ring[i & mask] = v
        if i == next_dec:  # the state before sample i, on the global grid
            next_dec += decim
            dec[nd, 0] = i
            md = ist[MODE]
            dec[nd, 1] = fs[EXT_VAL] if md == IN_GAP else fs[TOP]
            if md == IN_GAP:
                dec[nd, 2] = fs[EXT_VAL] - f_in * fs[DEPTH]
            elif md == IN_BLADE:
                dec[nd, 2] = fs[EXT_VAL] + f_out * (fs[TOP] - fs[EXT_VAL])
            else:
                dec[nd, 2] = fs[BOTTOM] + f_in * (fs[TOP] - fs[BOTTOM])
            nd += 1
        if has_opr:
            o = float(opr[k])
            if (o > opr_hi and ist[OPR_HIGH] == 0) or (o < opr_lo and ist[OPR_HIGH] == 1):
                _opr_edge(fs, ist, o, opr_prev, i, opr_hi, opr_lo)
            if o == o:
                opr_prev = o
        if v != v:  # an untrusted sample (NaN from the source's checks): no state update
            continue
        mode = ist[MODE]
        if mode == ACQUIRE:
            if fs[TOP] != fs[TOP]:
                fs[TOP] = v
                fs[BOTTOM] = v
            fs[TOP] = max(fs[TOP], v)
            fs[BOTTOM] = min(fs[BOTTOM], v)
            span = fs[TOP] - fs[BOTTOM]
            if span > min_span and v > fs[BOTTOM] + f_out * span:
                fs[DEPTH] = span
                ist[MODE] = IN_GAP
                ist[REGION] = i
                ist[EXT_IDX] = i
                fs[EXT_VAL] = v
                ist[GAP_FULL] = 0
        elif mode == IN_GAP:
            if v > fs[EXT_VAL]:
                fs[EXT_VAL] = v
                ist[EXT_IDX] = i
            level = fs[EXT_VAL] - f_in * fs[DEPTH]
            if fs[PERIOD] > 0 and i - ist[REGION] > 4 * fs[PERIOD]:
                nb = _lose_track(bev, nb, fs, ist, v)
            elif v < level:
                gval = np.nan
                gflag = 0
                if ist[GAP_FULL]:
                    c = ist[EXT_IDX]
                    h = max(2, int(h_gap * (i - ist[REGION]) + 0.5))
                    mid = fs[LAST_POS] + 0.5 * fs[PERIOD]
                    if fs[PERIOD] > 0 and ist[REGION] + h <= mid <= i - 1 - h:
                        # the gap's middle, not its extreme: a drifting baseline tilts the flat gap
                        # and moves its extreme, not the code at its centre (position II)
                        cm = int(mid + 0.5)
                        gval = fit_value_at(ring, mask, cm - h, cm + h, mid)
                        pos = mid
                        ok = gval == gval
                    else:
                        lo = max(c - h, ist[REGION], i - mask)
                        hi = min(c + h, i - 1)
                        ok, pos, gval, _ = _extremum(ring, mask, lo, hi, c, fs[EXT_VAL], -1.0)
                    if not ok:
                        gflag = FLAG_GAP_FIT
                        pos, gval = float(c), fs[EXT_VAL]
                    gi = math.floor(pos + 0.5)
                    gev[ng, 0] = gi
                    gev[ng, 1] = pos - gi
                    gev[ng, 2] = gval
                    ng += 1
                if ist[PENDING]:
                    extra = gflag
                    if gval != gval:
                        extra |= FLAG_NO_GAP_AFTER
                    nb = _emit_blade(bev, nb, fs, gval, extra)
                    ist[PENDING] = 0
                fs[LAST_GAP] = gval
                fs[PB_FLAGS] = gflag
                fs[TOP] = fs[EXT_VAL]
                ist[MODE] = IN_BLADE
                ist[REGION] = i
                ist[EXT_IDX] = i
                fs[EXT_VAL] = v
        else:  # IN_BLADE
            if v < fs[EXT_VAL]:
                fs[EXT_VAL] = v
                ist[EXT_IDX] = i
            level = fs[EXT_VAL] + f_out * (fs[TOP] - fs[EXT_VAL])
            if fs[PERIOD] > 0 and i - ist[REGION] > 4 * fs[PERIOD]:
                nb = _lose_track(bev, nb, fs, ist, v)
            elif v > level:
                c = ist[EXT_IDX]
                width = i - ist[REGION]
                h = max(2, int(h_blade * width + 0.5))
                lo = max(c - h, ist[REGION], i - mask)
                hi = min(c + h, i)
                ok, pos, val, a2 = _extremum(ring, mask, lo, hi, c, fs[EXT_VAL], 1.0)
                if ok and shape_p > 0.0:
                    hd = max(3, int(0.2 * width + 0.5))
                    ok2, pos2, val2 = fit_dip(ring, mask, max(c - hd, ist[REGION], i - mask), min(c + hd, i),
                                              pos, val, a2, fs[TOP], shape_p, shape_tab, 3, work_m, work_r)
                    # keep the shape fit only near the parabola's answer (else it did not converge)
                    if ok2 and abs(pos2 - pos) < 1.0 and abs(val2 - val) < 0.03 * (fs[TOP] - val):
                        pos, val = pos2, val2
                flags = int(fs[PB_FLAGS])
                if not ok:
                    flags |= FLAG_BLADE_FIT
                if fs[LAST_GAP] != fs[LAST_GAP]:
                    flags |= FLAG_NO_GAP_BEFORE
                fs[PB_VAL] = val
                fs[PB_POS] = pos
                fs[PB_GAP] = fs[LAST_GAP]
                fs[PB_FLAGS] = flags
                # the last once-per-revolution edge before the blade
                if fs[E1] == fs[E1] and fs[E1] <= pos:
                    fs[PB_OPR_REF], fs[PB_OPR_T], fs[PB_OPR_N] = fs[E1], fs[E1] - fs[E2], fs[C1]
                elif fs[E2] == fs[E2]:
                    fs[PB_OPR_REF], fs[PB_OPR_T], fs[PB_OPR_N] = fs[E2], fs[E2] - fs[E3], fs[C2]
                else:
                    fs[PB_OPR_REF], fs[PB_OPR_T], fs[PB_OPR_N] = np.nan, np.nan, np.nan
                ist[PENDING] = 1
                if ok:
                    fs[DEPTH] += 0.2 * (fs[TOP] - val - fs[DEPTH])
                if fs[LAST_POS] == fs[LAST_POS]:
                    dt = pos - fs[LAST_POS]
                    if 0.6 * fs[PERIOD] < dt < 1.4 * fs[PERIOD]:
                        fs[PERIOD] += 0.05 * (dt - fs[PERIOD])
                        ist[REJECTS] = 0
                    else:  # a missed or doubled blade, or a wrong start: three in a row restart it
                        ist[REJECTS] += 1
                        if fs[PERIOD] <= 0 or ist[REJECTS] >= 3:
                            fs[PERIOD] = dt
                            ist[REJECTS] = 0
                fs[LAST_POS] = pos
                ist[MODE] = IN_GAP
                ist[REGION] = i
                ist[EXT_IDX] = i
                fs[EXT_VAL] = v
                ist[GAP_FULL] = 1
    fs[OPR_PREV] = opr_prev
    if n > 0:
        ist[NEXT] = start + n
    wm = ist[NEXT]
    if ist[MODE] == IN_BLADE:
        wm = min(wm, ist[REGION])
    if ist[PENDING]:
        wm = min(wm, math.floor(fs[PB_POS] + 0.5))
    return bev[:nb], gev[:ng], dec[:nd], wm


@njit(cache=True)
def _opr_edge(fs, ist, o, prev, i, opr_hi, opr_lo):
    """A once-per-revolution transition: a rising edge (sub-sample position) and its count, or
    the fall that re-arms it.

    The count advances by the number of revolutions since the last edge (by timing), so edges
    lost in a gap of the input do not shift the revolution numbers.
    """
    if ist[OPR_HIGH] == 0 and o > opr_hi:
        mid = 0.5 * (opr_hi + opr_lo)
        epos = i - 1 + (mid - prev) / (o - prev) if prev < mid else float(i)
        count = 1.0
        if fs[E1] == fs[E1] and fs[E2] == fs[E2]:
            count = max(1.0, math.floor((epos - fs[E1]) / (fs[E1] - fs[E2]) + 0.5))
        fs[E3], fs[E2], fs[C3], fs[C2] = fs[E2], fs[E1], fs[C2], fs[C1]
        fs[E1] = epos
        fs[C1] = (fs[C2] if fs[C2] == fs[C2] else 0.0) + count
        ist[OPR_HIGH] = 1
    elif ist[OPR_HIGH] == 1 and o < opr_lo:
        ist[OPR_HIGH] = 0


@njit(cache=True)
def _lose_track(bev, nb, fs, ist, v):
    """Back to acquisition: emit the pending blade without its gap after."""
    if ist[PENDING]:
        nb = _emit_blade(bev, nb, fs, np.nan, FLAG_NO_GAP_AFTER)
        ist[PENDING] = 0
    ist[MODE] = ACQUIRE
    fs[TOP] = v
    fs[BOTTOM] = v
    fs[LAST_GAP] = np.nan
    fs[LAST_POS] = np.nan
    return nb


@njit(cache=True)
def _emit_blade(bev, nb, fs, gap_after, extra_flags):
    pos = fs[PB_POS]
    bi = math.floor(pos + 0.5)
    bev[nb, B_INDEX] = bi
    bev[nb, B_FRAC] = pos - bi
    bev[nb, B_CODE] = fs[PB_VAL]
    bev[nb, B_GAP_BEFORE] = fs[PB_GAP]
    bev[nb, B_GAP_AFTER] = gap_after
    bev[nb, B_FLAGS] = int(fs[PB_FLAGS]) | extra_flags
    bev[nb, B_OPR_REF] = fs[PB_OPR_REF]
    bev[nb, B_OPR_T] = fs[PB_OPR_T]
    bev[nb, B_OPR_N] = fs[PB_OPR_N]
    return nb + 1


# --- numbering state: float [prev_pos, period, prev_blade, prev_rev, seen, rejects, first 4 pos]
NUM_WARMUP = 4


def new_numbering_state():
    st = np.full(6 + NUM_WARMUP, np.nan)
    st[1:6] = (0.0, -1.0, -1.0, 0.0, 0.0)
    return st


@njit(cache=True)
def number_kernel(pos, opr_ref, opr_t, opr_n, blades, use_opr, opr_offset, st):
    """Blade number and revolution of each passage; ``keep`` False for a doubled or spurious
    detection (one that falls more than a quarter pitch off the blade positions).

    With the once-per-revolution pulse: blade = round((t - t_opr)/T_rev·N - offset) (a missed or
    doubled detection cannot shift the others). Without it: the first blade seen is blade 0 and
    each passage advances by round(Δt/T_blade), so a missed passage or a gap in the input skips
    the right number of blades. T_blade starts as the median of the first three intervals (the
    first NUM_WARMUP - 1 passages stay unnumbered) and is then averaged over about a revolution.
    """
    n = len(pos)
    blade = np.full(n, -1, dtype=np.int32)
    rev = np.full(n, -1, dtype=np.int64)
    keep = np.ones(n, dtype=np.bool_)
    for e in range(n):
        p = pos[e]
        seen = int(st[4])
        k = 0
        if seen < NUM_WARMUP:
            st[6 + seen] = p
            st[4] = seen + 1
            if seen + 1 == NUM_WARMUP:
                d1, d2, d3 = st[7] - st[6], st[8] - st[7], st[9] - st[8]
                st[1] = max(min(d1, d2), min(max(d1, d2), d3))  # the median
                for d in (d1, d2, d3):
                    k += int(math.floor(d / st[1] + 0.5))
                st[0] = p
            elif not use_opr:
                continue
        else:
            dt = p - st[0]
            ratio = dt / st[1]
            k = int(math.floor(ratio + 0.5))
            if abs(ratio - k) > 0.25:
                # far from a whole number of pitches: a spurious detection (dropped), unless such
                # steps keep coming (st[5] counts them up, good steps count down): then the
                # period itself was wrong (it started on a missed or doubled passage)
                st[5] += 1.0
                if st[5] < 3:
                    keep[e] = False
                    continue
                st[1], st[5], k = dt, 0.0, 1
            else:
                st[5] = max(0.0, st[5] - 0.5)
            if k == 0:
                keep[e] = False
                continue
            if k == 1:
                st[1] += (dt - st[1]) / blades
            st[0] = p
        if use_opr:
            t_rev = opr_t[e]
            if t_rev != t_rev and st[1] > 0:
                t_rev = st[1] * blades
            if opr_ref[e] != opr_ref[e] or t_rev != t_rev:
                continue
            ph = (p - opr_ref[e]) / t_rev * blades - opr_offset
            kk = int(math.floor(ph + 0.5))
            if abs(ph - kk) > 0.25:  # between two blade positions: a spurious detection
                keep[e] = False
                continue
            r = int(opr_n[e]) - 1 + kk // blades
            b = kk % blades
            if r == st[3] and b == st[2]:
                keep[e] = False
                continue
            blade[e], rev[e] = b, r
            st[2], st[3] = b, r
        else:
            b = int(st[2]) + k if seen >= NUM_WARMUP else k
            st[3] = (st[3] if seen >= NUM_WARMUP else 0.0) + b // blades
            st[2] = b % blades
            blade[e], rev[e] = int(st[2]), int(st[3])
    return blade, rev, keep


@njit(cache=True)
def invert_circuit(c, d, k):
    """q = a - l of a code (inverse of seed 001 eq. 5/7): r = C(1-d)/K, q = (d - r)/(r - 1)."""
    r = c * (1.0 - d) / k
    return (d - r) / (r - 1.0)


@njit(cache=True)
def pchip_eval(x, bp, coef):
    """Piecewise cubic (scipy PPoly layout: coef[4, m-1] over breakpoints bp); NaN outside."""
    if not (x >= bp[0] and x <= bp[-1]):
        return np.nan
    j = np.searchsorted(bp, x, side="right") - 1
    if j >= len(bp) - 1:
        j = len(bp) - 2
    dx = x - bp[j]
    return ((coef[0, j] * dx + coef[1, j]) * dx + coef[2, j]) * dx + coef[3, j]


@njit(cache=True)
def clearance_kernel(code_blade, gap_before, gap_after, d, k, bp, coef):
    """Clearance (mm) per passage: Δq = mean(q_II) - q_I, free of a, through the calibration.

    ``bp``/``coef``: the monotone (PCHIP) inverse of the calibration, clearance against Δq.
    Returns the clearance (NaN outside the calibration, flagged), the mean gap q_II (for the
    temperature indicator) and the flags.
    """
    n = len(code_blade)
    y = np.empty(n)
    qgap = np.empty(n)
    flags = np.zeros(n, dtype=np.int64)
    for e in range(n):
        qi = invert_circuit(code_blade[e], d, k)
        s = 0.0
        m = 0
        if gap_before[e] == gap_before[e]:
            s += invert_circuit(gap_before[e], d, k)
            m += 1
        if gap_after[e] == gap_after[e]:
            s += invert_circuit(gap_after[e], d, k)
            m += 1
        if m == 0:
            y[e] = np.nan
            qgap[e] = np.nan
            continue
        qgap[e] = s / m
        y[e] = pchip_eval(qgap[e] - qi, bp, coef)
        if y[e] != y[e]:
            flags[e] = FLAG_OUT_OF_RANGE
    return y, qgap, flags


@njit(cache=True)
def window_mean_kernel(index, value, decim, watermark, st):
    """Mean of ``value`` over each window [g - decim, g) of the global grid g = m·decim.

    A window is emitted once every event before its end is known (an event at or after g, or
    the watermark reaching g). ``st``: [next g (-1 before the first event), sum, count].
    Returns (grid indices g, means; NaN for a window without events).
    """
    n = len(index)
    cap = n + 2
    if st[0] >= 0:
        cap += int(max(0.0, (watermark - st[0]) // decim + 1))
    else:
        cap += 1
    gs = np.empty(cap, dtype=np.int64)
    vals = np.empty(cap)
    m = 0
    for e in range(n):
        i = index[e]
        if st[0] < 0:
            st[0] = (i // decim + 1) * decim
        gs, vals, m = _close_windows(i, decim, st, gs, vals, m)
        if value[e] == value[e]:
            st[1] += value[e]
            st[2] += 1.0
    gs, vals, m = _close_windows(watermark, decim, st, gs, vals, m)
    return gs[:m], vals[:m]


@njit(cache=True)
def _close_windows(until, decim, st, gs, vals, m):
    """Emit the mean of every open window whose end g <= ``until`` (growing the outputs)."""
    while st[0] >= 0 and st[0] <= until:
        if m >= len(gs):
            gs = np.concatenate((gs, np.empty(len(gs), dtype=np.int64)))
            vals = np.concatenate((vals, np.empty(len(vals))))
        gs[m] = int(st[0])
        vals[m] = st[1] / st[2] if st[2] > 0 else np.nan
        st[1] = 0.0
        st[2] = 0.0
        st[0] += decim
        m += 1
    return gs, vals, m


@njit(cache=True)
def block_mean_kernel(index, blade, rev, y, dc, blades, revs_per_block, acc, st):
    """Per-blade means of clearance and ΔC over blocks of ``revs_per_block`` revolutions.

    ``acc`` [blades, 3]: sums of y, ΔC and the count; ``st``: [current block (-1: none), last
    index]. A block is emitted (one row per blade) when the first passage of a later block comes.
    Returns rows (index, blade, first revolution of the block, mean y, mean ΔC).
    """
    n = len(index)
    out = np.empty(((n // blades + 2) * blades, 5))
    m = 0
    for e in range(n):
        if blade[e] < 0 or rev[e] < 0:
            continue
        blk = rev[e] // revs_per_block
        if st[0] >= 0 and blk != st[0]:
            for b in range(blades):
                c = acc[b, 2]
                out[m, 0] = st[1]
                out[m, 1] = b
                out[m, 2] = st[0] * revs_per_block
                out[m, 3] = acc[b, 0] / c if c > 0 else np.nan
                out[m, 4] = acc[b, 1] / c if c > 0 else np.nan
                acc[b, 0] = 0.0
                acc[b, 1] = 0.0
                acc[b, 2] = 0.0
                m += 1
        st[0] = blk
        st[1] = index[e]
        if y[e] == y[e]:
            acc[blade[e], 0] += y[e]
            acc[blade[e], 1] += dc[e]
            acc[blade[e], 2] += 1.0
    return out[:m]
