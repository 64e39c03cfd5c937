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
from pipeline.errors import UserError

from .grid import grid_range

# scalar state; z (3 complex) is a (3, 2) array
NU, MSU, EMA_R, SETTLE, P1, P2, P3, FOUND = range(8)
# the reading band's complex state: its four sections, the integral of its output, the last
# output and integral, and their smoothed lag products
B_SECTIONS, B_INT, B_LAST, B_LAST_INT, B_RV, B_RX = 0, 4, 5, 6, 7, 8
BAND_STATE = 9
BAND_ORDER = 4
LEAK_REL = 0.1


@njit(cache=True, error_model="numpy")
def _centre_step(p1, p2, p3):
    """Step of ν in units of Δ from the three smoothed envelope powers, and whether centred.

    The powers sample a resonance line through the filters: for a Lorentzian line 1/P is a
    parabola in Ω, whose vertex is the line's centre. The step is that vertex's offset (a
    Newton step on the envelope difference of eq. 19, whose curvature normalises away the
    vibration amplitude), limited to ±1; if the middle filter is not the peak, one full Δ
    towards the larger outer envelope (the search of fig. 4), reported as not centred.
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
    """The three filters' poles r·e^{iΩT} (real, imaginary) and input gains 1 − r around ``nu``."""
    r = math.exp(-math.pi * bw_rel * nu * dt)
    for q in range(3):
        om = nu * (1.0 + (q - 1) * delta_rel)
        pr[q] = r * math.cos(2.0 * math.pi * om * dt)
        pi_[q] = r * math.sin(2.0 * math.pi * om * dt)
        g[q] = 1.0 - r


@njit(cache=True, error_model="numpy")
def _band_poles(nu, band_rel, dt, bp, bg):
    """The reading band: a Butterworth low-pass of cut-off ``band_rel``·ν shifted up to ν, as
    BAND_ORDER complex one-pole sections (impulse-invariant poles ``bp``), each of unit gain at ν."""
    wc, rot = 2.0 * math.pi * band_rel * nu, 2.0j * math.pi * nu
    for k in range(BAND_ORDER):
        s = wc * cmath.exp(1j * math.pi * (2 * k + BAND_ORDER + 1) / (2 * BAND_ORDER)) + rot
        bp[k] = cmath.exp(s * dt)
        bg[k] = 1.0 - bp[k] * cmath.exp(-rot * dt)


@njit(cache=True)
def restart(st, z, band, settle_n):
    """After NaN input or a gap: ν kept; the filters, the reading band, its lag products and the
    lock evidence start again, and lock waits ``settle_n`` samples."""
    z[:, :] = 0.0
    band[:] = 0.0
    st[MSU] = 0.0
    st[P1:P3 + 1] = 0.0
    st[EMA_R] = 1.0
    st[SETTLE] = settle_n
    st[FOUND] = 0.0


