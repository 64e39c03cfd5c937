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

from pipeline import Chunk, Stage
from pipeline.designs import design
from pipeline.settings import settings_record, state_record
from pipeline.stage import Continuity

from ..iir import sos_section
from .grid import decimation, float_samples, grid_range
from .settings import SeparateSettings

CARRIER_HP_PER_F_MAX = 4.0   # default carrier high-pass: 4·f_max, well above the torsional band
BAND_LOW_PER_F_MIN = 0.5     # the vibration band starts an octave below the search range ...
BAND_HIGH_PER_F_MAX = 2.0    # ... and ends an octave above it
CARRIER_HP_ORDER = 2         # Butterworth orders: the kernel runs one section for each order-2
VIBRATION_LP_ORDER = 4       # filter and two for the low-pass
VIBRATION_HP_ORDER = 2
CARRIER_SETTLE_TAUS = 8      # the carrier is trusted 8 time constants 1/(2π·f) after a reset,
VIBRATION_SETTLE_TAUS = 4    # the vibration 4 (of its high-pass corner)

#: the kernel's settings: normalised SOS rows (b0 b1 b2 1 a1 a2) and the settling times (records
#: of type np.record, whose fields read by name in Python as in numba)
SEPARATE_SETTINGS = np.dtype((np.record, [
    ("decim", np.int64),                    # vibration samples every ``decim`` input samples
    ("carrier_hp", np.float64, (6,)),       # the carrier high-pass
    ("vibration_lp", np.float64, (2, 6)),   # the vibration low-pass, two sections
    ("vibration_hp", np.float64, (6,)),     # the vibration high-pass, at the decimated rate
    ("carrier_settle", np.int64),           # input samples the carrier is NaN after a reset
    ("vibration_settle", np.int64),         # input samples the vibration is NaN after a reset
]))

#: the kernel's state: each section's transposed-direct-form-II state and the settling counts
SEPARATE_STATE = np.dtype((np.record, [
    ("carrier_hp", np.float64, (2,)),       # state of the carrier high-pass
    ("vibration_lp", np.float64, (2, 2)),   # of the low-pass sections
    ("vibration_hp", np.float64, (2,)),     # of the decimated high-pass
    ("carrier_settle", np.int64),           # input samples left before the carrier is trusted
    ("vibration_settle", np.int64),         # ... before the vibration is trusted
]))


@njit(cache=True, nogil=True, error_model="numpy")
def separate_kernel(x, start, settings, state):
    """Carrier and decimated vibration component of ``x`` (eq. 15-16).

    Parameters
    ----------
    x : ndarray of float32 or float64
        Sensor samples, the first at global index ``start``.
    start : int
        Global index of ``x[0]``.
    settings : ndarray of one SEPARATE_SETTINGS record
        The filters and settling times.
    state : ndarray of one SEPARATE_STATE record
        Filter states and settling counts; updated in place (all fields). A NaN/Inf sample
        resets them and is filtered as 0.

    Returns
    -------
    carrier : ndarray of float32, len(x)
        The high-passed signal, NaN while settling.
    vibration : ndarray of float32
        The band-passed signal at the samples with ``index % decim == 0``, NaN while settling.
    """
    cfg, st = settings[0], state[0]
    decim = cfg.decim
    first, stop = grid_range(start, start + len(x), decim)
    car = np.empty(len(x), dtype=np.float32)
    vib = np.empty(stop - first, dtype=np.float32)
    hp, lp, vhp = cfg.carrier_hp, cfg.vibration_lp, cfg.vibration_hp
    # coefficients and states in locals for the loop (stored back at the end)
    h0, h1, h2, h4, h5 = hp[0], hp[1], hp[2], hp[4], hp[5]
    p0, p1, p2, p4, p5 = lp[0, 0], lp[0, 1], lp[0, 2], lp[0, 4], lp[0, 5]
    q0, q1, q2, q4, q5 = lp[1, 0], lp[1, 1], lp[1, 2], lp[1, 4], lp[1, 5]
    v0, v1, v2, v4, v5 = vhp[0], vhp[1], vhp[2], vhp[4], vhp[5]
    zh0, zh1 = st.carrier_hp[0], st.carrier_hp[1]
    zp0, zp1, zq0, zq1 = st.vibration_lp[0, 0], st.vibration_lp[0, 1], st.vibration_lp[1, 0], \
        st.vibration_lp[1, 1]
    zv0, zv1 = st.vibration_hp[0], st.vibration_hp[1]
    sc, sv = st.carrier_settle, st.vibration_settle
    settle_c, settle_v = cfg.carrier_settle, cfg.vibration_settle
    next_vib, m = first * decim, 0  # the next input index on the vibration grid, its output
    for k in range(len(x)):
        v = x[k]
        if not np.isfinite(v):
            zh0 = zh1 = zp0 = zp1 = zq0 = zq1 = zv0 = zv1 = 0.0
            sc, sv = settle_c, settle_v
            v = 0.0
        c, zh0, zh1 = sos_section(h0, h1, h2, h4, h5, zh0, zh1, v)
        w, zp0, zp1 = sos_section(p0, p1, p2, p4, p5, zp0, zp1, v)
        w, zq0, zq1 = sos_section(q0, q1, q2, q4, q5, zq0, zq1, w)
        car[k] = np.nan if sc > 0 else c
        if start + k == next_vib:
            w, zv0, zv1 = sos_section(v0, v1, v2, v4, v5, zv0, zv1, w)
            vib[m] = np.nan if sv > 0 else w
            next_vib, m = next_vib + decim, m + 1
        if sc > 0:
            sc -= 1
        if sv > 0:
            sv -= 1
    st.carrier_hp[0], st.carrier_hp[1] = zh0, zh1
    st.vibration_lp[0, 0], st.vibration_lp[0, 1], st.vibration_lp[1, 0], st.vibration_lp[1, 1] = \
        zp0, zp1, zq0, zq1
    st.vibration_hp[0], st.vibration_hp[1] = zv0, zv1
    st.carrier_settle, st.vibration_settle = sc, sv
    return car, vib


