"""The pulsed differential measuring circuit of seed 001: its transfer and the inverse of it.

With ``a = ΔL_Θ/L0`` (sensor temperature), ``d = L_d*/L0`` (the imitator) and ``l = ΔL/L0``
(blade proximity), the exact code is eq. 5/7 and the idealised one (fractional factors dropped)
eq. 6/8. Inverting the exact transfer per code gives ``q = a - l``, whose differences are free of
``a`` (the chain's ΔC then needs no temperature compensation).

Each function is ``@njit``: the kernels call it on scalars, and from Python it takes numpy arrays
(or scalars) too, element by element with the same arithmetic, so the simulators, the plain
references and the chain share one formula.
"""

from __future__ import annotations

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit


@njit(cache=True, nogil=True)
def circuit_code(a, l, d, k):
    """Code of the exact circuit transfer (seed 001, eq. 5 and 7).

    Parameters
    ----------
    a : float or ndarray
        ΔL_Θ/L0, the sensor temperature term.
    l : float or ndarray
        ΔL/L0, the inductance drop the blade tips cause.
    d : float
        L_d*/L0 of the imitator.
    k : float
        K = K_M·K_C·E, codes.

    Returns
    -------
    float or ndarray
        ``C = K·(a + d − l)/((1 − d)(1 + a − l))``.
    """
    return k * (a + d - l) / ((1.0 - d) * (1.0 + a - l))


@njit(cache=True, nogil=True)
def ideal_circuit_code(a, l, d, k):
    """Code of the idealised circuit transfer, its fractional factors dropped (seed 001, eq. 6
    and 8).

    Parameters
    ----------
    a, l, d, k
        As :func:`circuit_code`.

    Returns
    -------
    float or ndarray
        ``C = K·(a + d − l)``.
    """
    return k * (a + d - l)


@njit(cache=True, nogil=True)
def invert_code(c, d, k):
    """``q = a − l`` of a code: the inverse of eq. 5/7 (seed 001).

    Parameters
    ----------
    c : float or ndarray
        Circuit code.
    d, k : float
        As in :func:`circuit_code`.

    Returns
    -------
    float or ndarray
        ``q = (d − r)/(r − 1)`` with ``r = C(1 − d)/K``.
    """
    r = c * (1.0 - d) / k
    return (d - r) / (r - 1.0)
