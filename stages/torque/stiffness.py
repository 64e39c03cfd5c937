"""Stiffness as the slow quantity it is: the routes' line readings fused and tracked by a Kalman
filter, with a fixed-lag smoother for the zero-lag replay reading (seed 000, eq. 22).

Every ``measure_s`` on the global grid each locked route (the two sensors' vibration EMF and the
phase route's twist rate) gives its line frequency f_r, read over the tracker's memory τ
(``frequency_s``). A noise-driven line of half-width γ is known over a time T only to
σ_f² = γ/(2π·T) (the Cramér–Rao floor √(ζ/(2π·f·T)) in relative terms); readings every Δ carry
Δ's worth of that information, so each gets the variance γ_r/(2π·Δ), γ_r the line's half-width
read off that route's envelopes (``resonators.line_width``, averaged over WIDTH_S), widened by
the background: ×(1 + LBR_WEIGHT/(ρ_r − 1)) for its line-to-background ratio ρ_r. The routes
see one realisation of the line, so their inverse-variance mean is taken with the least of
their variances, not their sum.

The frequency follows a random walk of relative rate ``rate_per_sqrt_s``/2 (the stiffness's,
c ∝ f²): the causal reading is the filter's, the replay reading its Rauch–Tung–Striebel
smoothing over the readings up to ``lag_s`` ahead. A reading is placed τ before its epoch (the
centre of its exponential memory). Both are valid while a reading lies within ``hold_s`` (the
smoother looks both ways); no reading for 1 s says so once (a ``cannot_measure`` diagnostic)
with the routes' line-to-background ratios. Then c = (2π·f)²/k_J (eq. 22).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.chunk import NS_PER_S, index_to_ns
from pipeline.diagnostics import Diagnostic
from pipeline.settings import settings_record, state_record

from .kalman import EPOCH, smooth_back, start, step
from .model import stiffness
from .settings import StiffnessSettings

ROUTES = ("gearbox", "turbine", "phase")
INPUTS = ("frequency", "spread", "lbr")   # per route, in this order (lbr for the diagnostic)
SILENT_S = 1.0         # no reading for this long: cannot measure (said once)
SLOPE_PRIOR = 0.02     # the stiffness's drift before any reading: 2 %/s (standard deviation)

STIFFNESS_SETTINGS = np.dtype((np.record, [
    ("epoch", np.int64),       # output samples between readings (measure_s)
    ("dt", np.float64),        # the epochs' interval, s
    ("out_dt", np.float64),    # the output samples' interval, s
    ("q_level", np.float64),   # relative random-walk rate of the frequency's level, 1/√s
    ("q_slope", np.float64),   # ... and of its slope, 1/(s·√s)
    ("slope_sd", np.float64),  # the slope's deviation before any reading, relative, 1/s
    ("shift", np.int64),       # output samples a reading lies before its epoch (τ)
    ("lag", np.int64),         # output samples the smoothed reading lags (lag_s)
    ("hold", np.int64),        # output samples a reading keeps the readings valid (hold_s)
    ("silent", np.int64),      # output samples without a reading that cannot measure
    ("smooth", np.int64),      # 1: emit the smoothed reading too
]))

STIFFNESS_STATE = np.dtype((np.record, [
    ("count", np.int64),          # epochs stored since the first reading (the newest: the filter)
    ("last_epoch", np.int64),     # output index of the last epoch (−1: none)
    ("last_reading", np.int64),   # output index of the last reading (−1: none)
    ("first", np.int64),          # output index of the first sample (−1: none yet)
    ("told", np.int64),           # 1: the present silence was said
    ("next_out", np.int64),       # the next smoothed output index
    ("cursor", np.int64),         # the epoch at or before the last smoothed output
]))


def ring_epochs(cfg) -> int:
    """Epochs the smoother keeps: its lag, the hold and the shift, and some to spare."""
    return int(math.ceil((cfg.lag + cfg.hold + cfg.shift) / cfg.epoch)) + 4


@njit(cache=True, nogil=True, error_model="numpy")
def _reading(inputs, m):
    """The fused reading of output sample ``m`` of ``inputs`` (routes × INPUTS rows): (f, var),
    var the least of the routes' spreads (Hz); NaN if no route reads the line."""
    num = den = 0.0
    var = np.inf
    for r in range(3):
        f, spread = inputs[3 * r, m], inputs[3 * r + 1, m]
        if f == f and spread == spread:
            num += f / spread
            den += 1.0 / spread
            var = min(var, spread)
    if den == 0.0:
        return np.nan, np.nan
    return num / den, var


