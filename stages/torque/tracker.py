"""Search-tracking system for the torsional frequency ω̃ (seed 000, eq. 18-20, fig. 3).

Three resonant filters (eq. 18) centred at Ω = ν−Δ, ν, ν+Δ. Each is the pole pair of
x'' + k_Φ·x' + Ω²·x = k_Φ·u discretised impulse-invariantly and kept as its positive-frequency
pole: z ← r·e^{iΩT}·z + (1−r)·u with r = e^{−k_Φ·T/2}, so that 2|z| is the filter's envelope x̄
(unit gain at resonance); the envelopes' squares are smoothed over ``envelope_s``. All three
share one k_Φ = 2π·``bandwidth_rel``·ν, as in eq. 18: a bandwidth proportional to each Ω would
make the upper filter wider than the lower one, so a line at ν would pull ν upwards.

On a fixed grid of samples (every ``step_s`` of the global index) the centre moves by eq. 20,
ν ← ν + a·Δ·m, where m is the envelope difference x̄3 − x̄1 (eq. 19) turned into an offset in
units of Δ by the curvature of the three envelopes (a Newton step: 1/x̄² of a resonance line is
a parabola in Ω, whose vertex is the line centre), limited to ±1. The ratio makes the step
independent of the vibration amplitude (which varies by up to 90 %). While the middle filter is
persistently not the largest (the smoothed share of non-centred steps above ``search_when``),
ν searches: steps of ``search_gain``·Δ towards the larger outer envelope, or of the smaller
``reacquire_gain``·Δ once the tracker has been locked since the last restart (a noise-driven line
often looks off-centre for a while when the drive is weak; a full-speed search then ran ν several
per cent away, and the slow tracking gain took most of a second to bring it back). ν is clamped to
[f_min, f_max]; Δ and k_Φ are fixed fractions of ν (``delta_rel``, ``bandwidth_rel``).

The line's frequency is read off a band of its own rather than off ν: y, the input through a
flat band around ν (a Butterworth low-pass of cut-off ``band_rel``·ν, of order BAND_ORDER,
shifted up to ν), turns by 2π·f·T per sample, so f = arg⟨y·y*₋₁⟩/(2π·T) with ⟨⟩ an
exponential average over ``frequency_s`` (the power-weighted instantaneous frequency). The band
is flat where the line is: read off the three resonant filters' sum, the same average leaned
towards ν whenever ν sat off the line (ν held 3 % off a noise-driven line moved it by 0.24-0.29 %,
the flat band's by 0.15-0.17 %). A noise-driven line is a Lorentzian with wide tails, so what the band weights
there moves the reading: the vibration EMF follows the torsional velocity (eq. 14), whose
spectrum leans the line's centroid high, and its integral's leans it low by as much; f is the
mean of the two readings (the integral leaks below LEAK_REL·f_min). The band's image at −ν is
under 10⁻³ of the line and left in. f needs ν only to keep the line inside the band: ν's own
lag (about 0.3 s) and its excursions while the drive is weak stay out of f.

Lock (the paper's |u − x2'| ≤ ε, normalised): the middle filter holds a large share of the input
power (x̄2² ≥ ``power_share``·2·mean(u²)), its envelope is the largest of the three, the share of
non-centred steps is below ``lock_step``, and ν is not at a clamp. Once so locked since the last
restart, the tracker stays locked while f is within Δ of ν and the three filters together hold
that share of the power (a noise-driven line often looks off-centre to the envelopes for a while).
After a gap or NaN the filters restart (ν kept) and the next search is a full-speed one again.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.settings import settings_record, state_record
from pipeline.stage import Continuity

from .grid import grid_range, output_period
from .acquire import ACQUIRE_PROMINENCE, spectral_peak
from .resonators import (BAND_ORDER, band_poles, centre_step, line_to_background, line_width, poles,
                         side_poles, spread, tilt_lag)
from .settings import TrackerSettings

LEAK_REL = 0.1       # the band output's integral leaks below LEAK_REL·f_min (no drift at DC)
OFF_CENTRE_S = 0.05  # memory of the share of non-centred steps (search_when, lock_step)
SETTLE_TAUS = 2      # after a restart, lock waits two time constants of the resonant filters
LBR_LOCK = 4.0       # no lock on a line under 4 times its background (noise alone reads about 1)
RATE_PER_F_MAX = 8   # the filters' rate: at least 8·f_max (a decimation of the input)
WIDTH_S = 0.5        # memory of the line's width
READING_SETTLE = 3   # the reading averages from three of its band's time constants after a
                     # restart or a seed, and a seeded reading locks after as many again

#: the kernel's settings, from TrackerSettings and the input rate (records of type np.record, whose
#: fields read by name in Python as in numba)
TRACKER_SETTINGS = np.dtype((np.record, [
    ("step", np.int64),             # input samples between centre steps (step_s)
    ("out_period", np.int64),       # input samples per output sample
    ("dt", np.float64),             # sample interval, s
    ("f_min", np.float64),          # clamp of ν, Hz
    ("f_max", np.float64),
    ("delta_rel", np.float64),      # Δ/ν
    ("bandwidth_rel", np.float64),  # k_Φ/(2π·ν)
    ("gain", np.float64),           # a of eq. 20 while tracking, units of Δ
    ("search_gain", np.float64),    # step of the search, units of Δ
    ("reacquire_gain", np.float64), # step of a re-search once locked, units of Δ
    ("search_when", np.float64),    # share of non-centred steps above which ν searches
    ("lock_step", np.float64),      # share of non-centred steps below which lock is possible
    ("power_share", np.float64),    # share of the input power the middle filter holds if locked
    ("band_rel", np.float64),       # half-width of the reading band / ν
    ("ema_step", np.float64),       # per-step weight of the non-centred share's smoothing
    ("ema_power", np.float64),      # per-sample weight of the input power's smoothing
    ("ema_env", np.float64),        # per-sample weight of the envelope powers' smoothing
    ("ema_freq", np.float64),       # per-sample weight of the lag products' smoothing
    ("leak", np.float64),           # per-sample decay of the band output's integral
    ("settle_n", np.int64),         # samples lock waits after a restart
    ("ema_width", np.float64),      # per-output-sample weight of the line width's average
]))

#: the kernel's state
TRACKER_STATE = np.dtype((np.record, [
    ("nu", np.float64),                              # centre ν of the filters, Hz
    ("mean_square", np.float64),                     # smoothed input power mean(u²)
    ("off_centre", np.float64),                      # smoothed share of non-centred steps
    ("settle", np.int64),                            # samples left before lock is possible
    ("found", np.int64),                             # 1: locked since the last restart
    ("power", np.float64, (3,)),                     # smoothed envelope powers x̄1², x̄2², x̄3²
    ("z_re", np.float64, (3,)),                      # the resonant filters' states, real part
    ("z_im", np.float64, (3,)),                      # and imaginary part
    ("band", np.complex128, (BAND_ORDER,)),          # the reading band's section outputs
    ("band_int", np.complex128),                     # leaky integral of the band's output
    ("band_last", np.complex128),                    # the band's previous output y₋₁
    ("band_last_int", np.complex128),                # the integral's previous value
    ("lag", np.complex128),                          # smoothed lag product ⟨y·y*₋₁⟩
    ("lag_int", np.complex128),                      # the same of the integral
    ("band_power", np.float64),                      # ⟨|y|²⟩ over frequency_s: the reading band's power
    ("side", np.complex128, (2,)),                   # the side filters' outputs (low, high)
    ("side_power", np.float64, (2,)),                # their powers over frequency_s
    ("acquire_n", np.int64),                         # samples in the acquisition window
    ("seeded", np.int64),                            # 1: ν seeded (or locked) since the restart
    ("reading_age", np.int64),                       # samples since the reading's average restarted
    ("band_settle", np.int64),                       # samples the band's transient lasts then
    ("width", np.float64),                           # the line's half-width, averaged over WIDTH_S, Hz
]))


@njit(cache=True, nogil=True)
def _band_settle(nu, band_rel, dt):
    """Samples of READING_SETTLE time constants of the reading band at ν."""
    return int(math.ceil(READING_SETTLE / (2.0 * math.pi * band_rel * nu * dt)))


@njit(cache=True, nogil=True)
def restart(st, cfg):
    """After NaN input or a gap: the filters, the reading band, its lag products, the
    acquisition and the lock evidence start again (ν kept).

    Parameters
    ----------
    st : TRACKER_STATE record
        Updated: every field but ``nu``.
    cfg : TRACKER_SETTINGS record
        ``settle_n`` (the samples lock then waits), ``band_rel``, ``dt``.
    """
    st.z_re[:] = 0.0
    st.z_im[:] = 0.0
    st.band[:] = 0.0
    st.band_int = st.band_last = st.band_last_int = st.lag = st.lag_int = 0.0
    st.mean_square = st.band_power = 0.0
    st.side[:] = 0.0
    st.side_power[:] = 0.0
    st.acquire_n = st.seeded = st.reading_age = 0
    st.power[:] = 0.0
    st.off_centre = 1.0
    st.settle = cfg.settle_n
    st.band_settle = _band_settle(st.nu, cfg.band_rel, cfg.dt)
    st.found = 0


@njit(cache=True, nogil=True)
def _seeded(st, cfg):
    """ν was just set at the line (``st.nu``): tracked gently from here (found, centred), the
    reading's average to start afresh in the new band (once its transient is out)."""
    st.seeded = st.found = 1
    st.off_centre = 0.0
    st.reading_age = 0
    st.band_settle = _band_settle(st.nu, cfg.band_rel, cfg.dt)


