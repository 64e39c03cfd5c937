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
from .settings import TrackerSettings

BAND_ORDER = 4       # order of the reading band's Butterworth low-pass: flat over the line
LEAK_REL = 0.1       # the band output's integral leaks below LEAK_REL·f_min (no drift at DC)
OFF_CENTRE_S = 0.05  # memory of the share of non-centred steps (search_when, lock_step)
SETTLE_TAUS = 2      # after a restart, lock waits two time constants of the resonant filters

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
]))


@njit(cache=True, error_model="numpy")
def _centre_step(p1, p2, p3):
    """Step of ν in units of Δ from the three smoothed envelope powers, and whether centred.

    The powers sample a resonance line through the filters: for a Lorentzian line 1/P is a
    parabola in Ω, whose vertex is the line's centre. The step is that vertex's offset (a
    Newton step on the envelope difference of eq. 19, whose curvature normalises away the
    vibration amplitude), limited to ±1; if the middle filter is not the peak, one full Δ
    towards the larger outer envelope (the search of fig. 4), reported as not centred.

    Parameters
    ----------
    p1, p2, p3 : float
        The smoothed envelope powers x̄1², x̄2², x̄3² (each > 0).

    Returns
    -------
    move : float
        The step of ν in units of Δ, −1 … 1.
    centred : bool
        Whether the middle filter is the peak and the vertex lies within ±Δ of ν.
    """
    y1, y2, y3 = 1.0 / p1, 1.0 / p2, 1.0 / p3
    curv = y1 - 2.0 * y2 + y3
    if curv > 0.0:
        v = 0.5 * (y1 - y3) / curv
        if -1.0 <= v <= 1.0:
            return v, True
    return (1.0 if p3 > p1 else -1.0), False


@njit(cache=True, error_model="numpy")
def _poles(nu, delta_rel, bw_rel, dt, pr, pi_, g):
    """The three filters' poles r·e^{iΩT} and input gains 1 − r around ν (eq. 18,
    impulse-invariant; Ω = ν·(1 + (q − 1)·``delta_rel``), r = e^{−π·``bw_rel``·ν·T}).

    Parameters
    ----------
    nu : float
        The centre ν, Hz.
    delta_rel, bw_rel : float
        Δ/ν and k_Φ/(2π·ν).
    dt : float
        The sample interval T, s.
    pr, pi_, g : ndarray of float64, len 3
        Written: the poles' real and imaginary parts and the gains, low filter first.
    """
    r = math.exp(-math.pi * bw_rel * nu * dt)
    for q in range(3):
        om = nu * (1.0 + (q - 1) * delta_rel)
        pr[q] = r * math.cos(2.0 * math.pi * om * dt)
        pi_[q] = r * math.sin(2.0 * math.pi * om * dt)
        g[q] = 1.0 - r


@njit(cache=True, error_model="numpy")
def _band_poles(nu, band_rel, dt, bp, bg):
    """The reading band: a Butterworth low-pass of cut-off ``band_rel``·ν shifted up to ν, as
    BAND_ORDER complex one-pole sections, each of unit gain at ν.

    Parameters
    ----------
    nu : float
        The centre ν, Hz.
    band_rel : float
        The cut-off over ν.
    dt : float
        The sample interval T, s.
    bp, bg : ndarray of complex128, len BAND_ORDER
        Written: the sections' impulse-invariant poles and input gains.
    """
    wc, rot = 2.0 * math.pi * band_rel * nu, 2.0j * math.pi * nu
    for k in range(BAND_ORDER):
        s = wc * cmath.exp(1j * math.pi * (2 * k + BAND_ORDER + 1) / (2 * BAND_ORDER)) + rot
        bp[k] = cmath.exp(s * dt)
        bg[k] = 1.0 - bp[k] * cmath.exp(-rot * dt)