@njit(cache=True, nogil=True, error_model="numpy")
def _epoch(st, cfg, ring, i, f, var):
    """The filter's step at epoch ``i`` (``kalman.py``; the reading ``f`` of variance
    ``var``/(2π·Δ) if finite), stored in the ring, and the ring's backward pass."""
    n = len(ring)
    r = var / (2.0 * math.pi * cfg.dt)
    e = ring[st.count % n]
    if st.count == 0:
        if f != f:
            return
        start(e, f, r, cfg.slope_sd * f)
    else:
        step(ring[(st.count - 1) % n], e, (i - st.last_epoch) * cfg.out_dt, cfg.q_level,
             cfg.q_slope, f, r)
    e.t, e.read = i - cfg.shift, 1 if f == f else 0
    st.count += 1
    st.last_epoch = i
    if f == f:
        st.last_reading = i
    for back in range(1, min(st.count, n)):   # Rauch–Tung–Striebel, newest to oldest
        a, b = ring[(st.count - 1 - back) % n], ring[(st.count - back) % n]
        smooth_back(a, b, (b.t - a.t) * cfg.out_dt)


@njit(cache=True, nogil=True, error_model="numpy")
def _smoothed(st, cfg, ring, j):
    """The smoothed frequency at output index ``j`` (linear between the epochs around it, along
    the slope beyond them) and whether a reading lies within ``hold`` of it. The epochs around
    it are found from ``st.cursor`` on (``j`` never decreases)."""
    n, count = len(ring), st.count
    if count == 0:
        return np.nan, 0
    oldest = max(0, count - n)
    q = min(max(st.cursor, oldest), count - 1)
    while q + 1 < count and ring[(q + 1) % n].t <= j:
        q += 1
    st.cursor = q
    a = ring[q % n]
    if j < a.t:     # before the oldest epoch kept
        f = a.s0        # its level: no slope extrapolated backwards
    elif q + 1 < count:
        b = ring[(q + 1) % n]
        f = a.s0 + (b.s0 - a.s0) * (j - a.t) / (b.t - a.t)
    else:           # beyond the newest
        f = a.s0 + a.s1 * (j - a.t) * cfg.out_dt
    for back in range(q, oldest - 1, -1):   # the nearest readings either side
        e = ring[back % n]
        if j - e.t > cfg.hold:
            break
        if e.read > 0:
            return f, 1
    for ahead in range(q + 1, count):
        e = ring[ahead % n]
        if e.t - j > cfg.hold:
            break
        if e.read > 0:
            return f, 1
    return np.nan, 0


@njit(cache=True, nogil=True, error_model="numpy")
def stiffness_kernel(inputs, start, settings, state, ring):
    """Fuse, filter and smooth the routes' readings over output samples ``start`` on.

    Parameters
    ----------
    inputs : ndarray of float64, shape (9, n)
        Per route (ROUTES) its frequency (Hz), the reading's spread (Hz; NaN: no reading) and
        its line-to-background ratio.
    start : int
        Output index of the first column.
    settings : ndarray of one STIFFNESS_SETTINGS record
    state : ndarray of one STIFFNESS_STATE record
        Updated in place.
    ring : EPOCH array
        The smoother's epochs; updated.

    Returns
    -------
    causal : ndarray of float64, shape (2, n)
        The filter's frequency (Hz) and lock (1/0) at each sample.
    smooth : ndarray of float64, shape (2, m)
        The smoothed frequency and lock from output index ``state.next_out`` on (before the call).
    silent : ndarray of float64, shape (k, 4)
        Each silence said: its start (output index) and the routes' line-to-background ratios.
    """
    cfg, st = settings[0], state[0]
    n = inputs.shape[1]
    causal = np.empty((2, n))
    first_out = st.next_out
    last_out = max(first_out, start + n - cfg.lag) if cfg.smooth else first_out
    smooth = np.empty((2, last_out - first_out))
    silent = np.empty((0, 4))
    for m in range(n):
        i = start + m
        if i % cfg.epoch == 0:
            f, var = _reading(inputs, m)
            _epoch(st, cfg, ring, i, f, var)
        if st.first < 0:
            st.first = i
        held = st.last_reading >= 0 and i - st.last_reading <= cfg.hold
        e = ring[(st.count - 1) % len(ring)]   # the filter: along its slope since its epoch
        causal[0, m] = e.x0 + e.x1 * (i - e.t) * cfg.out_dt if held else np.nan
        causal[1, m] = 1.0 if held else 0.0
        quiet_from = st.last_reading + 1 if st.last_reading >= 0 else st.first
        if st.last_reading == i:
            st.told = 0
        elif st.told == 0 and i - quiet_from >= cfg.silent:  # say it once per silence
            st.told = 1
            row = np.array([[float(quiet_from), inputs[2, m], inputs[5, m], inputs[8, m]]])
            silent = np.concatenate((silent, row))
        j = i - cfg.lag
        if cfg.smooth and j >= st.next_out:
            smooth[0, j - first_out], smooth[1, j - first_out] = _smoothed(st, cfg, ring, j)
            st.next_out = j + 1
    return causal, smooth[:, :st.next_out - first_out], silent


