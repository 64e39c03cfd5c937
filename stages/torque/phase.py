"""Phase difference of the two carriers: unwrapped ψ, twist δα = (ψ − ψ0)/n, shaft speed.

Each carrier's upward zero crossings (with hysteresis relative to its tracked amplitude, placed
on the cubic through the four samples around them) mark its teeth. At every tooth j of the gearbox sensor the
turbine sensor's tooth count is interpolated between its bracketing crossings, giving
ψ_j = 2π·(c2(t1_j) − j): continuous, never wrapped. ψ is averaged over the last whole revolution
(n teeth), which cancels the tooth-pitch errors of both wheels exactly for errors interpolated
linearly between teeth; the speed is 2π over the duration of the last revolution. The 2π
ambiguity is resolved once per acquisition, putting ψ within π of ψ0 (seed 000, eq. 16; [1]).
With the wheels' tooth tables each single tooth's ψ is corrected as well (``/torque/twist_tooth``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.errors import UserError

from . import flags as F
from .grid import float_samples, grid_range

# scalar state layout (float64 array)
PREV, ARMED, AMP, LAST_T, HAVE, PREV2, PREV3 = range(7)  # per sensor, at offset STRIDE·s
STRIDE = 7
C1, C2, T2A, T2B, N2, PEND_N, RING_N, ACQ, K, PSI_REV, SPEED, HOLD, LAST_PSI = range(14, 27)
ALIGN1, ALIGN2, PSI_TOOTH = 27, 28, 29  # wheel-table alignments (−1: unknown), last tooth's ψ
N_STATE = 30
HYSTERESIS = 0.25  # a crossing needs a dip below −0.25·amplitude first


@njit(cache=True, error_model="numpy")
def _reset_acquisition(st, bits):
    st[C1] = 0.0
    st[C2] = 0.0
    st[N2] = 0.0
    st[PEND_N] = 0.0
    st[RING_N] = 0.0
    st[ACQ] = 0.0
    st[ALIGN1] = -1.0
    st[ALIGN2] = -1.0
    st[HOLD] = float(int(st[HOLD]) | bits)


@njit(cache=True, error_model="numpy")
def wheel_pattern(times, n):
    """Per-tooth phase errors of one wheel from n+1 consecutive crossing times at steady speed.

    Tooth q's true phase is 2πq − e_q; over one revolution the true phase is linear in time and
    the errors sum to zero, so e_q = 2πq − (2π·mean(q) + ω̄·(t_q − mean(t))), ω̄ = 2πn/(t_n − t_0).
    """
    w = 2.0 * math.pi * n / (times[n] - times[0])
    mean_t = 0.0
    for q in range(n):
        mean_t += times[q]
    mean_t /= n
    e = np.empty(n)
    for q in range(n):
        e[q] = 2.0 * math.pi * q - (math.pi * (n - 1) + w * (times[q] - mean_t))
    return e


@njit(cache=True, error_model="numpy")
def _align(ring, newest, table):
    """Rotation m of ``table`` matching the wheel pattern of the crossings ``newest−n..newest``.

    ``ring`` (n+1) holds crossing times by index mod n+1; crossing index i has entry (i+m) mod n.
    """
    n = len(table)
    times = np.empty(n + 1)
    for q in range(n + 1):
        times[q] = ring[(newest - n + q) % (n + 1)]
    e = wheel_pattern(times, n)
    best, best_m = -1e300, 0
    for m in range(n):
        score = 0.0
        for q in range(n):
            score += e[q] * table[(newest - n + q + m) % n]
        if score > best:
            best, best_m = score, m
    return best_m


@njit(cache=True, error_model="numpy")
def _tooth(st, psi_raw, t1, frac, psi_ring, t_ring, t2_ring, teeth, fs, psi0, table1, table2):
    """One ψ_j: slip check, revolution ring, average and speed once a revolution is in.

    With the wheels' per-tooth tables (len ``teeth`` each; empty: none) the tooth's own ψ is
    corrected too: each crossing's count moves by −e/2π of its tooth, sensor 2's interpolated at
    ``frac`` between its two bracketing crossings.
    """
    n_ring = int(st[RING_N])
    if n_ring > 0 and abs(psi_raw - st[LAST_PSI]) > math.pi:
        _reset_acquisition(st, 0)  # a tooth was lost on one sensor: re-acquire
        return
    st[LAST_PSI] = psi_raw
    psi_ring[n_ring % teeth] = psi_raw
    t_ring[n_ring % (teeth + 1)] = t1
    n_ring += 1
    st[RING_N] = n_ring
    if n_ring >= teeth + 1:
        mean = 0.0
        for q in range(teeth):
            mean += psi_ring[q]
        mean /= teeth
        if st[ACQ] == 0.0:
            st[K] = np.round((psi0 - mean) / (2.0 * math.pi))
            st[ACQ] = 1.0
            st[HOLD] = 0.0
        st[PSI_REV] = mean + 2.0 * math.pi * st[K]
        t_old = t_ring[n_ring % (teeth + 1)]  # the slot about to be overwritten: j − n
        st[SPEED] = 2.0 * math.pi * fs / (t1 - t_old)
        n2 = int(st[N2])  # sensor-2 crossings since acquisition; the bracket is n2−2, n2−1
        if len(table1) and n2 >= teeth + 1:
            if st[ALIGN1] < 0.0:
                st[ALIGN1] = _align(t_ring, n_ring - 1, table1)
                st[ALIGN2] = _align(t2_ring, n2 - 1, table2)
            m1, m2 = int(st[ALIGN1]), int(st[ALIGN2])
            e1 = table1[(n_ring - 1 + m1) % teeth]
            e2 = ((1.0 - frac) * table2[(n2 - 2 + m2) % teeth] + frac * table2[(n2 - 1 + m2) % teeth])
            st[PSI_TOOTH] = psi_raw - e2 + e1 + 2.0 * math.pi * st[K]


@njit(cache=True, error_model="numpy", inline="always")
def _detect(x, i, prev, prev2, prev3, amp, armed, have, last_t, amp_min, hyst, decay):
    """One sample ``x`` (index ``i``) through a crossing detector whose state is the arguments.

    Returns (t, prev, prev2, prev3, amp, armed, have, last_t): t is the time (fractional sample
    index) of an upward zero crossing between samples i−2 and i−1, or NaN. The detector looks
    one sample ahead to place the crossing on the cubic through the four samples around it (a
    straight line would be biased by the carrier's curvature, 0.01 rad rms at 7 samples per
    period). A crossing counts only after the signal went below −``hyst``·amplitude (a peak
    tracker decaying by ``decay`` per sample) and while the amplitude is at least ``amp_min``;
    ``have`` counts the samples seen since a reset (0 … 3).
    """
    t = np.nan
    amp = max(abs(x), amp * decay)
    if amp >= amp_min:
        if have >= 2.0 and armed != 0.0 and prev2 < 0.0 and prev >= 0.0:
            t = i - 2 + _root(prev3, prev2, prev, x, have >= 3.0)
            armed = 0.0
            last_t = t
        if have >= 1.0 and x < -hyst * amp:
            armed = 1.0
    return t, x, prev, prev2, amp, armed, min(have + 1.0, 3.0), last_t


@njit(cache=True, error_model="numpy", inline="always")
def _root(y0, y1, y2, y3, cubic):
    """Zero in [0, 1] of the signal through (−1, y0), (0, y1 < 0), (1, y2 ≥ 0), (2, y3).

    Newton's method on the cubic through the four samples, from the straight line between the
    middle two (used alone when there is no earlier sample or the cubic's root leaves [0, 1]).
    """
    lin = -y1 / (y2 - y1)
    if not cubic:
        return lin
    c1 = -y0 / 3.0 - 0.5 * y1 + y2 - y3 / 6.0
    c2 = 0.5 * y0 - y1 + 0.5 * y2
    c3 = (y3 - y0) / 6.0 + 0.5 * (y1 - y2)
    u = lin
    for _ in range(4):
        d = c1 + u * (2.0 * c2 + 3.0 * c3 * u)
        if d <= 0.0:
            return lin
        u -= (y1 + u * (c1 + u * (c2 + c3 * u))) / d
    return u if 0.0 <= u <= 1.0 else lin


@njit(cache=True, error_model="numpy")
def crossing_times(x, start, amp_min, hyst, decay):
    """Every upward zero crossing of one carrier (same rules as the streaming kernel)."""
    out = np.empty(len(x) // 2 + 1)
    n = 0
    p1 = p2 = p3 = amp = armed = have = last = 0.0
    for k in range(len(x)):
        if not np.isfinite(x[k]):
            have = 0.0
            continue
        t, p1, p2, p3, amp, armed, have, last = _detect(x[k], start + k, p1, p2, p3, amp, armed,
                                                        have, last, amp_min, hyst, decay)
        if t == t:
            out[n] = t
            n += 1
    return out[:n]


@njit(cache=True, error_model="numpy")
def phase_kernel(x1, x2, start, out_period, st, pend_t, pend_j, psi_ring, t_ring, teeth, fs,
                 psi0, amp_min, hyst, decay, max_gap, speed_min, t2_ring, table1, table2):
    """Process aligned carriers ``x1`` (gearbox) and ``x2`` (turbine) from sample ``start``.

    Returns ψ, speed, twist, the per-tooth twist (NaN without a table) — NaN where flagged — and
    the flags on the output grid (``index % out_period == 0``). All state is in the arrays passed
    in (updated in place).
    """
    first = -(-start // out_period)
    n_out = -(-(start + len(x1)) // out_period) - first
    o_psi = np.empty(n_out)
    o_speed = np.empty(n_out)
    o_twist = np.empty(n_out)
    o_tooth = np.empty(n_out)
    o_flags = np.empty(n_out, dtype=np.int32)
    # the detectors' state in locals for the loop (stored back at the end)
    a1, a2, a3, amp_a, arm_a, have_a, last_a = (st[PREV], st[PREV2], st[PREV3], st[AMP],
                                                st[ARMED], st[HAVE], st[LAST_T])
    o = STRIDE
    b1, b2, b3, amp_b, arm_b, have_b, last_b = (st[o + PREV], st[o + PREV2], st[o + PREV3],
                                                st[o + AMP], st[o + ARMED], st[o + HAVE],
                                                st[o + LAST_T])
    for k in range(len(x1)):
        i = start + k
        a = x1[k]
        b = x2[k]
        if not (np.isfinite(a) and np.isfinite(b)):
            _reset_acquisition(st, F.BAD_SAMPLES)
            have_a = 0.0
            have_b = 0.0
        else:
            ta, a1, a2, a3, amp_a, arm_a, have_a, last_a = _detect(
                a, i, a1, a2, a3, amp_a, arm_a, have_a, last_a, amp_min, hyst, decay)
            tb, b1, b2, b3, amp_b, arm_b, have_b, last_b = _detect(
                b, i, b1, b2, b3, amp_b, arm_b, have_b, last_b, amp_min, hyst, decay)
            for s in range(2):
                t = ta if s == 0 else tb
                if t == t:  # a crossing (NaN: none)
                    if s == 0:
                        st[C1] += 1.0
                        p = int(st[PEND_N])
                        if p < len(pend_t):
                            pend_t[p] = t
                            pend_j[p] = st[C1]
                            st[PEND_N] = p + 1
                        else:
                            _reset_acquisition(st, F.NO_CARRIER)  # turbine sensor silent
                    else:
                        st[T2A] = st[T2B]
                        st[T2B] = t
                        st[C2] += 1.0
                        t2_ring[int(st[N2]) % (teeth + 1)] = t
                        st[N2] += 1.0
                        if st[N2] >= 2.0:
                            keep = 0
                            for q in range(int(st[PEND_N])):
                                t1 = pend_t[q]
                                if t1 >= st[T2B]:
                                    pend_t[keep] = t1
                                    pend_j[keep] = pend_j[q]
                                    keep += 1
                                elif t1 >= st[T2A]:
                                    frac = (t1 - st[T2A]) / (st[T2B] - st[T2A])
                                    psi_raw = 2.0 * math.pi * (st[C2] - 1.0 + frac - pend_j[q])
                                    _tooth(st, psi_raw, t1, frac, psi_ring, t_ring, t2_ring, teeth,
                                           fs, psi0, table1, table2)
                            st[PEND_N] = keep
            carrier_ok = amp_a >= amp_min and amp_b >= amp_min
            if not carrier_ok or i - last_a > max_gap or i - last_b > max_gap:
                _reset_acquisition(st, F.NO_CARRIER)
                last_a = i
                last_b = i
        if i % out_period == 0:
            f = int(st[HOLD])
            if st[ACQ] == 0.0:
                f |= F.ACQUIRING
            elif st[SPEED] < speed_min:
                f |= F.SPEED_LOW
            if st[ACQ] != 0.0 and abs(st[PSI_REV] - psi0) > math.pi:
                f |= F.TWIST_RANGE
            if amp_a < amp_min or amp_b < amp_min:
                f |= F.NO_CARRIER
            m = i // out_period - first
            o_flags[m] = f
            o_psi[m] = st[PSI_REV] if st[ACQ] != 0.0 else np.nan
            o_speed[m] = np.nan if f & F.PHASE_BITS_FOR_SPEED else st[SPEED]
            o_twist[m] = np.nan if f & F.PHASE_BITS_FOR_TWIST else (st[PSI_REV] - psi0) / teeth
            bad_tooth = (f & F.PHASE_BITS_FOR_TWIST or len(table1) == 0 or st[ALIGN1] < 0.0
                         or abs(st[PSI_TOOTH] - psi0) > math.pi)
            o_tooth[m] = np.nan if bad_tooth else (st[PSI_TOOTH] - psi0) / teeth
    st[PREV], st[PREV2], st[PREV3], st[AMP], st[ARMED], st[HAVE], st[LAST_T] = (
        a1, a2, a3, amp_a, arm_a, have_a, last_a)
    st[o + PREV], st[o + PREV2], st[o + PREV3], st[o + AMP], st[o + ARMED], st[o + HAVE], \
        st[o + LAST_T] = b1, b2, b3, amp_b, arm_b, have_b, last_b
    return o_psi, o_speed, o_twist, o_tooth, o_flags


class PhaseDifference(Stage):
    """(gearbox carrier, turbine carrier) -> ψ, speed, twist and phase flags at the output rate.

    With ``tooth_tables`` (each wheel's per-tooth phase errors, from ``calibrate torque``) it
    also emits the twist of the last tooth alone, corrected by the tables, which resolves the
    twist within a revolution; each table is aligned to its wheel once per acquisition by
    correlating it with the wheel's pattern over the last revolution (``wheel_pattern``).
    """

    def __init__(self, carrier_gearbox: str, carrier_turbine: str, *, teeth: int, psi0: float,
                 output_rate_hz: float, speed_min_rpm: float, carrier_min_v: float,
                 tooth_tables: tuple[np.ndarray, np.ndarray] | None = None, psi: str = "/torque/phase",
                 speed: str = "/torque/speed", twist: str = "/torque/twist",
                 phase_flags: str = "/torque/phase/flags", twist_tooth: str = "/torque/twist_tooth"):
        self.inputs = (carrier_gearbox, carrier_turbine)
        self.outputs = (psi, speed, twist, phase_flags)
        self.tables = (np.zeros(0), np.zeros(0))
        if tooth_tables is not None:
            self.tables = tuple(np.ascontiguousarray(t, dtype=np.float64) for t in tooth_tables)
            if any(len(t) != teeth for t in self.tables):
                raise ValueError(f"tooth tables need {teeth} entries each")
            self.outputs += (twist_tooth,)
        self.teeth, self.psi0, self.out_rate = teeth, psi0, output_rate_hz
        self.speed_min = speed_min_rpm * 2 * math.pi / 60
        self.amp_min = carrier_min_v
        self.rate = None
        self.next_start = None
        self.st = np.zeros(N_STATE)
        self.pend_t, self.pend_j = np.zeros(8), np.zeros(8)
        self.psi_ring, self.t_ring = np.zeros(teeth), np.zeros(teeth + 1)
        self.t2_ring = np.zeros(teeth + 1)

    def _setup(self, fs: float) -> None:
        self.rate = fs
        self.period = output_period(fs, self.out_rate)
        tooth_at_min = fs * 2 * math.pi / (self.teeth * self.speed_min)
        self.max_gap = 2.0 * tooth_at_min
        self.decay = math.exp(-1.0 / (4.0 * tooth_at_min))

    def process(self, c1: Chunk, c2: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(c1.rate_hz)
        if len(c1) and self.next_start is None:
            self.st[LAST_T] = self.st[STRIDE + LAST_T] = c1.start
        elif len(c1) and c1.start != self.next_start:
            _reset_acquisition(self.st, 0)  # a gap: crossings on both sides do not pair up
            self.st[HAVE] = self.st[STRIDE + HAVE] = 0.0
            self.st[LAST_T] = self.st[STRIDE + LAST_T] = c1.start
        if len(c1):
            self.next_start = c1.stop
        psi, speed, twist, tooth, fl = phase_kernel(
            float_samples(c1.samples), float_samples(c2.samples), c1.start, self.period,
            self.st, self.pend_t, self.pend_j, self.psi_ring, self.t_ring, self.teeth, self.rate,
            self.psi0, self.amp_min, HYSTERESIS, self.decay, self.max_gap, self.speed_min,
            self.t2_ring, *self.tables)
        first, _ = grid_range(c1.start, c1.stop, self.period)
        r = self.rate / self.period
        out = [c1.derive(psi, signal=self.outputs[0], start=first, rate_hz=r, unit="rad"),
               c1.derive(speed, signal=self.outputs[1], start=first, rate_hz=r, unit="rad/s"),
               c1.derive(twist, signal=self.outputs[2], start=first, rate_hz=r, unit="rad"),
               c1.derive(fl, signal=self.outputs[3], start=first, rate_hz=r, unit="")]
        if len(self.tables[0]):
            out.append(c1.derive(tooth, signal=self.outputs[4], start=first, rate_hz=r, unit="rad"))
        return out


def tooth_tables(carrier_gearbox: np.ndarray, carrier_turbine: np.ndarray, teeth: int,
                 amp_min: float, fs: float, speed_min_rpm: float) -> tuple[np.ndarray, np.ndarray]:
    """Each wheel's per-tooth phase errors from a steady segment of its carrier.

    ``wheel_pattern`` over every whole revolution of crossings, averaged per tooth position
    (index mod n from the segment's first crossing) and made zero-mean.
    """
    tooth_at_min = fs * 2 * math.pi / (teeth * speed_min_rpm * 2 * math.pi / 60)
    decay = math.exp(-1.0 / (4.0 * tooth_at_min))
    out = []
    for x in (carrier_gearbox, carrier_turbine):
        t = crossing_times(x.astype(np.float64), 0, amp_min, HYSTERESIS, decay)
        revs = (len(t) - 1) // teeth
        if revs < 3:
            raise UserError("the segment holds fewer than three whole revolutions of a carrier")
        per = [wheel_pattern(t[r * teeth:(r + 1) * teeth + 1], teeth) for r in range(revs)]
        if np.max(np.abs(per)) > math.pi / 2:
            raise UserError("the calibration segment is not steady (teeth lost or speed changing)")
        table = np.mean(per, axis=0)
        out.append(table - table.mean())
    return out[0], out[1]


def output_period(fs: float, out_rate_hz: float) -> int:
    """Input samples per output sample; the output rate must divide the input rate."""
    p = fs / out_rate_hz
    if not float(p).is_integer() or p < 1:
        raise UserError(f"torque output rate {out_rate_hz} Hz does not divide the sensor rate {fs} Hz "
                        "(set [torque] output_rate_hz)")
    return int(p)