@njit(cache=True, error_model="numpy")
def tracker_kernel(u, start, step, out_period, st, z, band, dt, f_min, f_max, delta_rel, bw_rel,
                   gain, search_gain, search_when, r_lock, power_share, ema_step, ema_power,
                   ema_env, settle_n, reacquire_gain, ema_freq, band_rel, leak):
    """Run the three filters over ``u`` (from index ``start``); update ν on the step grid.

    Returns, on the output grid (``index % out_period == 0``): the envelopes x̄1, x̄2, x̄3, ν (Hz),
    the line's frequency (Hz; NaN until the filters have output) and the lock indicator (0/1).
    """
    first = -(-start // out_period)
    n_out = -(-(start + len(u)) // out_period) - first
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
    nu = st[NU]
    _poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
    _band_poles(nu, band_rel, dt, bp, bg)
    for k in range(len(u)):
        i = start + k
        x = u[k]
        if not np.isfinite(x):
            restart(st, z, band, settle_n)
        else:
            for q in range(3):
                re = pr[q] * z[q, 0] - pi_[q] * z[q, 1] + g[q] * x
                im = pr[q] * z[q, 1] + pi_[q] * z[q, 0]
                z[q, 0] = re
                z[q, 1] = im
            y = complex(x)
            for j in range(BAND_ORDER):  # the reading band's sections in cascade
                y = bp[j] * band[B_SECTIONS + j] + bg[j] * y
                band[B_SECTIONS + j] = y
            yx = leak * band[B_INT] + dt * y
            band[B_INT] = yx
            band[B_RV] += ema_freq * (y * band[B_LAST].conjugate() - band[B_RV])
            band[B_RX] += ema_freq * (yx * band[B_LAST_INT].conjugate() - band[B_RX])
            band[B_LAST] = y
            band[B_LAST_INT] = yx
            st[MSU] += ema_power * (x * x - st[MSU])
            for q in range(3):
                st[P1 + q] += ema_env * (4.0 * (z[q, 0] * z[q, 0] + z[q, 1] * z[q, 1]) - st[P1 + q])
            if st[SETTLE] > 0:
                st[SETTLE] -= 1
        for q in range(3):
            e[q] = math.sqrt(st[P1 + q])
        if i % step == 0 and st[SETTLE] == 0 and st[P1] > 0.0 and st[P2] > 0.0 and st[P3] > 0.0:
            move, centred = _centre_step(st[P1], st[P2], st[P3])
            st[EMA_R] += ema_step * ((0.0 if centred else 1.0) - st[EMA_R])
            if st[EMA_R] > search_when:  # once locked, a lost line is searched for gently
                a = reacquire_gain if st[FOUND] > 0 else search_gain
            else:
                a = gain
            nu = min(max(nu + a * delta_rel * nu * move, f_min), f_max)  # eq. 20 and the clamp
            st[NU] = nu
            _poles(nu, delta_rel, bw_rel, dt, pr, pi_, g)
            _band_poles(nu, band_rel, dt, bp, bg)
        if i % out_period == 0:
            m = i // out_period - first
            for q in range(3):
                env[q, m] = e[q]
            nu_out[m] = nu
            rv, rx = band[B_RV], band[B_RX]
            f = (cmath.phase(rv) + cmath.phase(rx)) / (4.0 * math.pi * dt) if rv != 0.0 else np.nan
            f_out[m] = f
            settled = st[SETTLE] == 0 and f_min < nu < f_max
            locked = (settled and st[EMA_R] < r_lock and e[1] >= e[0] and e[1] >= e[2]
                      and e[1] * e[1] >= power_share * 2.0 * st[MSU])
            if not locked and settled and st[FOUND] > 0:  # the line still within a spacing of ν
                locked = (abs(f / nu - 1.0) < delta_rel
                          and e[0] * e[0] + e[1] * e[1] + e[2] * e[2] >= power_share * 2.0 * st[MSU])
            lock_out[m] = 1 if locked else 0
            if locked:
                st[FOUND] = 1.0
    return env, nu_out, f_out, lock_out


class FrequencyTracker(Stage):
    """vibration component -> envelopes, ν (Hz) and lock of one sensor, at the output rate."""

    def __init__(self, vibration: str, prefix: str, *, f_min_hz: float, f_max_hz: float,
                 f_init_hz: float, output_rate_hz: float, delta_rel: float = 0.065,
                 bandwidth_rel: float = 0.065, gain: float = 0.016, search_gain: float = 0.1,
                 reacquire_gain: float = 0.02, search_when: float = 0.8, step_s: float = 0.005,
                 envelope_s: float = 0.04, lock_step: float = 0.2, power_share: float = 0.25,
                 frequency_s: float = 0.1, band_rel: float = 0.2):
        self.inputs = (vibration,)
        self.outputs = tuple(f"{prefix}/{n}" for n in ("env_low", "env_mid", "env_high", "nu",
                                                            "frequency", "lock"))
        self.f_min, self.f_max, self.out_rate = f_min_hz, f_max_hz, output_rate_hz
        self.delta_rel, self.bw_rel, self.gain, self.step_s = delta_rel, bandwidth_rel, gain, step_s
        self.search_gain, self.search_when, self.envelope_s = search_gain, search_when, envelope_s
        self.r_lock, self.power_share, self.reacquire_gain = lock_step, power_share, reacquire_gain
        self.frequency_s, self.band_rel = frequency_s, band_rel
        self.st = np.zeros(8)
        self.st[NU], self.st[EMA_R] = f_init_hz, 1.0
        self.z = np.zeros((3, 2))
        self.band = np.zeros(BAND_STATE, dtype=np.complex128)
        self.rate = None
        self.next_start = None

    def _setup(self, fs: float) -> None:
        self.rate = fs
        p = fs / self.out_rate
        if not float(p).is_integer():
            raise UserError(f"tracker: output rate {self.out_rate} Hz does not divide {fs} Hz")
        self.out_period = int(p)
        self.step = max(1, round(self.step_s * fs))
        self.ema_step = 1.0 - math.exp(-self.step_s / 0.05)  # |step| smoothed over 50 ms
        tau = 1.0 / (math.pi * self.bw_rel * self.st[NU])  # the filters' time constant
        self.ema_power = 1.0 - math.exp(-1.0 / (tau * fs))
        self.ema_env = 1.0 - math.exp(-1.0 / (self.envelope_s * fs))
        self.settle_n = int(math.ceil(2 * tau * fs))
        self.ema_freq = 1.0 - math.exp(-1.0 / (self.frequency_s * fs))
        self.leak = math.exp(-2.0 * math.pi * LEAK_REL * self.f_min / fs)
        self.st[SETTLE] = self.settle_n

    def process(self, chunk: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(chunk.rate_hz)
        if len(chunk) and self.next_start is not None and chunk.start != self.next_start:
            restart(self.st, self.z, self.band, self.settle_n)  # a gap
        if len(chunk):
            self.next_start = chunk.stop
        env, nu, freq, lock = tracker_kernel(
            chunk.samples.astype(np.float64), chunk.start, self.step, self.out_period, self.st,
            self.z, self.band, 1.0 / self.rate, self.f_min, self.f_max, self.delta_rel, self.bw_rel,
            self.gain, self.search_gain, self.search_when, self.r_lock, self.power_share,
            self.ema_step, self.ema_power, self.ema_env, self.settle_n, self.reacquire_gain,
            self.ema_freq, self.band_rel, self.leak)
        first, _ = grid_range(chunk.start, chunk.stop, self.out_period)
        r = self.rate / self.out_period
        units = ("V", "V", "V", "Hz", "Hz", "")
        data = (env[0], env[1], env[2], nu, freq, lock)
        return [chunk.derive(x, signal=name, start=first, rate_hz=r, unit=u)
                for name, x, u in zip(self.outputs, data, units)]
