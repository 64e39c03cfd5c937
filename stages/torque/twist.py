"""The replay reading of the twist: the per-tooth twist, its oscillation taken from the additive
vibration EMF where that carries it, low-passed with zero phase.

The per-tooth twist on the vibration grid (``teeth.py``) holds the within-revolution twist and
each tooth's noise, at the Cramér–Rao density of the carriers' noise. Where the sensors also
carry the additive vibration EMF (eq. 14, each ∝ its end's torsional velocity; x̃1 = −J_T·Σi²/J_B·x̃2,
eq. 9), u = x̃_turbine − s·x̃_gearbox is the twist rate times a gain the rig does not state,
through the vibration band B: the band the phase route puts on the twist's rate,
r = B·dδα/dt (s below). Every FUSE_UPDATE grid samples, over FUSE_MEMORY_S, r ≈ a·u + b·du/dt
is regressed (the gain, and a delay for the two bands' low-passes, one at the input rate, one at the grid
rate; u carries little noise, so the fit is unbiased) with the share ρ of r it explains. The
twist is δα(t − lag) + K·γ·(a·u + b·u' − r) with K = HP_x/(B's high-pass·s), a 4th-order
high-pass at FUSE_CROSSOVER_HZ: above the crossover the EMF's twist replaces the teeth's, whose
noise cancels where B's low-pass is a pure delay (``lag``, up to about half its cut-off); below
it the teeth's stays. γ rises from 0 to 1 as ρ goes from COHERENCE_OFF to COHERENCE_FULL (no
EMF: the teeth alone, bit for bit) and over FUSE_WARM_S after the start; fused only while B's
top is at most FUSE_TOP_PER_GRID of the grid rate. A symmetric (linear-phase) windowed-sinc
low-pass of cut-off ``twist_band_hz`` (the search range's top by default: the torsional line
lies below it) keeps the oscillation undelayed once read ``half`` grid samples late, its
declared ``delay``: the output at index k is emitted when grid sample k·R + half + lag has
arrived. Taps on unknown (NaN) samples are left out and the rest renormalised; with less than
MIN_WEIGHT of the window known, the output is NaN. Torque M = c·δα then keeps the twist's
bandwidth (eq. 17).

The sensors' relative polarity s = ±1 is learnt from the data, not assumed: one mode puts the two
components in antiphase (s = +1) unless one sensor's leads are the other way round (in phase,
s = −1), and the u of the wrong s cancels the mode where the two gains times eq. 9's ratio are
alike. s follows the sign of the components' correlation over FUSE_MEMORY_S wherever it is
beyond ±POLARITY_CORR (+1 until then).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.designs import design
from pipeline.settings import settings_record, state_record

from ..iir import sos_section
from .separate import BAND_HIGH_PER_F_MAX, BAND_LOW_PER_F_MIN, VIBRATION_HP_ORDER, VIBRATION_LP_ORDER, band_sos

TRANSITION_REL = 0.5   # the low-pass's transition band: half its cut-off wide
HAMMING_WIDTH = 3.3    # a Hamming window's transition is 3.3 / (taps·T) wide
MIN_WEIGHT = 0.5       # an output needs half of its window's weight on known samples
FUSE_CROSSOVER_HZ = 5.0   # below it the twist is the teeth's, above it the EMF's where coherent
FUSE_ORDER = 4            # the crossover's high-pass order
FUSE_MEMORY_S = 1.0       # memory of the EMF's gain and coherence
FUSE_WARM_S = 0.25        # the EMF is weighed only after this much of both routes, fully
                          # after twice as much (an early gain errs by tens of per cent)
COHERENCE_OFF = 0.25      # the EMF's weight: 0 at this coherence with the phase route's rate ...
COHERENCE_FULL = 0.5      # ... 1 from this one on
FUSE_TOP_PER_GRID = 0.04  # the EMF is fused while the vibration band's top (2·f_max) is at most
                          # 4 % of the grid rate: its low-pass runs at the input rate, the phase
                          # route's at the grid rate, and the two differ by 0.1 % at 200 Hz but
                          # 2.4 % at 1 kHz (at 0.3 of the cut-off, a 10 kHz grid)
FUSE_SECTIONS = 2         # K as second-order sections
FUSE_RING = 128           # the per-tooth twist's last grid samples, for the band's delay
FUSE_UPDATE = 8           # gain, delay and weight updated every 8 grid samples (global grid)
POLARITY_CORR = 0.5       # the sensors' relative polarity follows the vibration components'
                          # correlation where it is beyond ±0.5 (one mode: near ±1)

FUSE_SETTINGS = np.dtype((np.record, [
    ("sos", np.float64, (FUSE_SECTIONS, 6)),   # K = HP_x/(high-pass·s) at the grid rate
    ("rate_hz", np.float64),                   # the grid rate
    ("forget", np.float64),                    # the sums' decay per grid sample
    ("warm", np.int64),                        # grid samples of both routes before the EMF counts
    ("fused", np.int64),                       # 1: the EMF may be fused (FUSE_TOP_PER_GRID)
    ("lag", np.int64),                         # the band's low-pass delay, grid samples
]))

FUSE_STATE = np.dtype((np.record, [
    ("z", np.float64, (FUSE_SECTIONS, 2)),     # K's section states
    ("sums", np.float64, (6,)),                # Σuu, Σuv, Σvv, Σur, Σvr, Σrr (v = du/dt), decaying
    ("t_prev", np.float64),                    # the previous turbine and gearbox components
    ("g_prev", np.float64),                    # (NaN: none)
    ("pol", np.float64, (3,)),                 # Σtt, Σgg, Σtg of the components, decaying
    ("sign", np.float64),                      # s: +1 (antiphase) or −1 (one sensor reversed)
    ("a", np.float64),                         # the last update's gain (rad/s per V)
    ("b", np.float64),                         # its delay term (rad per V)
    ("weight", np.float64),                    # the EMF's weight, 0 … 1
    ("seen", np.int64),                        # grid samples with both routes
    ("teeth", np.float64, (FUSE_RING,)),       # the per-tooth twist, grid index g in slot g mod FUSE_RING
]))

TWIST_SETTINGS = np.dtype((np.record, [
    ("ratio", np.int64),   # grid samples per output sample
    ("half", np.int64),    # half the filter's length, grid samples (its delay)
]))

TWIST_STATE = np.dtype((np.record, [
    ("next_out", np.int64),   # the next output index to emit
    ("seen", np.int64),       # grid samples seen (the index one past the last)
    ("first", np.int64),      # the first grid index seen since the last gap (−1: none)
]))


def low_pass_taps(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """The symmetric low-pass (odd length, unit gain at DC) of cut-off ``cutoff_hz``."""
    half = int(math.ceil(HAMMING_WIDTH * rate_hz / (TRANSITION_REL * cutoff_hz) / 2))
    taps = design("firwin", 2 * half + 1, min(cutoff_hz, 0.45 * rate_hz), fs=rate_hz, window="hamming")
    return taps / taps.sum()


def fuse_sos(search_hz: tuple[float, float], rate_hz: float) -> np.ndarray:
    """K = HP_x/(H·s) as SOS at the grid rate, H the vibration band's high-pass (at
    BAND_LOW_PER_F_MIN·f_min) and 1/s the rectangular sum: (g_x/g_h)·T·(1 − z⁻¹)·A_h/A_x, the
    crossover's zeros (1 − z⁻¹)⁴ cancelling the band's two and the sum's pole."""
    hp = band_sos(VIBRATION_HP_ORDER, BAND_LOW_PER_F_MIN * search_hz[0], "highpass", rate_hz)[0]
    x = band_sos(FUSE_ORDER, FUSE_CROSSOVER_HZ, "highpass", rate_hz)   # g_x: its b0s' product
    gain = np.prod(x[:, 0]) / hp[0] / rate_hz
    sos = x.copy()
    sos[0, :3] = hp[3:]                  # A_h over the first section's poles
    sos[1, :3] = (gain, -gain, 0.0)      # (1 − z⁻¹) over the second's
    return sos


