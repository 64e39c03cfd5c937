"""Separation of a speed-sensor signal into carrier and vibration component (eq. 15-16, 21).

Carrier: the signal high-passed (2nd-order Butterworth) well above the torsional band, at the
input rate. Vibration component: low-passed (4th order) at twice the tracker's upper frequency,
decimated on the global grid, then high-passed (2nd order) below the lower frequency to drop the
slow twist rate. Both sensors get the same filters, so their phase cancels in ψ. NaN/Inf input
and gaps reset the filters; outputs are NaN until the filters have settled.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import signal

from pipeline import Chunk, Stage

from .grid import float_samples, grid_range
from .phase import output_period


@njit(cache=True, error_model="numpy", inline="always")
def _biquad(b0, b1, b2, a1, a2, z0, z1, v):
    """Transposed direct form II section: (output, new z0, new z1)."""
    out = b0 * v + z0
    return out, b1 * v - a1 * out + z1, b2 * v - a2 * out


@njit(cache=True, error_model="numpy")
def separate_kernel(x, start, decim, hp, lp, vhp, zhp, zlp, zvhp, settle, settle_c, settle_v):
    """Carrier (len(x)) and decimated vibration samples of ``x`` starting at index ``start``.

    ``hp`` (6,), ``lp`` (2, 6), ``vhp`` (6,) are normalised SOS rows; ``z*`` their states and
    ``settle`` (2,) the samples left before carrier / vibration are trustworthy (in place).
    """
    first = -(-start // decim)
    n_out = -(-(start + len(x)) // decim) - first
    car = np.empty(len(x), dtype=np.float32)
    vib = np.empty(n_out, dtype=np.float32)
    h0, h1, h2, h4, h5 = hp[0], hp[1], hp[2], hp[4], hp[5]
    p0, p1, p2, p4, p5 = lp[0, 0], lp[0, 1], lp[0, 2], lp[0, 4], lp[0, 5]
    q0, q1, q2, q4, q5 = lp[1, 0], lp[1, 1], lp[1, 2], lp[1, 4], lp[1, 5]
    zh0, zh1, zp0, zp1, zq0, zq1 = zhp[0], zhp[1], zlp[0, 0], zlp[0, 1], zlp[1, 0], zlp[1, 1]
    sc, sv = settle[0], settle[1]
    for k in range(len(x)):
        v = x[k]
        if not np.isfinite(v):
            zh0 = zh1 = zp0 = zp1 = zq0 = zq1 = 0.0
            zvhp[:] = 0.0
            sc, sv = settle_c, settle_v
            v = 0.0
        c, zh0, zh1 = _biquad(h0, h1, h2, h4, h5, zh0, zh1, v)
        w, zp0, zp1 = _biquad(p0, p1, p2, p4, p5, zp0, zp1, v)
        w, zq0, zq1 = _biquad(q0, q1, q2, q4, q5, zq0, zq1, w)
        car[k] = np.nan if sc > 0 else c
        i = start + k
        if i % decim == 0:
            w, zvhp[0], zvhp[1] = _biquad(vhp[0], vhp[1], vhp[2], vhp[4], vhp[5], zvhp[0], zvhp[1], w)
            vib[i // decim - first] = np.nan if sv > 0 else w
        if sc > 0:
            sc -= 1
        if sv > 0:
            sv -= 1
    zhp[0], zhp[1], zlp[0, 0], zlp[0, 1], zlp[1, 0], zlp[1, 1] = zh0, zh1, zp0, zp1, zq0, zq1
    settle[0], settle[1] = sc, sv
    return car, vib


def _sos(order, f, kind, fs):
    s = signal.butter(order, f, kind, fs=fs, output="sos")
    return np.ascontiguousarray(s / s[:, 3:4])


class Separate(Stage):
    """``raw`` -> ``carrier`` (f32, input rate) and ``vibration`` (f32, input rate / decim)."""

    def __init__(self, raw: str, carrier: str, vibration: str, *, carrier_highpass_hz: float,
                 vibration_band_hz: tuple[float, float], vibration_rate_hz: float,
                 output_rate_hz: float):
        self.inputs, self.outputs = (raw,), (carrier, vibration)
        self.f_hp, self.band, self.f_vib = carrier_highpass_hz, vibration_band_hz, vibration_rate_hz
        self.out_rate = output_rate_hz
        self.rate = None
        self.next_start = None

    def _setup(self, fs: float) -> None:
        self.rate = fs
        self.decim = decimation(fs, self.f_vib, self.out_rate)
        self.hp = _sos(2, self.f_hp, "highpass", fs)[0]
        self.lp = _sos(4, self.band[1], "lowpass", fs)
        self.vhp = _sos(2, self.band[0], "highpass", fs / self.decim)[0]
        self.settle_c = int(np.ceil(8 * fs / (2 * np.pi * self.f_hp)))
        self.settle_v = int(np.ceil(4 * fs / (2 * np.pi * self.band[0])))
        self._reset()

    def _reset(self) -> None:
        self.zhp, self.zlp, self.zvhp = np.zeros(2), np.zeros((2, 2)), np.zeros(2)
        self.settle = np.array([self.settle_c, self.settle_v], dtype=np.int64)

    def process(self, chunk: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(chunk.rate_hz)
        elif chunk.rate_hz != self.rate:
            raise ValueError(f"{chunk.signal}: rate changed from {self.rate} to {chunk.rate_hz}")
        if len(chunk) and self.next_start is not None and chunk.start != self.next_start:
            self._reset()  # a gap: the filter states belong to the past
        if len(chunk):
            self.next_start = chunk.stop
        car, vib = separate_kernel(float_samples(chunk.samples), chunk.start, self.decim,
                                   self.hp, self.lp, self.vhp, self.zhp, self.zlp, self.zvhp,
                                   self.settle, self.settle_c, self.settle_v)
        first, _ = grid_range(chunk.start, chunk.stop, self.decim)
        return [chunk.derive(car, signal=self.outputs[0]),
                chunk.derive(vib, signal=self.outputs[1], start=first,
                             rate_hz=chunk.rate_hz / self.decim)]


def decimation(fs: float, target_hz: float, out_rate_hz: float) -> int:
    """The largest decimation of ``fs`` to at least ``target_hz`` that divides fs/out_rate.

    Then the vibration grid holds the output grid, so the trackers emit on the common grid.
    """
    period = output_period(fs, out_rate_hz)
    return max((d for d in range(1, period + 1) if period % d == 0 and fs / d >= target_hz), default=1)
