"""The sensor model against seed 001: its influence functions (sign, order, magnitude), its
imitator and first fractional factor, and the circuit transfer against the pulsed circuit
integrated numerically."""

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.sim.eddy_sensor import EddySensor
from stages.clearance.circuit import circuit_code, invert_code
from pipeline.sim.influence import influence_table


@pytest.fixture(scope="module")
def cols():
    return influence_table()


def at(cols, name, y):
    return float(np.interp(y, cols["y_mm"], cols[name]))


def test_the_imitator_balances_the_smallest_clearance_with_the_seeds_first_factor():
    """L_d* = ΔL_y at the smallest clearance (the seed: L_d* ≥ ΔL_ymax): a lone blade there at
    nominal temperature reads code 0, any larger clearance above it; and 1/(1 − d) is the
    seed's 1.019 (the model's d is set to it)."""
    e = EddySensor()
    lone = e.code(0.0, e.rotor_l(np.array([0.3, 0.31, 3.0]), 1.0, 1, "I", neighbours=False))
    assert abs(lone[0]) < 1e-9 * e.gain_codes and np.all(np.diff(lone) > 0)
    assert round(1 / (1 - e.ld_over_l0), 3) == 1.019


def test_circuit_transfer_from_the_pulsed_circuit_integrated():
    """Eq. 5/7 against the circuit of seed fig. 1 integrated numerically: both branches get the
    pulse E for Δt, L·di/dt = E (the seed neglects the resistive drop), the current-to-voltage
    converters give U = R·i with R·Δt/L0 = 1, the amplifier and the ADC K_M·K_C (U1 − U2)."""
    e = EddySensor()
    d, k = e.ld_over_l0, e.gain_codes
    a, l = np.array([0.0, 0.02, 0.05, 0.05]), np.array([0.0, 0.01, 0.018, 0.004])
    l0, dt, emf = 1.0, 1e-7, 1.0
    r = l0 / dt
    steps = 1000
    h = dt / steps

    def current(inductance):   # explicit steps of di/dt = E/L over the pulse
        i = np.zeros_like(inductance)
        for _ in range(steps):
            i = i + h * emf / inductance
        return i
    u1 = r * current(np.full_like(a, l0 * (1 - d)))    # the imitator, L0 − L_d*
    u2 = r * current(l0 * (1 + a - l))                # the sensor, L0 + ΔL_Θ − ΔL
    code = (k / emf) * (u1 - u2)                      # K = K_M·K_C·E
    assert np.allclose(code, circuit_code(a, l, d, k), rtol=1e-9, atol=1e-6)


def test_circuit_inversion_gives_a_minus_l():
    a, l = np.array([0.0, 0.02, 0.05]), np.array([0.0, 0.01, 0.018])
    c = circuit_code(a, l, 0.0186, 4.5e5)
    assert np.allclose(invert_code(c, 0.0186, 4.5e5), a - l, atol=1e-14)


def test_neighbour_blades_reduce_delta_c_by_10_percent_at_18mm_and_5_at_30(cols):
    n18, n24, n30 = (at(cols, f"neighbours_{p}mm_ideal", 0.5) for p in (18, 24, 30))
    assert -11 < n18 < -9 and -5.5 < n30 < -4.5 and n18 < n24 < n30 < 0
    for p in (18, 24, 30):  # grows monotonically as the clearance closes
        assert np.all(np.diff(np.abs(cols[f"neighbours_{p}mm_ideal"])) < 0)


def test_blade_temperature_about_20_percent_and_neighbours_lower_it(cols):
    own = at(cols, "blade_temp_own_24mm_ideal", 0.5)
    assert -22 < own < -18
    for p in (18, 24, 30):
        allb = at(cols, f"blade_temp_all_{p}mm_ideal", 0.5)
        assert own < allb < own + 3  # the neighbours take 1-3 % off
        assert 0 < at(cols, f"blade_temp_neighbours_{p}mm_ideal", 0.5) < 3


def test_axial_shift_at_most_5_percent_at_3mm(cols):
    for x in ("-3", "+3"):
        v = cols[f"axial_{x}mm_ideal"]
        assert np.max(np.abs(v)) <= 5.0 + 1e-9 and np.all(v < 0)
    assert at(cols, "axial_-3mm_ideal", 2.5) > -2.0


def test_fractional_factors_change_the_functions_little(cols):
    for name in cols:
        if name.endswith("_ideal") and not name.startswith("sensor_temp"):
            ide, rea = cols[name], cols[name.replace("_ideal", "_real")]
            # the seed: tens of times smaller than the function itself
            assert np.max(np.abs(rea - ide)) <= 0.04 * np.max(np.abs(ide)), name
    for p in (24, 30):
        assert np.max(np.abs(cols[f"neighbours_{p}mm_real"] - cols[f"neighbours_{p}mm_ideal"])) <= 0.3


def test_sensor_temperature_is_compensated_only_in_the_idealised_circuit(cols):
    assert np.allclose(cols["sensor_temp_a0.05_ideal"], 0, atol=1e-9)
    assert at(cols, "sensor_temp_a0.05_real", 0.5) < -5  # the under-compensation the chain removes


def test_influence_command_writes_table_and_plot(tmp_path, capsys):
    assert main(["influence", "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "1/(1 - d) = 1.0190" in out
    assert (tmp_path / "influence.png").stat().st_size > 10000
    header = (tmp_path / "influence.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "y_mm" and "neighbours_18mm_real" in header