@njit(cache=True)
def restart(st, settle_n):
    """After NaN input or a gap: the filters, the reading band, its lag products and the lock
    evidence start again (ν kept).

    Parameters
    ----------
    st : TRACKER_STATE record
        Updated: every field but ``nu``.
    settle_n : int
        Samples lock then waits (``settle``).
    """
    st.z_re[:] = 0.0
    st.z_im[:] = 0.0
    st.band[:] = 0.0
    st.band_int = st.band_last = st.band_last_int = st.lag = st.lag_int = 0.0
    st.mean_square = 0.0
    st.power[:] = 0.0
    st.off_centre = 1.0
    st.settle = settle_n
    st.found = 0


@njit(cache=True, inline="always")
def _per_sample(st):
    """The scalars of ``st`` the kernel updates every sample (it keeps them in locals)."""
    return (st.mean_square, st.settle, st.band_int, st.band_last, st.band_last_int, st.lag,
            st.lag_int)


@njit(cache=True, error_model="numpy")
def tracker_kernel(u, start, settings, state):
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
    delta_rel, bw_rel, band_rel, settle_n = cfg.delta_rel, cfg.bandwidth_rel, cfg.band_rel, cfg.settle_n
    ema_power, ema_env, ema_freq, leak = cfg.ema_power, cfg.ema_env, cfg.ema_freq, cfg.leak
    r_lock, power_share = cfg.lock_step, cfg.power_share
    first, stop = grid_range(start, start + len(u), out_period)
    n_out = stop - first
    env = np.empty((3, n_out), dtype=np.float32)
    nu_out = np.empty(n_out)
    f_out = np.empty(n_out)
    lock_out = np.empty(n_out, dtype=np.int32)
    pr = np.empty(3)
    pi_ = np.empty(3)
    g = np.empty(3)
    e = np.empty(3)
    bp = np.empty(BAND_ORDER, dtype=np.complex128)
    bg = np.empty(BAND_ORDER, dtype=np.complex128)
    z_re, z_im, band, power = st.z_re, st.z_im, st.band, st.power
    nu = st.nu
    # the per-sample scalars in locals for the loop (stored back at the end)
    msu, settle, y_int, y_last, y_last_int, lag, lag_int = _per_sample(st)
    _poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
    _band_poles(nu, band_rel, dt, bp, bg)
    for k in range(len(u)):
        i = start + k
        x = u[k]
        if not np.isfinite(x):
            restart(st, settle_n)
            msu, settle, y_int, y_last, y_last_int, lag, lag_int = _per_sample(st)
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
            lag += ema_freq * (y * y_last.conjugate() - lag)
            lag_int += ema_freq * (y_int * y_last_int.conjugate() - lag_int)
            y_last = y
            y_last_int = y_int
            msu += ema_power * (x * x - msu)
            for q in range(3):
                power[q] += ema_env * (4.0 * (z_re[q] * z_re[q] + z_im[q] * z_im[q]) - power[q])
            if settle > 0:
                settle -= 1
        for q in range(3):
            e[q] = math.sqrt(power[q])
        if i % step == 0 and settle == 0 and power[0] > 0.0 and power[1] > 0.0 and power[2] > 0.0:
            move, centred = _centre_step(power[0], power[1], power[2])
            st.off_centre += cfg.ema_step * ((0.0 if centred else 1.0) - st.off_centre)
            if st.off_centre > cfg.search_when:  # once locked, a lost line is searched for gently
                a = cfg.reacquire_gain if st.found > 0 else cfg.search_gain
            else:
                a = cfg.gain
            nu = min(max(nu + a * delta_rel * nu * move, f_min), f_max)  # eq. 20 and the clamp
            st.nu = nu
            _poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
            _band_poles(nu, band_rel, dt, bp, bg)
        if i % out_period == 0:
            m = i // out_period - first
            for q in range(3):
                env[q, m] = e[q]
            nu_out[m] = nu
            f = (cmath.phase(lag) + cmath.phase(lag_int)) / (4.0 * math.pi * dt) if lag != 0.0 else np.nan
            f_out[m] = f
            settled = settle == 0 and f_min < nu < f_max
            locked = (settled and st.off_centre < r_lock and e[1] >= e[0] and e[1] >= e[2]
                      and e[1] * e[1] >= power_share * 2.0 * msu)
            if not locked and settled and st.found > 0:  # the line still within a spacing of ν
                locked = (abs(f / nu - 1.0) < delta_rel
                          and e[0] * e[0] + e[1] * e[1] + e[2] * e[2] >= power_share * 2.0 * msu)
            lock_out[m] = 1 if locked else 0
            if locked:
                st.found = 1
    st.mean_square, st.settle, st.band_int, st.band_last = msu, settle, y_int, y_last
    st.band_last_int, st.lag, st.lag_int = y_last_int, lag, lag_int
    return env, nu_out, f_out, lock_out


