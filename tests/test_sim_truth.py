"""The torque simulator's truth, checked against the transmission's own dynamics, not its formulas.

The truth frequency is written from the closed form ω̃² = c·k_J (eq. 22) that the chain inverts;
these tests check it against what the integrated equations of motion do (their linearised
eigenvalues, where the twist rings), and the truth torque against the turbine's torque balance,
so that a mistake shared by the chain and the simulator's truth cannot hide.
"""

import math

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import curve_fit

from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.sim.torque import scenario_from_dict, simulate, transmission
from pipeline.sim.torque_physics import _derivs

# unlike the demo: unequal propellers and ratios, so that a k_J with one propeller twice is wrong
BENCH = dict(seed=5, duration_s=8.0, sample_rate_hz=20_000.0, truth_rate_hz=4_000.0, teeth=36,
             speed_rpm=9_000.0, natural_frequency_hz=140.0, damping_ratio=0.015, inertia_turbine=2.1,
             inertia_propellers=[110.0, 190.0], gear_ratios=[6.3, 4.7], design_torque_nm=15_000.0,
             torque_nm=[[0.0, 15_000.0]], ripple_nm=300.0, f_min_hz=80.0, f_max_hz=250.0)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    s = scenario_from_dict(dict(BENCH))
    path = tmp_path_factory.mktemp("truth") / "bench.mcap"
    simulate(s, path)
    return s, collect(McapSource(path))


def _jacobian_mode_hz(s) -> float:
    """Undamped torsional frequency of the linearised equations of motion (no loads, no β)."""
    x0 = np.zeros(6)
    f0, f1, jac = np.zeros(6), np.zeros(6), np.zeros((6, 6))
    args = (0.0, s.stiffness0, transmission(s, 0.0, 0.0, 0.0))
    _derivs(x0, *args, f0)
    for j in range(6):
        x = x0.copy()
        x[j] += 1e-6
        _derivs(x, *args, f1)
        jac[:, j] = (f1 - f0) / 1e-6
    return float(np.max(np.abs(np.linalg.eigvals(jac).imag)) / (2 * math.pi))


def test_truth_frequency_is_the_mode_of_the_equations_of_motion(run):
    s, d = run
    assert np.median(d["/truth/frequency"]) == pytest.approx(_jacobian_mode_hz(s), rel=1e-6)


def test_truth_frequency_is_where_the_twist_rings(run):
    """The twist's spectrum (driven by broadband ripple) peaks at the truth frequency: a
    Lorentzian fitted to the Welch spectrum around its peak."""
    s, d = run
    tw = d["/truth/twist"][4000:]
    f, p = signal.welch(tw - tw.mean(), fs=s.truth_rate_hz, nperseg=8192)
    sel = (f > 0.6 * s.natural_frequency_hz) & (f < 1.4 * s.natural_frequency_hz)
    f, p = f[sel], p[sel]
    lorentz = lambda x, a, f0, g, b: a / ((x ** 2 - f0 ** 2) ** 2 + (g * x) ** 2) + b  # noqa: E731
    f_peak = f[np.argmax(p)]
    (a, f0, g, b), _ = curve_fit(lorentz, f, p, p0=[p.max() * (f_peak * 3) ** 2, f_peak, 3.0, 0.0],
                                 maxfev=20_000)
    truth = float(np.median(d["/truth/frequency"]))
    assert abs(f0) == pytest.approx(truth, rel=0.01), (f0, truth)


def test_truth_torque_balances_the_turbine(run):
    """At steady speed the mean shaft torque equals the mean turbine torque (J_T·ω' = M_T − M_s)."""
    s, d = run
    m = d["/truth/torque"][4000:]
    assert np.mean(m) == pytest.approx(s.torque_nm[0][1], rel=2e-3)
    assert np.median(d["/truth/stiffness"]) == pytest.approx(s.stiffness0, rel=1e-12)
