"""Single-turn eddy-current sensor over a bladed rotor, and its pulsed differential circuit.

The physics of seed 001, shared by the clearance simulator, the influence functions and the
calibration curves. Inductances are relative to ``L0``:

* ``l`` = ΔL/L0, the drop of the sensor's inductance caused by the blade tips near it. One blade
  at circumferential distance ``z`` (mm) and clearance ``y`` (mm) gives
  ``l = A·exp(-y/λ)·s(z/w(y))``, ``w(y) = w0 + w1·y``: the clearance term ΔL_y at ``z = 0``
  (position I) and the tails that reach the neighbours. The field's shape ``s`` (``s(0) = 1``) is
  one of :data:`FIELDS`: ``lorentz`` ``(1 + u²)^-p`` (the default; long tails), ``gauss_lorentz``
  ``(1 - β)·exp(-u²) + β·(1 + (u/r)²)^-p`` (a Gaussian core with a tail of weight β and width
  r·w) or ``sech`` ``1/cosh(u)`` (exponential tails). A blade heated by ΔΘ_b
  couples less (its resistivity rises: ΔL_KLΘ, factor ``1 - κ·ΔΘ_b``), an axial shift ``x``
  moves the tip off the sensing element (ΔL_x, factor ``1 - c2·x² + c1·x``).
* ``a`` = ΔL_Θ/L0, the sensor temperature term; ``d`` = L_d*/L0 of the imitator, with
  ``L_d* = ΔL_y`` at the smallest clearance of the range (seed: ``L_d* ≥ ΔL_ymax``).

The circuit code is eq. 5/7 (exact) or eq. 6/8 (idealised):
``C = K·(a + d - l)/((1 - d)(1 + a - l))`` and ``C ≈ K·(a + d - l)``, from the chain's one home of
the circuit equations (:mod:`stages.clearance.circuit`).

Default geometry: tails tuned so that the neighbours' influence on ΔC is -10 % at 18 mm pitch
and -5 % at 30 mm (seed fig. 2), dips at 2.5 mm a tenth of those at 0.5 mm, blade heating of
500 K about -20 % (fig. 3), axial shift of -3 mm about 5 % (fig. 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .. import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from stages.clearance.circuit import circuit_code, ideal_circuit_code

from . import libm

#: the field shapes s(u) of one blade, by name: their number in :meth:`EddySensor.shape`
FIELDS = {"lorentz": 0, "gauss_lorentz": 1, "sech": 2}


@dataclass(frozen=True)
class EddySensor:
    """Sensor geometry and circuit constants (see the module docstring for the symbols)."""

    ld_over_l0: float = 0.018646        # d; 1/(1 - d) = 1.019 (seed)
    gain_codes: float = 450000.0        # K = K_M·K_C·E, codes
    y_ref_mm: float = 0.3               # clearance where ΔL_y = L_d*
    decay_mm: float = 2.0 / math.log(10.0)   # λ: ΔL_y(2.5 mm) = ΔL_y(0.5 mm)/10
    width_mm: float = 0.8767            # w0
    width_per_mm: float = 0.6           # w1: the footprint widens with clearance
    tail_exponent: float = 0.6874       # p
    blade_temp_coeff: float = 3.6e-4    # κ, 1/K
    axial_quad: float = 0.004           # c2, 1/mm²
    axial_lin: float = 0.003            # c1, 1/mm
    field: str = "lorentz"              # the shape s(u), a key of FIELDS
    tail_fraction: float = 0.3          # β of gauss_lorentz
    tail_width: float = 2.0             # r of gauss_lorentz: the tail's width over the core's

    @property
    def amplitude(self) -> float:
        """A such that the single-blade ΔL_y(y_ref)/L0 equals d."""
        return self.ld_over_l0 * math.exp(self.y_ref_mm / self.decay_mm)

    @classmethod
    def from_dict(cls, d: dict) -> "EddySensor":
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ValueError(f"unknown sensor keys {bad}; known: {sorted(names)}")
        if d.get("field", "lorentz") not in FIELDS:
            raise ValueError(f"field must be one of {sorted(FIELDS)}, got {d['field']!r}")
        return cls(**{k: v if k == "field" else float(v) for k, v in d.items()})

    def shape(self) -> np.ndarray:
        """Parameters of :meth:`coupling` as one float64 array (for the kernels): A, λ, w0, w1, p,
        the field's number in FIELDS, β, r."""
        return np.array([self.amplitude, self.decay_mm, self.width_mm, self.width_per_mm,
                         self.tail_exponent, FIELDS[self.field], self.tail_fraction, self.tail_width],
                        dtype=np.float64)

    def blade_factor(self, blade_temp_rise_k: float = 0.0, axial_shift_mm: float = 0.0) -> float:
        """Coupling factor of heated / axially shifted blades (ΔL_KLΘ, ΔL_x)."""
        x = axial_shift_mm
        return (1.0 - self.blade_temp_coeff * blade_temp_rise_k) * (
            1.0 - self.axial_quad * x * x + self.axial_lin * x)

    def coupling(self, z_mm, y_mm) -> np.ndarray:
        """ΔL/L0 of one blade at distance z (mm) and clearance y (mm), vectorised."""
        sh = self.shape()
        z, y = np.broadcast_arrays(np.asarray(z_mm, float), np.asarray(y_mm, float))
        u = z / (sh[2] + sh[3] * y)
        return sh[0] * libm.exp(-y / sh[1]) * field_shape(u * u, sh)

    def rotor_l(self, y_mm, pitch_mm: float, blades: int, position: str, *,
                neighbours: bool = True, factor: float = 1.0, neighbour_factor: float | None = None):
        """l of a rotor of equal blades at clearance y: position "I" (blade centre) or "II" (gap).

        ``neighbours=False`` keeps only the controlled blade (position I) or nothing (II);
        ``factor`` scales the controlled blade, ``neighbour_factor`` (default: ``factor``) the others.
        """
        nf = factor if neighbour_factor is None else neighbour_factor
        y = np.asarray(y_mm, float)
        circ = blades * pitch_mm
        if position == "I":
            own = factor * self.coupling(0.0, y)
            if not neighbours:
                return own
            n = np.arange(1, blades)
            z = np.minimum(n * pitch_mm, circ - n * pitch_mm)
            return own + nf * self.coupling(z[:, None], y[None, ...]).sum(axis=0).reshape(y.shape)
        if position == "II":
            if not neighbours:
                return np.zeros_like(y)
            z = np.abs(((np.arange(blades) + 0.5) * pitch_mm + circ / 2) % circ - circ / 2)
            return nf * self.coupling(z[:, None], y[None, ...]).sum(axis=0).reshape(y.shape)
        raise ValueError(f"position must be 'I' or 'II', got {position!r}")

    def code(self, a, l) -> np.ndarray:
        """Exact circuit transfer, eq. 5/7."""
        return circuit_code(np.asarray(a, float), np.asarray(l, float), self.ld_over_l0, self.gain_codes)

    def ideal_code(self, a, l) -> np.ndarray:
        """Idealised circuit transfer (fractional factors dropped), eq. 6/8."""
        return ideal_circuit_code(np.asarray(a, float), np.asarray(l, float), self.ld_over_l0,
                                  self.gain_codes)


