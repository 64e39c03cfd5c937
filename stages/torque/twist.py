"""The replay reading of the twist: the per-tooth twist low-passed with zero phase.

The per-tooth twist on the vibration grid (``teeth.py``) holds the within-revolution twist and
each tooth's noise. A symmetric (linear-phase) windowed-sinc low-pass of cut-off
``twist_band_hz`` (the search range's top by default: the torsional line lies below it) keeps
the oscillation undelayed once read ``half`` grid samples late, its declared ``delay``: the
output at index k is emitted when grid sample k·R + half has arrived. Taps on unknown (NaN)
samples are left out and the rest renormalised; with less than MIN_WEIGHT of the window known,
the output is NaN. Torque M = c·δα then keeps the twist's bandwidth (eq. 17).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.designs import design
from pipeline.settings import settings_record, state_record

TRANSITION_REL = 0.5   # the low-pass's transition band: half its cut-off wide
HAMMING_WIDTH = 3.3    # a Hamming window's transition is 3.3 / (taps·T) wide
MIN_WEIGHT = 0.5       # an output needs half of its window's weight on known samples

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
    """per-tooth twist on the vibration grid -> twist at the output rate, zero-phase, ``delay``
    output samples late (rounded up)."""

    def __init__(self, teeth: str, twist: str, *, cutoff_hz: float, output_rate_hz: float):
        self.inputs, self.outputs = (teeth,), (twist,)
        self.cutoff, self.out_rate = cutoff_hz, output_rate_hz
        self.cfg = None
        self.state = state_record(TWIST_STATE, first=-1).base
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
        self.delay = -(-half // int(ratio))

    def _chunk(self, like: Chunk, first: int, y: np.ndarray) -> Chunk:
        return Chunk(self.outputs[0], first, self.out_rate, y, "rad", like.origin_ns)

    def process(self, chunk: Chunk) -> list[Chunk]:
        if self.cfg is None:
            self._setup(chunk.rate_hz)
        out = []
        st = self.state[0]
        if len(chunk) and self.last is not None and chunk.start != st.seen:
            out += self.finish()  # a gap: the outputs before it, then afresh
            st.first, st.next_out = -1, -(-chunk.start // int(self.cfg[0].ratio))
        if not len(chunk):
            return out
        if self.last is None:  # the first output: the first on the grid from here
            st.next_out = -(-chunk.start // int(self.cfg[0].ratio))
        self.last = chunk
        first = int(st.next_out)
        y = twist_kernel(chunk.samples.astype(np.float64), chunk.start, self.cfg, self.state,
                         self.taps, self.ring)
        return out + [self._chunk(chunk, first, y)]

    def finish(self) -> list[Chunk]:
        if self.last is None:
            return []
        first = int(self.state[0].next_out)
        return [self._chunk(self.last, first, flush_kernel(self.cfg, self.state, self.taps, self.ring))]
