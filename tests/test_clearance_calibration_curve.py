"""The calibration's monotone interpolation (clearance against Δq) scored against a known curve
and against scipy's own evaluation of the same PCHIP, independent of the chain's kernel."""

import numpy as np
from scipy.interpolate import PchipInterpolator

from stages.clearance.estimate import pchip_eval

#: a smooth falling Δq(y), like the seed's calibration curves: Δq = DQ0·exp(−y/Y0)
DQ0, Y0 = 0.05, 0.8
#: 8 set-points over 0.3-3 mm: coarse, so that a wrong segment shows (a right one reads within
#: 9.9 µm of the curve, the segment after it 75 µm off)
SET_POINTS_MM = np.linspace(0.3, 3.0, 8)
CURVE_LIMIT_UM = 12.0


def _inverse():
    dq = DQ0 * np.exp(-SET_POINTS_MM / Y0)
    order = np.argsort(dq)
    p = PchipInterpolator(dq[order], SET_POINTS_MM[order])
    return p, np.ascontiguousarray(p.x), np.ascontiguousarray(p.c)


def test_between_coarse_set_points_the_clearance_follows_the_curve():
    _, breaks, coefs = _inverse()
    y = np.linspace(0.3, 3.0, 500)
    est = np.array([pchip_eval(x, breaks, coefs) for x in DQ0 * np.exp(-y / Y0)])
    assert np.abs(est - y).max() * 1000 < CURVE_LIMIT_UM


def test_the_kernel_is_scipys_pchip_and_nan_outside():
    p, breaks, coefs = _inverse()
    x = np.random.default_rng(3).uniform(breaks[0], breaks[-1], 300)
    x = np.concatenate([x, breaks])
    assert np.allclose([pchip_eval(v, breaks, coefs) for v in x], p(x), rtol=0, atol=1e-12)
    assert np.isnan(pchip_eval(breaks[0] - 1e-9, breaks, coefs))
    assert np.isnan(pchip_eval(breaks[-1] + 1e-9, breaks, coefs))


def test_the_neighbour_response_between_calibrated_clearances_is_interpolated():
    """The response rows (one per calibrated clearance) at a clearance between them: each column
    linear in clearance, as numpy's interp, the end rows outside (compensate._interpolate_rows)."""
    from stages.clearance.compensate import _interpolate_rows
    rng = np.random.default_rng(5)
    ys = np.array([0.4, 0.9, 1.6, 2.5])
    rows = rng.uniform(0.0, 0.2, (len(ys), 5))
    out = np.empty(5)
    for y in (0.1, 0.4, 0.55, 0.9, 1.2, 2.0, 2.5, 3.1):
        _interpolate_rows(y, ys, rows, out)
        assert np.allclose(out, [np.interp(y, ys, rows[:, j]) for j in range(5)], rtol=0, atol=1e-15), y