@njit(cache=True)
def field_shape(u2, shape):
    """The field's shape s at ``u² = (z/w)²`` (scalar or array), ``shape`` from
    :meth:`EddySensor.shape`."""
    p = shape[4]
    if shape[5] == 0:      # lorentz
        return np.exp(-p * np.log1p(u2))
    if shape[5] == 1:      # gauss_lorentz
        beta, r = shape[6], shape[7]
        return (1.0 - beta) * np.exp(-u2) + beta * np.exp(-p * np.log1p(u2 / (r * r)))
    return 1.0 / np.cosh(np.sqrt(u2))   # sech


@njit(cache=True)
def rotor_inductance(phi, y_nom, a_offsets, theta, radius_mm, shape, factor):
    """l(t) of every sample: the sum over blades of :meth:`EddySensor.coupling`.

    ``phi``: rotor angle per sample (rad); blade b sits at ``phi + theta[b]`` and its clearance
    is ``y_nom + a_offsets[b]``; ``factor`` scales every blade (heating, axial shift).
    """
    amp, lam, w0, w1 = shape[0], shape[1], shape[2], shape[3]
    n, nb = len(phi), len(theta)
    out = np.empty(n)
    two_pi = 2.0 * np.pi
    for k in range(n):
        s = 0.0
        for b in range(nb):
            ang = (phi[k] + theta[b] + np.pi) % two_pi - np.pi
            z = radius_mm * ang
            y = y_nom[k] + a_offsets[b]
            u = z / (w0 + w1 * y)
            s += math.exp(-y / lam) * field_shape(u * u, shape)
        out[k] = amp * factor[k] * s
    return out