def band_lag(search_hz: tuple[float, float], rate_hz: float) -> int:
    """The vibration band's low-pass delay in grid samples: its phase delay at the middle of
    the search range (its phase runs nearly straight below half its cut-off)."""
    sos = band_sos(VIBRATION_LP_ORDER, BAND_HIGH_PER_F_MAX * search_hz[1], "lowpass", rate_hz)
    w = math.pi * (search_hz[0] + search_hz[1]) / rate_hz
    z = np.exp(-1j * w * np.arange(3))
    h = np.prod((sos[:, :3] @ z) / (sos[:, 3:] @ z))
    lag = int(round(-np.angle(h) / w))
    if not 0 <= lag < FUSE_RING:
        raise ValueError(f"the vibration band's delay ({lag} grid samples) is out of range")
    return lag


@njit(cache=True, nogil=True, error_model="numpy")
def fuse_kernel(teeth, rate, turbine, gearbox, start, settings, state):
    """The per-tooth twist with the EMF's oscillation above the crossover (module docstring),
    ``lag`` grid samples late: the correction at grid index g, delayed by the band's low-pass,
    meets the twist at g − lag.

    Parameters
    ----------
    teeth, rate : ndarray of float64
        The per-tooth twist (rad) and its band-passed rate (rad/s) on the grid.
    turbine, gearbox : ndarray of float64
        The two vibration components, on the same samples (V).
    start : int
        Grid index of the first samples.
    settings : ndarray of one FUSE_SETTINGS record
    state : ndarray of one FUSE_STATE record
        Updated in place.

    Returns
    -------
    ndarray of float64
        The fused twist at grid indices ``start − lag`` on (NaN where no tooth is known).
    """
    cfg, st = settings[0], state[0]
    sos, forget, warm, fs, lag = cfg.sos, cfg.forget, cfg.warm, cfg.rate_hz, cfg.lag
    s = st.sums.copy()   # Σuu, Σuv, Σvv, Σur, Σvr, Σrr (v = du/dt), decaying
    p = st.pol.copy()    # Σtt, Σgg, Σtg
    seen, a, b, weight = st.seen, st.a, st.b, st.weight
    t_prev, g_prev, sign = st.t_prev, st.g_prev, st.sign
    out = np.empty(len(teeth))
    for k in range(len(teeth)):
        t, g = turbine[k], gearbox[k]
        uk = t - sign * g
        v = (uk - (t_prev - sign * g_prev)) * fs
        t_prev, g_prev = t, g
        r = rate[k]
        ok = r == r and v == v
        for q in range(6):
            s[q] *= forget
        for q in range(3):
            p[q] *= forget
        if t == t and g == g:
            p[0] += t * t
            p[1] += g * g
            p[2] += t * g
        if ok:
            s[0] += uk * uk
            s[1] += uk * v
            s[2] += v * v
            s[3] += uk * r
            s[4] += v * r
            s[5] += r * r
            seen += 1
        if (start + k) % FUSE_UPDATE == 0:   # r ≈ a·u + b·v: the gain and a delay, and the
            det = s[0] * s[2] - s[1] * s[1]  # share of r they explain
            if p[0] * p[1] > 0.0 and abs(p[2]) >= POLARITY_CORR * math.sqrt(p[0] * p[1]):
                sign = 1.0 if p[2] < 0.0 else -1.0
            weight = 0.0
            if cfg.fused != 0 and seen > warm and det > 0.0 and s[5] > 0.0:
                a = (s[3] * s[2] - s[4] * s[1]) / det
                b = (s[4] * s[0] - s[3] * s[1]) / det
                rho = (a * s[3] + b * s[4]) / s[5]
                weight = min(1.0, max(0.0, (rho - COHERENCE_OFF) / (COHERENCE_FULL - COHERENCE_OFF)),
                             (seen - warm) / warm)
        d = weight * (a * uk + b * v - r) if ok else 0.0
        for q in range(FUSE_SECTIONS):
            d, st.z[q, 0], st.z[q, 1] = sos_section(sos[q, 0], sos[q, 1], sos[q, 2], sos[q, 4],
                                                    sos[q, 5], st.z[q, 0], st.z[q, 1], d)
        st.teeth[(start + k) % FUSE_RING] = teeth[k]
        out[k] = st.teeth[(start + k - lag) % FUSE_RING] + d
    st.sums[:] = s
    st.pol[:] = p
    st.seen, st.a, st.b, st.weight = seen, a, b, weight
    st.t_prev, st.g_prev, st.sign = t_prev, g_prev, sign
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _output(ring, taps, centre, lo, hi):
    """The filtered value at grid index ``centre`` from the known samples within [lo, hi)."""
    mask, half = len(ring) - 1, len(taps) // 2
    acc = w = 0.0
    for q in range(len(taps)):
        g = centre - half + q
        if lo <= g < hi:
            v = ring[g & mask]
            if v == v:
                acc += taps[q] * v
                w += taps[q]
    return acc / w if w >= MIN_WEIGHT else np.nan