@njit(cache=True, nogil=True, error_model="numpy")
def flush_kernel(settings, state, ring, stop):
    """The smoothed outputs still held back, up to output index ``stop`` (the end of the input):
    shape (2, m) from ``state.next_out`` on."""
    st = state[0]
    out = np.empty((2, max(0, stop - st.next_out)))
    for j in range(st.next_out, stop):
        out[0, j - st.next_out], out[1, j - st.next_out] = _smoothed(st, settings[0], ring, j)
    st.next_out = max(st.next_out, stop)
    return out


class StiffnessTracker(Stage):
    """(frequency, spread, line-to-background of each route) -> the causal frequency,
    stiffness and lock, and with ``smooth`` the smoothed ones, ``lag_s`` late (its declared
    ``delay``, in output samples). ``prefix``/``causal_prefix`` head the output names."""

    def __init__(self, prefix: str, settings: StiffnessSettings, *, k_j: float, reading_s: float,
                 smooth: bool = True, outputs: str = "/torque", causal: str = "/torque/causal"):
        self.inputs = tuple(f"{prefix}/{r}/{k}" for r in ROUTES for k in INPUTS)
        names = ("frequency", "stiffness", "lock")
        self.outputs = tuple(f"{causal}/{k}" for k in names)
        if smooth:
            self.outputs += tuple(f"{outputs}/{k}" for k in names)
        self.settings, self.k_j, self.reading_s, self.smooth = settings, k_j, reading_s, smooth
        self.state = state_record(STIFFNESS_STATE, last_epoch=-1, last_reading=-1, first=-1).base
        self.cfg = None
        self.delay = 0
        self.stop, self.last = None, None

    def _setup(self, rate_hz: float) -> None:
        s = self.settings
        epoch = max(1, round(s.measure_s * rate_hz))
        self.cfg = settings_record(
            STIFFNESS_SETTINGS, epoch=epoch, dt=epoch / rate_hz, out_dt=1.0 / rate_hz,
            q_level=0.5 * s.rate_per_sqrt_s, q_slope=0.5 * s.drift_per_s_sqrt_s,
            slope_sd=0.5 * SLOPE_PRIOR if s.drift_per_s_sqrt_s > 0 else 0.0,
            shift=round(self.reading_s * rate_hz), lag=round(s.lag_s * rate_hz) if self.smooth else 0,
            hold=round(s.hold_s * rate_hz), silent=round(SILENT_S * rate_hz),
            smooth=int(self.smooth)).base
        self.delay = int(self.cfg[0].lag)
        self.ring = np.zeros(ring_epochs(self.cfg[0]), EPOCH)

    def _chunks(self, like: Chunk, start: int, data: np.ndarray, prefix: int) -> list[Chunk]:
        f, lock = data
        out = [like.derive(f, signal=self.outputs[prefix], start=start, unit="Hz"),
               like.derive(stiffness(f, self.k_j), signal=self.outputs[prefix + 1], start=start,
                           unit="N*m/rad"),
               like.derive(lock.astype(np.int32), signal=self.outputs[prefix + 2], start=start, unit="")]
        return out

    def process(self, *chunks: Chunk) -> list:
        c0 = chunks[0]
        if self.cfg is None:
            self._setup(c0.rate_hz)
        out: list = []
        if self.stop is not None and len(c0) and c0.start != self.stop:
            out += self.finish()   # a gap: what was held back, then on from the new start
            self.state[0].next_out = max(self.state[0].next_out, c0.start)
        if len(c0):
            self.stop, self.last = c0.stop, c0
        inputs = np.stack([c.samples.astype(np.float64) for c in chunks]) if len(c0) else np.zeros((len(self.inputs), 0))
        first = int(self.state[0].next_out)
        causal, smooth, silent = stiffness_kernel(inputs, c0.start, self.cfg, self.state, self.ring)
        out += self._chunks(c0, c0.start, causal, 0)
        if self.smooth:
            out += self._chunks(c0, first, smooth, 3)
        for t, *lbr in silent:
            ratios = ", ".join(f"{r} {x:.1f}" for r, x in zip(ROUTES, lbr))
            out.append(Diagnostic("cannot_measure", self.outputs[0],
                                  index_to_ns(c0.origin_ns, int(t), c0.rate_hz),
                                  f"no torsional line on any route for {SILENT_S:g} s "
                                  f"(line-to-background: {ratios})", duration_ns=int(SILENT_S * NS_PER_S)))
        return out

    def finish(self) -> list:
        if not self.smooth or self.stop is None:
            return []
        first = int(self.state[0].next_out)
        return self._chunks(self.last, first, flush_kernel(self.cfg, self.state, self.ring, self.stop), 3)
