"""The single blade's field along the rim, measured on a calibration run over a rotor fragment.

Seed 001's calibration device holds the probe and a fragment of at least three blades at nominal
temperature. Over a fragment the rest of the rim is empty, so the code between its blades and
around the rest of the revolution shows the field's tails themselves, not their sum over a whole
rotor (on a full rotor the waveform is periodic in the pitch, which leaves the field between the
pitch's harmonics undetermined). At each set-point the mean waveform of the revolutions, through
the inverted circuit transfer (``q = a − l`` with ``a = 0`` at nominal temperature, eq. 5/7), in
pitches from the fragment's first detected blade, is fitted by a positive decaying model: a
non-negative mix of Gaussians of log-spaced widths at every blade of the fragment (a mix of
Gaussians decays monotonically; Lorentzian powers and sech are such mixes).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import nnls
from scipy.signal import find_peaks

from .response import rim_distance

BINS_PER_PITCH = 256     # bins of the mean waveform near the fragment ...
FAR_BINS_PER_PITCH = 4   # ... and over the empty rim, farther than FAR_PITCHES from every blade
FAR_PITCHES = 2.0
DIP_PROMINENCE = 0.2     # a blade of the fragment: a dip this deep relative to the deepest,
SMOOTH_BINS = 9          # in the mean waveform smoothed over this many bins
WIDTH_MIN_PITCHES = 1 / 128   # Gaussian widths from this (below the sampled dips' cores) ...
WIDTHS = 96                   # ... to half the rim, log-spaced
NNLS_ITERATIONS = 50_000
POSITION_STEPS = 3       # Gauss-Newton steps of the fragment's blade positions in the field's fit,
MAX_POSITION_STEP = 0.05  # each moving a blade by at most this many pitches,
POSITION_TOLERANCE = 1e-4  # and none once they would move less than this
PERIOD_PEAK = 0.97       # autocorrelation peaks within this fraction of the highest: the period's multiples
PERIOD_SPAN = 8          # the period refined over at most this many periods


class Field(NamedTuple):
    """One set-point's fitted field: ``l = Σ_i weights[i]·exp(−(z/widths[i])²)``, z in pitches."""

    widths: np.ndarray
    weights: np.ndarray
    blades_at: np.ndarray     # the fragment's blades, pitches from its first detected blade
    residual: float           # RMS misfit of the mean waveform, in q

    def __call__(self, z) -> np.ndarray:
        z = np.asarray(z, float)
        keep = self.weights > 0
        return (self.weights[keep] * np.exp(-(z[..., None] / self.widths[keep]) ** 2)).sum(axis=-1)

    def slope(self, z) -> np.ndarray:
        """∂l/∂z (per pitch) at the signed offsets ``z``."""
        z = np.asarray(z, float)[..., None]
        keep = self.weights > 0
        s = self.widths[keep]
        return (self.weights[keep] * (-2.0 * z / s ** 2) * np.exp(-(z / s) ** 2)).sum(axis=-1)