@njit(cache=True, nogil=True, inline="always")
def _per_sample(st):
    """The scalars of ``st`` the kernel updates every sample (it keeps them in locals)."""
    return (st.mean_square, st.settle, st.band_int, st.band_last, st.band_last_int, st.lag,
            st.lag_int, st.band_power)


@njit(cache=True, nogil=True, error_model="numpy")
def tracker_kernel(u, start, settings, state, window):
    """Run the three filters and the reading band over ``u``; step ν on the step grid (eq. 18-20).

    Parameters
    ----------
    u : ndarray of float64
        Vibration samples, the first at global index ``start``; NaN/Inf restarts the filters.
    start : int
        Global index of ``u[0]``.
    settings : ndarray of one TRACKER_SETTINGS record
    state : ndarray of one TRACKER_STATE record
        Updated in place (every field; ``nu`` on the step grid ``index % step == 0``).

    Returns
    -------
    env : ndarray of float32, shape (3, n_out)
        The envelopes x̄1, x̄2, x̄3 on the output grid (``index % out_period == 0``).
    nu : ndarray of float64
        ν, Hz.
    frequency : ndarray of float64
        The line's frequency read off the band, Hz; NaN until the band has output.
    lock : ndarray of int32
        1 while locked.
    """
    cfg, st = settings[0], state[0]
    step, out_period, dt, f_min, f_max = cfg.step, cfg.out_period, cfg.dt, cfg.f_min, cfg.f_max
    delta_rel, bw_rel, band_rel = cfg.delta_rel, cfg.bandwidth_rel, cfg.band_rel
    ema_power, ema_env, ema_freq, leak = cfg.ema_power, cfg.ema_env, cfg.ema_freq, cfg.leak
    r_lock, power_share = cfg.lock_step, cfg.power_share
    first, stop = grid_range(start, start + len(u), out_period)
    n_out = stop - first
    env = np.empty((3, n_out), dtype=np.float32)
    nu_out = np.empty(n_out)
    f_out = np.empty(n_out)
    lock_out = np.empty(n_out, dtype=np.int32)
    spread_out = np.empty(n_out)
    lbr_out = np.empty(n_out)
    pr = np.empty(3)
    pi_ = np.empty(3)
    g = np.empty(3)
    e = np.empty(3)
    bp = np.empty(BAND_ORDER, dtype=np.complex128)
    bg = np.empty(BAND_ORDER, dtype=np.complex128)
    sp = np.empty(2, dtype=np.complex128)
    z_re, z_im, band, power, side, side_pow = st.z_re, st.z_im, st.band, st.power, st.side, st.side_power
    nu = st.nu
    # the per-sample scalars in locals for the loop (stored back at the end)
    msu, settle, y_int, y_last, y_last_int, lag, lag_int, b_pow = _per_sample(st)
    poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
    side_poles(nu, bw_rel, dt, sp)
    band_poles(nu, band_rel, dt, bp, bg)
    for k in range(len(u)):
        i = start + k
        x = u[k]
        if not np.isfinite(x):
            restart(st, cfg)
            msu, settle, y_int, y_last, y_last_int, lag, lag_int, b_pow = _per_sample(st)
        else:
            for q in range(3):
                re = pr[q] * z_re[q] - pi_[q] * z_im[q] + g[q] * x
                im = pr[q] * z_im[q] + pi_[q] * z_re[q]
                z_re[q] = re
                z_im[q] = im
            y = complex(x)
            for j in range(BAND_ORDER):  # the reading band's sections in cascade
                y = bp[j] * band[j] + bg[j] * y
                band[j] = y
            y_int = leak * y_int + dt * y
            if st.reading_age >= st.band_settle:  # the band's transient is out of the reading
                lag += ema_freq * (y * y_last.conjugate() - lag)
                lag_int += ema_freq * (y_int * y_last_int.conjugate() - lag_int)
            y_last = y
            y_last_int = y_int
            b_pow += ema_freq * (y.real * y.real + y.imag * y.imag - b_pow)
            for q in range(2):
                side[q] = sp[q] * side[q] + g[1] * x
                side_pow[q] += ema_freq * (side[q].real * side[q].real + side[q].imag * side[q].imag - side_pow[q])
            st.reading_age += 1
            msu += ema_power * (x * x - msu)
            for q in range(3):
                power[q] += ema_env * (4.0 * (z_re[q] * z_re[q] + z_im[q] * z_im[q]) - power[q])
            if settle > 0:
                settle -= 1
            if st.seeded == 0 and len(window) > 0:  # the acquisition window (acquire.py)
                window[st.acquire_n] = x
                st.acquire_n += 1
                if st.acquire_n == len(window):
                    f_peak, prominence = spectral_peak(window, dt, f_min, f_max)
                    st.acquire_n = 0  # not prominent: the next window
                    if prominence >= ACQUIRE_PROMINENCE:  # ν starts at the line, tracked gently
                        nu = st.nu = min(max(f_peak, f_min), f_max)
                        _seeded(st, cfg)
                        lag = lag_int = 0.0  # the reading starts afresh in its new band
                        poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
                        side_poles(nu, bw_rel, dt, sp)
                        band_poles(nu, band_rel, dt, bp, bg)
        for q in range(3):
            e[q] = math.sqrt(power[q])
        if i % step == 0 and settle == 0 and power[0] > 0.0 and power[1] > 0.0 and power[2] > 0.0:
            move, centred = centre_step(power[0], power[1], power[2])
            st.off_centre += cfg.ema_step * ((0.0 if centred else 1.0) - st.off_centre)
            if st.off_centre > cfg.search_when:  # once locked, a lost line is searched for gently
                a = cfg.reacquire_gain if st.found > 0 else cfg.search_gain
            else:
                a = cfg.gain
            nu = min(max(nu + a * delta_rel * nu * move, f_min), f_max)  # eq. 20 and the clamp
            st.nu = nu
            poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
            side_poles(nu, bw_rel, dt, sp)
            band_poles(nu, band_rel, dt, bp, bg)
        if i % out_period == 0:
            m = i // out_period - first
            for q in range(3):
                env[q, m] = e[q]
            nu_out[m] = nu
            own = lag - tilt_lag(side_pow, nu, band_rel, bw_rel, dt)  # the band's reading, untilted
            f = (cmath.phase(own) + cmath.phase(lag_int)) / (4.0 * math.pi * dt) if lag != 0.0 else np.nan
            f_out[m] = f
            settled = settle == 0 and f_min < nu < f_max
            locked = (settled and st.off_centre < r_lock and e[1] >= e[0] and e[1] >= e[2]
                      and e[1] * e[1] >= power_share * 2.0 * msu)
            if not locked and settled and st.found > 0:  # the line still within a spacing of ν
                locked = (abs(f / nu - 1.0) < delta_rel
                          and e[0] * e[0] + e[1] * e[1] + e[2] * e[2] >= power_share * 2.0 * msu)
            lbr = line_to_background(b_pow, side_pow, nu, band_rel, bw_rel)
            if (st.seeded == 0 and len(window) > 0 and st.reading_age >= 2 * st.band_settle
                    and lbr >= LBR_LOCK and f == f):
                nu = st.nu = min(max(f, f_min), f_max)  # the band holds the line: ν seeded from it
                _seeded(st, cfg)
                lag = lag_int = 0.0
                poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
                side_poles(nu, bw_rel, dt, sp)
                band_poles(nu, band_rel, dt, bp, bg)
            if not locked and st.seeded > 0 and st.reading_age >= 2 * st.band_settle:
                locked = abs(f / nu - 1.0) < delta_rel and lbr >= LBR_LOCK  # the reading, seeded
            locked = locked and lbr >= LBR_LOCK
            lock_out[m] = 1 if locked else 0
            if locked:
                st.found = st.seeded = 1
            if settle == 0 and power[0] > 0.0 and power[1] > 0.0 and power[2] > 0.0:
                w = line_width(power[0], power[1], power[2], nu, delta_rel, bw_rel)
                if w == w:
                    st.width = w if st.width != st.width else st.width + cfg.ema_width * (w - st.width)
            spread_out[m] = spread(st.width, f, lbr) if locked else np.nan
            lbr_out[m] = lbr
    st.mean_square, st.settle, st.band_int, st.band_last = msu, settle, y_int, y_last
    st.band_last_int, st.lag, st.lag_int = y_last_int, lag, lag_int
    st.band_power = b_pow
    return env, nu_out, f_out, lock_out, spread_out, lbr_out