def band_sos(order, f, kind, fs):
    """A Butterworth filter's normalised SOS rows (b0 b1 b2 1 a1 a2)."""
    s = design("butter", order, f, kind, fs=fs, output="sos")
    return np.ascontiguousarray(s / s[:, 3:4])


class Separate(Stage):
    """``raw`` -> ``carrier`` (f32, input rate) and ``vibration`` (f32, input rate / decim).

    ``search_hz``: the tracker's search range (f_min, f_max), which sets the vibration band
    (f_min/2 … 2·f_max) and the default carrier high-pass (4·f_max).
    """

    def __init__(self, raw: str, carrier: str, vibration: str, settings: SeparateSettings, *,
                 search_hz: tuple[float, float], output_rate_hz: float):
        self.inputs, self.outputs = (raw,), (carrier, vibration)
        f_min, f_max = search_hz
        self.f_hp = (settings.carrier_highpass_hz if settings.carrier_highpass_hz is not None
                     else CARRIER_HP_PER_F_MAX * f_max)
        self.band = (BAND_LOW_PER_F_MIN * f_min, BAND_HIGH_PER_F_MAX * f_max)
        self.f_vib, self.out_rate = settings.vibration_rate_hz, output_rate_hz
        self.rate = None
        self.continuity = Continuity()

    def _setup(self, fs: float) -> None:
        self.rate = fs
        self.decim = decim = decimation(fs, self.f_vib, self.out_rate)
        # the kernel's settings and state as the one-element arrays of their records: numba types an array argument fast, a record slowly
        self.cfg = settings_record(
            SEPARATE_SETTINGS, decim=decim,
            carrier_hp=band_sos(CARRIER_HP_ORDER, self.f_hp, "highpass", fs)[0],
            vibration_lp=band_sos(VIBRATION_LP_ORDER, self.band[1], "lowpass", fs),
            vibration_hp=band_sos(VIBRATION_HP_ORDER, self.band[0], "highpass", fs / decim)[0],
            carrier_settle=int(np.ceil(CARRIER_SETTLE_TAUS * fs / (2 * np.pi * self.f_hp))),
            vibration_settle=int(np.ceil(VIBRATION_SETTLE_TAUS * fs / (2 * np.pi * self.band[0])))).base
        self._reset()

    def _reset(self) -> None:
        self.state = state_record(SEPARATE_STATE, carrier_settle=self.cfg[0].carrier_settle,
                                  vibration_settle=self.cfg[0].vibration_settle).base

    def process(self, chunk: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(chunk.rate_hz)
        elif chunk.rate_hz != self.rate:
            raise ValueError(f"{chunk.signal}: rate changed from {self.rate} to {chunk.rate_hz}")
        if self.continuity.gap(chunk):
            self._reset()  # a gap: the filter states belong to the past
        car, vib = separate_kernel(float_samples(chunk.samples), chunk.start, self.cfg, self.state)
        decim = self.decim
        first, _ = grid_range(chunk.start, chunk.stop, decim)
        return [chunk.derive(car, signal=self.outputs[0]),
                chunk.derive(vib, signal=self.outputs[1], start=first, rate_hz=chunk.rate_hz / decim)]
