"""The sensor's response along the rim: the reading kernel of the joint model of a revolution.

Beyond seed 001, which measures the neighbour blades' influence on ΔC (eq. 13, 16) but corrects it
only through the calibration of a rotor of equal blades. Blade ``j`` at clearance ``y_j`` lowers
``l`` at rim position ``z`` by ``g(z − z_j, y_j)`` (distances in pitches, around the rim). The
chain's reading of blade ``b`` is ``Δq_b = mean(q_II at b ± ½) − q_I at b`` (eq. 9 through the
inverted circuit transfer, eq. 5/7), so it depends on every blade's clearance. Near a rotor of
equal blades, to first order,

    Δq_b = Σ_k κ_k · u_{b+k},   u_j = Δq_cal(y_j),   Σ_k κ_k = 1,
    κ_k ∝ g1(k) − ½·[g1(k − ½) + g1(k + ½)],   g1 = ∂g/∂y at the rotor's clearance,

where ``u_j`` is what blade ``j`` would read on a rotor of equal blades (the calibration curve
inverts it exactly). The kernel is symmetric: κ_0 = 1 − 2·Σ_{k≥1} κ_k. Solving for ``u`` per
revolution (a circulant system over the blades) and reading the clearance off the calibration is
the joint solve; in ``u`` rather than in clearance the model is exact for a field whose shape does
not change with the clearance (only its amplitude), which leaves only the small change of the
field's width to second order.

Blades off their nominal positions (stagger) move the neighbours' fields too: blade ``b + k``
displaced by ``δz`` pitches changes ``Δq_b`` by ``σ_k·Δq̄·δz`` (first order, on a rotor of equal
blades at ``Δq̄``), with the antisymmetric shift kernel

    σ_k = (g'(k) − ½·[g'(k − ½) + g'(k + ½)]) / Δq_cal,   g' = ∂g/∂z (per pitch), σ_−k = −σ_k.

The blades' displacements are measured from their passage times, so the joint solve removes
their share first.
"""

from __future__ import annotations

import numpy as np

TAPS_MAX = 24          # kernel taps κ_1 … κ_K kept at most ...
TAP_FLOOR = 1e-4       # ... and none beyond the last one larger than this (the rest of a long
                       # tail moves a reading by well under 1e-4 of its spread)
INVERSE_FLOOR = 1e-5   # the inverse kernel is cut where its taps fall below this


def rim_distance(k, blades: int):
    """Distance around the rim, in pitches, of an offset ``k`` pitches (scalar or array)."""
    return np.abs((np.asarray(k, float) + 0.5 * blades) % blades - 0.5 * blades)


def reading_kernel(g1, blades: int) -> np.ndarray:
    """κ_1 … κ_K of a field whose clearance derivative is ``g1`` (a vectorised function of the
    distance in pitches; any scale and sign), on a rotor of ``blades`` blades.

    Returns
    -------
    ndarray
        The kernel's taps from κ_1, as many as matter (TAP_FLOOR, TAPS_MAX; at most (N − 1)/2).
    """
    k = np.arange(blades)
    c = g1(rim_distance(k, blades)) - 0.5 * (g1(rim_distance(k - 0.5, blades))
                                            + g1(rim_distance(k + 0.5, blades)))
    kappa = c / c.sum()
    taps = kappa[1:min(TAPS_MAX, (blades - 1) // 2) + 1]
    big = np.flatnonzero(np.abs(taps) > TAP_FLOOR)
    return taps[:big[-1] + 1] if len(big) else taps[:1]


def shift_kernel(gz, total: float, blades: int, taps: int) -> np.ndarray:
    """σ_1 … σ_taps of a field whose derivative along the rim is ``gz`` (a vectorised, odd
    function of the signed offset in pitches; per pitch), on a rotor of ``blades`` blades whose
    uniform reading is ``total`` (Δq_cal)."""
    k = np.arange(1, taps + 1, dtype=float)

    def signed(x):   # the offset around the rim, in [−N/2, N/2)
        return (x + 0.5 * blades) % blades - 0.5 * blades
    return (gz(signed(k)) - 0.5 * (gz(signed(k - 0.5)) + gz(signed(k + 0.5)))) / total


def inverse_table(kernels, blades: int) -> np.ndarray:
    """d_0 … d_D of the inverse of each row's circulant kernel (κ_0 = 1 − 2Σκ_k, symmetric), so
    that ``u_b = Σ_k d_|k| · Δq_{b+k}``; as one (rows, D + 1) array, cut where every row's taps
    fall below INVERSE_FLOOR."""
    taps = np.atleast_2d(np.asarray(kernels, float))
    full = np.zeros((len(taps), blades))
    full[:, 0] = 1.0 - 2.0 * taps.sum(axis=1)
    for k in range(1, taps.shape[1] + 1):
        full[:, k % blades] += taps[:, k - 1]
        full[:, -k % blades] += taps[:, k - 1]
    d = np.real(np.fft.ifft(1.0 / np.fft.fft(full, axis=1), axis=1))
    half = d[:, :(blades - 1) // 2 + 1]
    big = np.flatnonzero(np.any(np.abs(half) > INVERSE_FLOOR, axis=0))
    return half[:, :big[-1] + 1] if len(big) else half[:, :1]