class FrequencyTracker(Stage):
    """vibration component -> envelopes, ν (Hz), line frequency (Hz), lock, the reading's
    spread (Hz; NaN when unlocked) and the line-to-background ratio, at the output rate;
    ``prefix`` heads the output names. The input is an EMF (V) or the phase route's twist rate
    (rad/s)."""

    def __init__(self, vibration: str, prefix: str, settings: TrackerSettings, *,
                 output_rate_hz: float):
        self.inputs = (vibration,)
        self.outputs = tuple(f"{prefix}/{n}" for n in ("env_low", "env_mid", "env_high", "nu",
                                                        "frequency", "lock", "spread", "lbr"))
        self.settings, self.out_rate = settings, output_rate_hz
        # the kernel's settings and state as the one-element arrays of their records: numba types an array argument fast, a record slowly
        self.state = state_record(TRACKER_STATE, nu=settings.f_start_hz, off_centre=1.0, width=np.nan).base
        self.rate = None
        self.continuity = Continuity()

    def _setup(self, fs: float) -> None:
        s = self.settings
        self.rate = fs
        period = output_period(fs, self.out_rate)
        # the filters run on every decim-th sample: at least RATE_PER_F_MAX·f_max (the input is
        # low-passed at twice f_max), on the output grid
        self.decim = max(d for d in range(1, period + 1)
                         if period % d == 0 and fs / d >= RATE_PER_F_MAX * s.f_max_hz or d == 1)
        fs = fs / self.decim
        tau = 1.0 / (math.pi * s.bandwidth_rel * s.f_start_hz)  # the filters' time constant
        self.cfg = settings_record(
            TRACKER_SETTINGS, step=max(1, round(s.step_s * fs)), out_period=period // self.decim,
            dt=1.0 / fs, f_min=s.f_min_hz, f_max=s.f_max_hz, delta_rel=s.delta_rel,
            bandwidth_rel=s.bandwidth_rel, gain=s.gain, search_gain=s.search_gain,
            reacquire_gain=s.reacquire_gain, search_when=s.search_when, lock_step=s.lock_step,
            power_share=s.power_share, band_rel=s.band_rel,
            ema_step=1.0 - math.exp(-s.step_s / OFF_CENTRE_S),
            ema_power=1.0 - math.exp(-1.0 / (tau * fs)),
            ema_env=1.0 - math.exp(-1.0 / (s.envelope_s * fs)),
            ema_freq=1.0 - math.exp(-1.0 / (s.frequency_s * fs)),
            leak=math.exp(-2.0 * math.pi * LEAK_REL * s.f_min_hz / fs),
            settle_n=int(math.ceil(SETTLE_TAUS * tau * fs)),
            ema_width=1.0 - math.exp(-1.0 / (WIDTH_S * self.out_rate))).base
        restart(self.state[0], self.cfg[0])
        self.period = period
        self.window = np.zeros(int(round(s.acquire_s * fs)))

    def process(self, chunk: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(chunk.rate_hz)
        if self.continuity.gap(chunk):
            restart(self.state[0], self.cfg[0])  # a gap
        d = self.decim
        first = -(-chunk.start // d) * d
        x = chunk.samples[first - chunk.start::d].astype(np.float64)
        env, nu, freq, lock, spread, lbr = tracker_kernel(x, first // d, self.cfg, self.state, self.window)
        first_out, _ = grid_range(chunk.start, chunk.stop, self.period)
        r = self.rate / self.period
        units = (chunk.unit, chunk.unit, chunk.unit, "Hz", "Hz", "", "Hz", "")
        data = (env[0], env[1], env[2], nu, freq, lock, spread, lbr)
        return [chunk.derive(x, signal=name, start=first_out, rate_hz=r, unit=u)
                for name, x, u in zip(self.outputs, data, units)]
