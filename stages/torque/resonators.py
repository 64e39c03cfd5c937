"""The tracker's filters (seed 000, eq. 18-20): the three resonant filters, the centre step of
eq. 19-20, the flat reading band, and the line's width read off the three envelopes.

Each resonant filter is the positive-frequency pole of x'' + k_Φ·x' + Ω²·x = k_Φ·u (eq. 18),
impulse-invariant, so that its power response is a Lorentzian of half-width k_Φ/4π = b; a
noise-driven line of half-width γ seen through it is a Lorentzian of half-width b + γ, whose
inverse power is a parabola in Ω: its vertex is the line's centre (the centre step), its
curvature and vertex value give b + γ (the line's width).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit

BAND_ORDER = 4       # order of the reading band's Butterworth low-pass: flat over the line
BAND_NOISE = (math.pi / (2 * BAND_ORDER)) / math.sin(math.pi / (2 * BAND_ORDER))  # its noise
                     # bandwidth over its cut-off width
SIDE_REL = 0.35      # the background is read at ν·(1 ± SIDE_REL), outside the reading band
WIDTH_MIN_REL = 0.003      # a line reads no narrower than 0.3 % of its frequency (ζ ≥ 0.3 %) ...
WIDTH_UNKNOWN_REL = 0.015  # ... and as wide as 1.5 % (DESIGN.md's ζ of 1-3 %) until its width is read
LBR_WEIGHT = 4.0     # the background widens the reading's spread by 1 + 4/(ρ − 1)
BAND_M2 = 2.0 * (math.pi / (2 * BAND_ORDER)) / math.sin(3 * math.pi / (2 * BAND_ORDER))  # the
                     # reading band's second moment ∫|H|²·(f − ν)² df over its cut-off cubed


@njit(cache=True, nogil=True, error_model="numpy")
def centre_step(p1, p2, p3):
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


@njit(cache=True, nogil=True, error_model="numpy")
def poles(nu, delta_rel, bw_rel, dt, pr, pi_, g):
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


@njit(cache=True, nogil=True, error_model="numpy")
def side_poles(nu, bw_rel, dt, sp):
    """The two side filters' poles at ν·(1 ± SIDE_REL), of the resonant filters' bandwidth
    (input gain 1 − |pole|): they read the background density next to the line.

    Parameters
    ----------
    nu : float
        The centre ν, Hz.
    bw_rel : float
        k_Φ/(2π·ν).
    dt : float
        The sample interval T, s.
    sp : ndarray of complex128, len 2
        Written: the low and the high side's pole.
    """
    r = math.exp(-math.pi * bw_rel * nu * dt)
    for q in range(2):
        sp[q] = r * cmath.exp(2j * math.pi * nu * (1.0 + (2 * q - 1) * SIDE_REL) * dt)


@njit(cache=True, nogil=True, error_model="numpy")
def band_poles(nu, band_rel, dt, bp, bg):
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


@njit(cache=True, nogil=True, error_model="numpy")
def line_width(p1, p2, p3, nu, delta_rel, bw_rel):
    """The line's half-width γ (Hz) from the three smoothed envelope powers: with y = 1/P a
    parabola through (−Δ, y1), (0, y2), (Δ, y3) of vertex offset v·Δ,
    (b + γ)² = 2Δ²·y2/(y1 − 2y2 + y3) − (v·Δ)², b = ``bw_rel``·ν/2 the filters' half-width.
    Background noise flattens the parabola and widens γ, as it widens the reading's scatter.
    NaN when the powers do not make a line (no positive curvature, or the vertex beyond ±Δ).

    Parameters
    ----------
    p1, p2, p3 : float
        The smoothed envelope powers x̄1², x̄2², x̄3² (each > 0).
    nu : float
        The centre ν, Hz.
    delta_rel, bw_rel : float
        Δ/ν and k_Φ/(2π·ν).
    """
    y1, y2, y3 = 1.0 / p1, 1.0 / p2, 1.0 / p3
    curv = y1 - 2.0 * y2 + y3
    if not curv > 0.0:
        return math.nan
    v = 0.5 * (y1 - y3) / curv
    d = delta_rel * nu
    w2 = 2.0 * d * d * y2 / curv - v * v * d * d
    if abs(v) > 1.0 or w2 <= 0.0:
        return math.nan
    return max(math.sqrt(w2) - 0.5 * bw_rel * nu, 0.0)


@njit(cache=True, nogil=True, error_model="numpy")
def spread(width, f, lbr):
    """The reading's spread, Hz: the line's half-width γ (its frequency is known over a time T
    to σ² = γ/(2π·T), seed 000's noise-driven line), widened by the background."""
    gamma = max(width, WIDTH_MIN_REL * f) if width == width else WIDTH_UNKNOWN_REL * f
    return gamma * (1.0 + LBR_WEIGHT / (lbr - 1.0))


@njit(cache=True, nogil=True, error_model="numpy")
def line_to_background(band_power, side_power, nu, band_rel, bw_rel):
    """The line-to-background ratio: the reading band's mean power density over the mean of the
    two side filters' (1: no line; a pure Lorentzian line of 1 % damping reads about 100).

    Parameters
    ----------
    band_power : float
        ⟨|y|²⟩ of the reading band (cut-off ``band_rel``·ν each side of ν).
    side_power : ndarray of float64, len 2
        ⟨|s|²⟩ of the side filters (half-width ``bw_rel``·ν/2, unit gain at their centres).
    """
    side = 0.5 * (side_power[0] + side_power[1]) / (0.5 * math.pi * bw_rel * nu)
    if not side > 0.0:
        return np.nan
    return (band_power / (2.0 * band_rel * nu * BAND_NOISE)) / side


@njit(cache=True, nogil=True, error_model="numpy")
def tilt_lag(side_power, nu, band_rel, bw_rel, dt):
    """The share of the lag product ⟨y·y*₋₁⟩ that a tilted background adds: with the densities
    d∓ read by the side filters at ν·(1 ∓ SIDE_REL), d' = (d+ − d−)/(2·SIDE_REL·ν), it is
    e^{j2πν·T}·j2πT·d'·M2 (M2 the band's second moment). A noise rising with frequency (the
    phase route's twist rate: a differentiated white noise) pulls the reading up by its share
    of the band; a line's own tails read nearly alike on both sides and leave it alone.
    """
    b = 0.5 * math.pi * bw_rel * nu    # the side filters' noise bandwidth
    slope = (side_power[1] - side_power[0]) / b / (2.0 * SIDE_REL * nu)
    fc = band_rel * nu
    return cmath.exp(2j * math.pi * nu * dt) * 2j * math.pi * dt * slope * BAND_M2 * fc ** 3