@njit(cache=True, nogil=True, error_model="numpy")
def twist_kernel(x, start, settings, state, taps, ring):
    """Low-pass ``x`` (grid samples from index ``start``) and emit the outputs now complete.

    Parameters
    ----------
    x : ndarray of float64
    start : int
        Grid index of ``x[0]``.
    settings : ndarray of one TWIST_SETTINGS record
    state : ndarray of one TWIST_STATE record
        Updated in place.
    taps : ndarray of float64
        The symmetric low-pass (odd length 2·half + 1).
    ring : ndarray of float64
        The last grid samples (length a power of two > 2·half + 1); updated.

    Each output is computed when the last sample of its window arrives.

    Returns
    -------
    out : ndarray of float64
        The outputs from index ``state.next_out`` (before the call) on.
    """
    cfg, st = settings[0], state[0]
    mask, ratio, half = len(ring) - 1, cfg.ratio, cfg.half
    if st.first < 0:
        st.first = start
    last = (start + len(x) - 1 - half) // ratio  # the last output whose window is complete
    out = np.empty(max(0, last + 1 - st.next_out))
    first_out = st.next_out
    for k in range(len(x)):
        g = start + k
        ring[g & mask] = x[k]
        st.seen = g + 1
        c = g - half
        if c >= 0 and c % ratio == 0 and c // ratio >= st.next_out:
            out[c // ratio - first_out] = _output(ring, taps, c, st.first, st.seen)
            st.next_out = c // ratio + 1
    return out[:st.next_out - first_out]


@njit(cache=True, nogil=True, error_model="numpy")
def flush_kernel(settings, state, taps, ring):
    """The outputs held back at the end of the input (their windows cut by it)."""
    cfg, st = settings[0], state[0]
    last = (st.seen - 1) // cfg.ratio
    out = np.empty(max(0, last + 1 - st.next_out))
    for k in range(st.next_out, last + 1):
        out[k - st.next_out] = _output(ring, taps, k * cfg.ratio, st.first, st.seen)
    st.next_out = max(st.next_out, last + 1)
    return out


class TwistSmoother(Stage):
    """(per-tooth twist, its band-passed rate, the gearbox and turbine vibration components), on
    the vibration grid -> twist at the output rate, zero-phase, ``delay`` output samples late
    (rounded up)."""

    def __init__(self, teeth: str, rate: str, vibration: tuple[str, str], twist: str, *,
                 cutoff_hz: float, output_rate_hz: float, search_hz: tuple[float, float]):
        self.inputs, self.outputs = (teeth, rate, *vibration), (twist,)
        self.cutoff, self.out_rate, self.search_hz = cutoff_hz, output_rate_hz, search_hz
        self.cfg = None
        self.state = state_record(TWIST_STATE, first=-1).base
        self.fuse_state = None
        self.next_in = self.fused_from = None
        self.last = None
        self.delay = 0

    def _setup(self, rate_hz: float) -> None:
        ratio = rate_hz / self.out_rate
        if not float(ratio).is_integer():
            raise ValueError(f"the twist grid ({rate_hz} Hz) is not a multiple of the output rate")
        self.taps = low_pass_taps(self.cutoff, rate_hz)
        half = len(self.taps) // 2
        self.cfg = settings_record(TWIST_SETTINGS, ratio=int(ratio), half=half).base
        self.ring = np.full(1 << (2 * half + 2).bit_length(), np.nan)
        lag = band_lag(self.search_hz, rate_hz)
        self.delay = -(-(half + lag) // int(ratio))
        self.fuse = settings_record(FUSE_SETTINGS, sos=fuse_sos(self.search_hz, rate_hz), rate_hz=rate_hz,
                                    forget=math.exp(-1.0 / (FUSE_MEMORY_S * rate_hz)),
                                    warm=int(FUSE_WARM_S * rate_hz),
                                    fused=int(BAND_HIGH_PER_F_MAX * self.search_hz[1] <= FUSE_TOP_PER_GRID * rate_hz),
                                    lag=lag).base
        self._fresh()

    def _fresh(self) -> None:
        """The fusion afresh (at the start and after a gap): no tooth, no sums."""
        self.fuse_state = state_record(FUSE_STATE, t_prev=np.nan, g_prev=np.nan, sign=1.0).base
        self.fuse_state[0].teeth[:] = np.nan

    def _chunk(self, like: Chunk, first: int, y: np.ndarray) -> Chunk:
        return Chunk(self.outputs[0], first, self.out_rate, y, "rad", like.origin_ns)

    def process(self, chunk: Chunk, rate: Chunk, gearbox: Chunk, turbine: Chunk) -> list[Chunk]:
        if self.cfg is None:
            self._setup(chunk.rate_hz)
        out = []
        st = self.state[0]
        if len(chunk) and self.last is not None and chunk.start != self.next_in:
            out += self.finish()  # a gap: the outputs before it, then afresh
            st.first, st.next_out = -1, -(-chunk.start // int(self.cfg[0].ratio))
            self._fresh()
        if not len(chunk):
            return out
        if self.last is None:  # the first output: the first on the grid from here
            st.next_out = -(-chunk.start // int(self.cfg[0].ratio))
        self.last, self.next_in = chunk, chunk.stop
        first = int(st.next_out)
        f64 = lambda c: np.asarray(c.samples, np.float64)   # noqa: E731
        fused = fuse_kernel(f64(chunk), f64(rate), f64(turbine), f64(gearbox), chunk.start, self.fuse,
                            self.fuse_state)
        if st.first < 0:   # the stream starts here: nothing fused before
            self.fused_from = chunk.start
        lo = chunk.start - int(self.fuse[0].lag)
        skip = max(0, self.fused_from - lo)
        y = twist_kernel(fused[skip:], lo + skip, self.cfg, self.state, self.taps, self.ring)
        return out + [self._chunk(chunk, first, y)]

    def finish(self) -> list[Chunk]:
        if self.last is None:
            return []
        first = int(self.state[0].next_out)
        lo = max(self.fused_from, self.next_in - int(self.fuse[0].lag))   # the last teeth, their
        tail = self.fuse_state[0].teeth[np.arange(lo, self.next_in) % FUSE_RING]  # correction unknown
        y = twist_kernel(tail, lo, self.cfg, self.state, self.taps, self.ring)
        y = np.concatenate([y, flush_kernel(self.cfg, self.state, self.taps, self.ring)])
        return [self._chunk(self.last, first, y)]