class FrequencyTracker(Stage):
    """vibration component -> envelopes, ν (Hz), line frequency (Hz) and lock of one sensor, at
    the output rate; ``prefix`` heads the output names."""

    def __init__(self, vibration: str, prefix: str, settings: TrackerSettings, *,
                 output_rate_hz: float):
        self.inputs = (vibration,)
        self.outputs = tuple(f"{prefix}/{n}" for n in ("env_low", "env_mid", "env_high", "nu",
                                                            "frequency", "lock"))
        self.settings, self.out_rate = settings, output_rate_hz
        # the kernel's settings and state as the one-element arrays of their records: numba types an array argument fast, a record slowly
        self.state = state_record(TRACKER_STATE, nu=settings.f_start_hz, off_centre=1.0).base
        self.rate = None
        self.continuity = Continuity()

    def _setup(self, fs: float) -> None:
        s = self.settings
        self.rate = fs
        tau = 1.0 / (math.pi * s.bandwidth_rel * s.f_start_hz)  # the filters' time constant
        self.cfg = settings_record(
            TRACKER_SETTINGS, step=max(1, round(s.step_s * fs)), out_period=output_period(fs, self.out_rate),
            dt=1.0 / fs, f_min=s.f_min_hz, f_max=s.f_max_hz, delta_rel=s.delta_rel,
            bandwidth_rel=s.bandwidth_rel, gain=s.gain, search_gain=s.search_gain,
            reacquire_gain=s.reacquire_gain, search_when=s.search_when, lock_step=s.lock_step,
            power_share=s.power_share, band_rel=s.band_rel,
            ema_step=1.0 - math.exp(-s.step_s / OFF_CENTRE_S),
            ema_power=1.0 - math.exp(-1.0 / (tau * fs)),
            ema_env=1.0 - math.exp(-1.0 / (s.envelope_s * fs)),
            ema_freq=1.0 - math.exp(-1.0 / (s.frequency_s * fs)),
            leak=math.exp(-2.0 * math.pi * LEAK_REL * s.f_min_hz / fs),
            settle_n=int(math.ceil(SETTLE_TAUS * tau * fs))).base
        self.state[0].settle = self.cfg[0].settle_n
        self.period = int(self.cfg[0].out_period)

    def process(self, chunk: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(chunk.rate_hz)
        if self.continuity.gap(chunk):
            restart(self.state[0], self.cfg[0].settle_n)  # a gap
        env, nu, freq, lock = tracker_kernel(chunk.samples.astype(np.float64), chunk.start,
                                             self.cfg, self.state)
        first, _ = grid_range(chunk.start, chunk.stop, self.period)
        r = self.rate / self.period
        units = ("V", "V", "V", "Hz", "Hz", "")
        data = (env[0], env[1], env[2], nu, freq, lock)
        return [chunk.derive(x, signal=name, start=first, rate_hz=r, unit=u)
                for name, x, u in zip(self.outputs, data, units)]
