"""Phase difference of the two carriers: unwrapped ψ, twist δα = (ψ − ψ0)/n, shaft speed.

Each carrier's upward zero crossings (with hysteresis relative to its tracked amplitude, linear
interpolation between samples) mark its teeth. At every tooth j of the gearbox sensor the
turbine sensor's tooth count is interpolated between its bracketing crossings, giving
ψ_j = 2π·(c2(t1_j) − j): continuous, never wrapped. ψ is averaged over the last whole revolution
(n teeth), which cancels the tooth-pitch errors of both wheels exactly for errors interpolated
linearly between teeth; the speed is 2π over the duration of the last revolution. The 2π
ambiguity is resolved once per acquisition, putting ψ within π of ψ0 (seed 000, eq. 16; [1]).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.errors import UserError

from . import flags as F
from .grid import grid_range

# scalar state layout (float64 array)
PREV, ARMED, AMP, LAST_T, HAVE = 0, 1, 2, 3, 4   # per sensor, at offset 5·s
C1, C2, T2A, T2B, N2, PEND_N, RING_N, ACQ, K, PSI_REV, SPEED, HOLD, LAST_PSI = range(10, 23)
N_STATE = 23


@njit(cache=True)
def _reset_acquisition(st, bits):
    st[C1] = 0.0
    st[C2] = 0.0
    st[N2] = 0.0
    st[PEND_N] = 0.0
    st[RING_N] = 0.0
    st[ACQ] = 0.0
    st[HOLD] = float(int(st[HOLD]) | bits)


@njit(cache=True)
def _tooth(st, psi_raw, t1, psi_ring, t_ring, teeth, fs, psi0):
    """One ψ_j: slip check, revolution ring, average and speed once a revolution is in."""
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


@njit(cache=True)
def phase_kernel(x1, x2, start, out_period, st, pend_t, pend_j, psi_ring, t_ring, teeth, fs,
                 psi0, amp_min, hyst, decay, max_gap, speed_min):
    """Process aligned carriers ``x1`` (gearbox) and ``x2`` (turbine) from sample ``start``.

    Returns ψ, speed, twist (NaN where flagged) and the flags on the output grid
    (``index % out_period == 0``). All state is in the arrays passed in (updated in place).
    """
    first = -(-start // out_period)
    n_out = -(-(start + len(x1)) // out_period) - first
    o_psi = np.empty(n_out)
    o_speed = np.empty(n_out)
    o_twist = np.empty(n_out)
    o_flags = np.empty(n_out, dtype=np.int32)
    for k in range(len(x1)):
        i = start + k
        a = x1[k]
        b = x2[k]
        if not (np.isfinite(a) and np.isfinite(b)):
            _reset_acquisition(st, F.BAD_SAMPLES)
            st[HAVE] = 0.0
            st[5 + HAVE] = 0.0
        else:
            for s in range(2):
                o = 5 * s
                x = a if s == 0 else b
                amp = max(abs(x), st[o + AMP] * decay)
                st[o + AMP] = amp
                if st[o + HAVE] != 0.0 and amp >= amp_min:
                    prev = st[o + PREV]
                    if x < -hyst * amp:
                        st[o + ARMED] = 1.0
                    elif st[o + ARMED] != 0.0 and prev < 0.0 and x >= 0.0:
                        t = i - 1 + (-prev) / (x - prev)
                        st[o + ARMED] = 0.0
                        st[o + LAST_T] = t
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
                                        c2 = st[C2] - 1.0 + (t1 - st[T2A]) / (st[T2B] - st[T2A])
                                        psi_raw = 2.0 * math.pi * (c2 - pend_j[q])
                                        _tooth(st, psi_raw, t1, psi_ring, t_ring, teeth, fs, psi0)
                                st[PEND_N] = keep
                st[o + PREV] = x
                st[o + HAVE] = 1.0
            carrier_ok = st[AMP] >= amp_min and st[5 + AMP] >= amp_min
            if not carrier_ok or i - st[LAST_T] > max_gap or i - st[5 + LAST_T] > max_gap:
                _reset_acquisition(st, F.NO_CARRIER)
                st[LAST_T] = i
                st[5 + LAST_T] = i
        if i % out_period == 0:
            f = int(st[HOLD])
            if st[ACQ] == 0.0:
                f |= F.ACQUIRING
            elif st[SPEED] < speed_min:
                f |= F.SPEED_LOW
            if st[ACQ] != 0.0 and abs(st[PSI_REV] - psi0) > math.pi:
                f |= F.TWIST_RANGE
            if st[AMP] < amp_min or st[5 + AMP] < amp_min:
                f |= F.NO_CARRIER
            m = i // out_period - first
            o_flags[m] = f
            o_psi[m] = st[PSI_REV] if st[ACQ] != 0.0 else np.nan
            o_speed[m] = np.nan if f & F.PHASE_BITS_FOR_SPEED else st[SPEED]
            o_twist[m] = np.nan if f & F.PHASE_BITS_FOR_TWIST else (st[PSI_REV] - psi0) / teeth
    return o_psi, o_speed, o_twist, o_flags


class PhaseDifference(Stage):
    """(gearbox carrier, turbine carrier) -> ψ, speed, twist and phase flags at the output rate."""

    def __init__(self, carrier_gearbox: str, carrier_turbine: str, *, teeth: int, psi0: float,
                 output_rate_hz: float, speed_min_rpm: float, carrier_min_v: float,
                 psi: str = "/torque/phase", speed: str = "/torque/speed",
                 twist: str = "/torque/twist", phase_flags: str = "/torque/phase/flags"):
        self.inputs = (carrier_gearbox, carrier_turbine)
        self.outputs = (psi, speed, twist, phase_flags)
        self.teeth, self.psi0, self.out_rate = teeth, psi0, output_rate_hz
        self.speed_min = speed_min_rpm * 2 * math.pi / 60
        self.amp_min = carrier_min_v
        self.rate = None
        self.next_start = None
        self.st = np.zeros(N_STATE)
        self.pend_t, self.pend_j = np.zeros(8), np.zeros(8)
        self.psi_ring, self.t_ring = np.zeros(teeth), np.zeros(teeth + 1)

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
            self.st[LAST_T] = self.st[5 + LAST_T] = c1.start
        elif len(c1) and c1.start != self.next_start:
            _reset_acquisition(self.st, 0)  # a gap: crossings on both sides do not pair up
            self.st[HAVE] = self.st[5 + HAVE] = 0.0
            self.st[LAST_T] = self.st[5 + LAST_T] = c1.start
        if len(c1):
            self.next_start = c1.stop
        psi, speed, twist, fl = phase_kernel(
            c1.samples.astype(np.float64), c2.samples.astype(np.float64), c1.start, self.period,
            self.st, self.pend_t, self.pend_j, self.psi_ring, self.t_ring, self.teeth, self.rate,
            self.psi0, self.amp_min, 0.25, self.decay, self.max_gap, self.speed_min)
        first, _ = grid_range(c1.start, c1.stop, self.period)
        r = self.rate / self.period
        return [c1.derive(psi, signal=self.outputs[0], start=first, rate_hz=r, unit="rad"),
                c1.derive(speed, signal=self.outputs[1], start=first, rate_hz=r, unit="rad/s"),
                c1.derive(twist, signal=self.outputs[2], start=first, rate_hz=r, unit="rad"),
                c1.derive(fl, signal=self.outputs[3], start=first, rate_hz=r, unit="")]


def output_period(fs: float, out_rate_hz: float) -> int:
    """Input samples per output sample; the output rate must divide the input rate."""
    p = fs / out_rate_hz
    if not float(p).is_integer() or p < 1:
        raise UserError(f"torque output rate {out_rate_hz} Hz does not divide the sensor rate {fs} Hz "
                        "(set [torque] output_rate_hz)")
    return int(p)