def revolution_period(q: np.ndarray) -> float:
    """The period of a steadily turning rotor's waveform, in samples: the first of the highest
    peaks of the autocorrelation (normalised by the energy of both overlapping parts) beyond its
    first zero (over a fragment, a revolution; over a whole rotor, a blade), refined by the
    cross-correlation of the first period with one up to PERIOD_SPAN periods later."""
    x = q - q.mean()
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    lags = np.arange(n // 2)
    energy = np.concatenate([[0.0], np.cumsum(x * x)])
    ac = np.fft.irfft(f * np.conj(f))[:n // 2] / np.sqrt(energy[n - lags] * (energy[n] - energy[lags]))
    below = np.flatnonzero(ac < 0)
    if not len(below):
        return np.nan
    tail = ac[below[0]:]
    first = int(np.argmax(tail >= PERIOD_PEAK * tail.max()))   # the first of the equal peaks
    lag = below[0] + first + int(np.argmax(tail[first:first + below[0] + 1]))
    whole = min(n // lag - 1, PERIOD_SPAN)
    if whole < 1:
        return float(lag)
    seg = x[:lag]
    shifts = np.arange(-whole - 2, whole + 3)
    span = whole * lag
    c = np.array([(seg * x[span + j:span + j + lag]).sum() if 0 <= span + j and span + j + lag <= n else -np.inf
                  for j in shifts])
    i = int(np.argmax(c))
    if not 0 < i < len(c) - 1 or not np.isfinite(c[i - 1] + c[i + 1]):
        return (span + shifts[i]) / whole
    frac = 0.5 * (c[i - 1] - c[i + 1]) / (c[i - 1] - 2 * c[i] + c[i + 1])
    return (span + shifts[i] + frac) / whole


def mean_waveform(q: np.ndarray, period: float, blades: int):
    """Mean of ``q`` folded at ``period`` samples, in pitches (``blades`` to a period): (the mean
    position of the samples in each bin, or its centre if it has none; means; counts) on
    BINS_PER_PITCH bins per pitch over one period."""
    m = BINS_PER_PITCH * blades
    z = np.arange(len(q)) % period / period * blades
    k = np.minimum((z * BINS_PER_PITCH).astype(np.int64), m - 1)
    ok = np.isfinite(q)
    total = np.bincount(k[ok], q[ok], minlength=m)
    count = np.bincount(k[ok], minlength=m).astype(float)
    at = np.bincount(k[ok], z[ok], minlength=m)
    with np.errstate(invalid="ignore"):
        return np.where(count > 0, at / count, (np.arange(m) + 0.5) / BINS_PER_PITCH), total / count, count


def fragment_blades(z: np.ndarray, q: np.ndarray, blades: int) -> np.ndarray:
    """Positions (pitches) of the fragment's blades: as many as the mean waveform has dips at
    least DIP_PROMINENCE as deep as the deepest, a pitch apart (the fragment imitates the rotor)
    about the mean of the dips' lowest points (each found by a parabola over ±3 bins; the
    neighbours' tails pull the outer ones inwards, alike on both sides)."""
    ok = np.isfinite(q)
    q = np.interp(z, z[ok], q[ok])    # bins without a sample from their neighbours
    x = np.concatenate([-q[-BINS_PER_PITCH:], -q, -q[:BINS_PER_PITCH]])   # around the rim
    x = np.convolve(x, np.ones(SMOOTH_BINS) / SMOOTH_BINS, mode="same")     # against the noise
    peaks, props = find_peaks(x, prominence=0)
    keep = props["prominences"] >= DIP_PROMINENCE * props["prominences"].max()
    out = []
    for p in peaks[keep]:
        a, b, _ = np.polyfit(np.arange(-3, 4), x[p - 3:p + 4], 2)
        out.append((p - BINS_PER_PITCH + 0.5 - b / (2 * a)) / BINS_PER_PITCH)
    at = np.sort(np.mod(out, blades))
    at = at[rim_distance(at - np.roll(at, 1), blades) > 0.5] if len(at) > 1 else at  # each once
    if len(at) < 2:
        return at
    # unwrapped from the widest empty stretch of the rim
    gaps = np.mod(np.roll(at, -1) - at, blades)
    first = (int(np.argmax(gaps)) + 1) % len(at)
    run = np.mod(np.roll(at, -first) - at[first], blades) + at[first]
    return run.mean() + np.arange(len(run)) - 0.5 * (len(run) - 1)


def fit_field(z: np.ndarray, q: np.ndarray, count: np.ndarray, blades_at: np.ndarray,
              blades: int) -> Field:
    """Fit ``−q(z) = Σ_j Σ_i c_i·exp(−((z − z_j)/s_i)²)``, ``c_i ≥ 0`` (non-negative least squares,
    each bin weighted by its sample count; distances around the rim), alternating with
    Gauss-Newton steps of the blades' positions ``z_j`` (from ``blades_at``: a fragment's blades
    sit off the pitch by the rotor's stagger)."""
    near = np.min(rim_distance(z[:, None] - blades_at[None, :], blades), axis=1) <= FAR_PITCHES
    group = np.where(near, np.arange(len(z)), len(z) + (z * FAR_BINS_PER_PITCH).astype(np.int64))
    ok = count > 0
    _, inv = np.unique(group[ok], return_inverse=True)
    w = np.bincount(inv, count[ok])
    zb = np.bincount(inv, z[ok] * count[ok]) / w
    qb = np.bincount(inv, q[ok] * count[ok]) / w
    widths = np.geomspace(WIDTH_MIN_PITCHES, blades / 2, WIDTHS)
    sw = np.sqrt(w)
    best = None
    at = np.asarray(blades_at, float).copy()
    for _ in range(POSITION_STEPS + 1):
        off = (zb[:, None] - at[None, :] + 0.5 * blades) % blades - 0.5 * blades   # signed, around the rim
        g = np.exp(-(off[:, :, None] / widths) ** 2)
        design = g.sum(axis=1)
        weights, _ = nnls(design * sw[:, None], -qb * sw, maxiter=NNLS_ITERATIONS)
        residual = -qb - design @ weights
        rms = float(np.sqrt(np.average(residual ** 2, weights=w)))
        if best is not None and rms >= best.residual:
            break   # the step did not help: keep the last fit
        best = Field(widths, weights, at.copy(), rms)
        jac = (g * (2.0 * off[:, :, None] / widths ** 2)) @ weights   # ∂model/∂z_j
        step = np.linalg.lstsq(jac * sw[:, None], residual * sw, rcond=None)[0]
        if np.max(np.abs(step)) < POSITION_TOLERANCE:
            break
        at += np.clip(step, -MAX_POSITION_STEP, MAX_POSITION_STEP)
    return best


def full_rotor(field: Field, blades: int) -> tuple[float, float]:
    """(l_I, l_II) of a whole rotor of equal blades at this set-point: the sums of the field
    over the blades at whole and half pitches."""
    k = np.arange(blades)
    return float(field(rim_distance(k, blades)).sum()), float(field(rim_distance(k + 0.5, blades)).sum())

