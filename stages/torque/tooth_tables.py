"""The wheels' per-tooth phase errors: measured from a steady segment (``calibrate torque``) and
aligned to the wheels' teeth at each acquisition of the phase stage.

Tooth q of a wheel sits at phase 2πq − e_q; a tooth table holds e_0 … e_{n−1} from an arbitrary
tooth on. Over one revolution at steady speed the true phase is linear in time and the errors sum
to zero, which gives each wheel's pattern from its own crossing times (:func:`wheel_pattern`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline.errors import UserError

from .crossings import crossing_times

MIN_REVOLUTIONS = 3          # a calibration segment needs three whole revolutions of crossings
STEADY_LIMIT_RAD = math.pi / 2   # a larger per-tooth error means lost teeth or a changing speed

#: both wheels' tables, one entry per tooth
TOOTH_ERRORS = np.dtype((np.record, [   # np.record: fields read by name in Python too
    ("gearbox", np.float64),   # e_q of the gearbox wheel, rad
    ("turbine", np.float64),   # e_q of the turbine wheel, rad
]))


@njit(cache=True, nogil=True, error_model="numpy")
def wheel_pattern(times, n):
    """Per-tooth phase errors of one wheel from n+1 consecutive crossing times at steady speed.

    e_q = 2πq − (2π·mean(q) + ω̄·(t_q − mean(t))), ω̄ = 2πn/(t_n − t_0).

    Parameters
    ----------
    times : ndarray of float64, len ≥ n+1
        Crossing times (any unit) of teeth 0 … n.
    n : int
        Teeth of the wheel.

    Returns
    -------
    e : ndarray of float64, len n
    """
    w = 2.0 * math.pi * n / (times[n] - times[0])
    mean_t = 0.0
    for q in range(n):
        mean_t += times[q]
    mean_t /= n
    e = np.empty(n)
    for q in range(n):
        e[q] = 2.0 * math.pi * q - (math.pi * (n - 1) + w * (times[q] - mean_t))
    return e


@njit(cache=True, nogil=True, error_model="numpy")
def align(ring, newest, table):
    """Rotation of ``table`` that matches the wheel pattern of crossings ``newest−n … newest``.

    Parameters
    ----------
    ring : ndarray of float64, len n+1
        Crossing times, crossing i in slot i mod (n+1).
    newest : int
        Index of the newest crossing in ``ring``.
    table : ndarray of float64, len n
        The wheel's tooth table.

    Returns
    -------
    m : int
        The rotation maximising the correlation: crossing i is tooth (i + m) mod n of the table.
    """
    n = len(table)
    times = np.empty(n + 1)
    for q in range(n + 1):
        times[q] = ring[(newest - n + q) % (n + 1)]
    e = wheel_pattern(times, n)
    best, best_m = -1e300, 0
    for m in range(n):
        score = 0.0
        for q in range(n):
            score += e[q] * table[(newest - n + q + m) % n]
        if score > best:
            best, best_m = score, m
    return best_m


def tooth_tables(carrier_gearbox: np.ndarray, carrier_turbine: np.ndarray, cfg) -> np.ndarray:
    """Each wheel's per-tooth phase errors from a steady segment of its carrier.

    ``wheel_pattern`` over every whole revolution of crossings (found with the phase stage's
    detector, ``cfg`` its PHASE_SETTINGS record), averaged per tooth position (index mod n
    from the segment's first crossing) and made zero-mean. Returns a TOOTH_ERRORS array.
    """
    teeth = int(cfg.teeth)
    out = np.zeros(teeth, TOOTH_ERRORS)
    for name, x in (("gearbox", carrier_gearbox), ("turbine", carrier_turbine)):
        t = crossing_times(x.astype(np.float64), 0, cfg.amp_min, cfg.decay)
        revs = (len(t) - 1) // teeth
        if revs < MIN_REVOLUTIONS:
            raise UserError("the segment holds fewer than three whole revolutions of a carrier")
        per = [wheel_pattern(t[r * teeth:(r + 1) * teeth + 1], teeth) for r in range(revs)]
        if np.max(np.abs(per)) > STEADY_LIMIT_RAD:
            raise UserError("the calibration segment is not steady (teeth lost or speed changing)")
        table = np.mean(per, axis=0)
        out[name] = table - table.mean()
    return out
