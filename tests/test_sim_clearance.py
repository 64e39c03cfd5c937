"""The clearance simulator: its truth agrees with its signals, its field and rotor sums with a
direct evaluation, the model's response with finite differences of the readings, and scenarios
replay bit for bit."""

import numpy as np
import pytest

from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.clearance import ClearanceScenario, draw_rotor, model_response, simulate, write
from pipeline.sim.eddy_sensor import EddySensor, rotor_inductance
from stages.clearance.circuit import invert_code


def offline_clearance(sim, use_q: bool):
    """A plain offline method on the raw codes: extremes around the truth passages -> clearance."""
    (probe,) = parse_rig(sim.rig_text).probes
    (cal_mm, cal_blade, cal_gap), d, k = probe.calibration.arrays(), probe.ld_over_l0, probe.circuit_gain_codes
    idx = sim.truth["index"]
    c = sim.code.astype(float)
    blade = np.array([c[i - 2:i + 3].min() for i in idx[1:-1]])
    gaps = np.array([c[a:b].max() for a, b in zip(idx[:-1], idx[1:])])
    gap = 0.5 * (gaps[:-1] + gaps[1:])
    f = (lambda x: invert_code(x, d, k)) if use_q else (lambda x: x)
    meas = f(gap) - f(blade)
    curve = f(cal_gap) - f(cal_blade)
    y = np.interp(meas, curve[::-1], cal_mm[::-1])
    return y - sim.truth["clearance_mm"][1:-1]


def test_truth_agrees_with_the_noise_free_signal():
    sim = simulate(ClearanceScenario(seed=11, duration_s=0.05, noise_codes=0.0, a_start=0.0, a_end=0.0,
                                     clearance_start_mm=0.8, clearance_end_mm=0.6, closing_tau_s=0.05))
    err = offline_clearance(sim, use_q=False)
    assert np.max(np.abs(err)) < 0.01  # mm; sample grid and neighbours' offsets only


def test_sensor_temperature_is_under_compensated_by_delta_c_and_removed_by_q():
    sim = simulate(ClearanceScenario(seed=12, duration_s=0.05, noise_codes=0.0, a_start=0.04, a_end=0.04,
                                     clearance_start_mm=0.7, clearance_end_mm=0.7))
    plain, q = offline_clearance(sim, use_q=False), offline_clearance(sim, use_q=True)
    assert np.mean(plain) > 0.03  # tens of µm: ΔC shrinks by about 2a, the clearance looks larger
    assert np.max(np.abs(q)) < 0.01


def test_passages_blades_revolutions_and_opr():
    s = ClearanceScenario(seed=13, duration_s=0.06, blades=24, pitch_mm=30.0, rpm_start=6000, rpm_end=9000)
    sim = simulate(s)
    tr = sim.truth
    t = tr["t_s"]
    expected = s.blades * (s.rpm_start + s.rpm_end) / 2 / 60 * s.duration_s
    assert abs(len(t) - expected) <= s.blades
    assert np.all(np.diff(t) > 0)
    nxt = (tr["blade"][:-1] + 1) % s.blades
    assert np.array_equal(tr["blade"][1:], nxt)  # blades pass in order
    wraps = np.flatnonzero(tr["blade"] == 0)
    assert np.all(np.diff(tr["revolution"][wraps]) == 1)
    rises = np.flatnonzero(np.diff((sim.opr > 2.5).astype(int)) == 1) + 1
    assert len(rises) == len(wraps) or len(rises) == len(wraps) - 1
    assert tr["revolution"][tr["index"] < rises[0]].max(initial=-1) == -1
    assert np.all(tr["revolution"][tr["index"] > rises[0]] >= 0)
    assert sim.code.dtype == np.int32 and -2 ** 15 <= sim.code.min() and sim.code.max() < 2 ** 15


def test_recording_holds_signals_truth_and_rig(tmp_path):
    s = ClearanceScenario(seed=14, duration_s=0.02, gaps_s=[[0.01, 0.001]])
    sim = simulate(s)
    path = tmp_path / "r.mcap"
    write(sim, path)
    src = McapSource(path)
    chunks = list(src)
    code = [c for c in chunks if c.signal == "/ecs1/code"]
    assert np.array_equal(np.concatenate([c.samples for c in code]), sim.code[sim.keep])
    ev = [c for c in chunks if c.signal == "/truth/ecs1/passages"]
    cols = {k: np.concatenate([e.fields[k] for e in ev]) for k in ("blade", "revolution", "clearance_mm", "t_ns")}
    assert np.array_equal(cols["blade"], sim.truth["blade"])
    assert np.array_equal(cols["t_ns"], sim.truth["index"] * 1000)
    assert parse_rig(src.rig_text).probes[0].calibration is not None


@pytest.mark.golden
@pytest.mark.parametrize("name", ["clearance_demo"])
def test_shipped_recording_regenerates_bit_for_bit(name):
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "recordings"
    s = ClearanceScenario.from_toml(root / f"{name}.scenario.toml")
    sim = simulate(s)
    shipped = [c for c in McapSource(root / f"{name}.mcap", topics=[f"/{s.probe}/code"])]
    assert np.array_equal(np.concatenate([c.samples for c in shipped]), sim.code[sim.keep])


def _pulse_then_blade_0(seed):
    """The first truth passage after each rising edge of the pulse (blade, revolution) and the
    pitches from the first edge to it."""
    s = ClearanceScenario(seed=seed, duration_s=0.02, blades=30, pitch_mm=24.0, rpm_start=12000, rpm_end=12000,
                          noise_codes=0.0)
    sim = simulate(s)
    rises = np.flatnonzero(np.diff((sim.opr > 2.5).astype(int)) == 1) + 1
    tr = sim.truth
    after = np.searchsorted(tr["index"], rises)
    after = after[after < len(tr["index"])]
    period = 60.0 / s.rpm_start * s.rate_hz / s.blades
    return tr["blade"][after], tr["revolution"][after], (tr["index"][after[0]] - rises[0]) / period


def test_the_pulse_sits_at_a_random_phase_and_blade_0_is_the_first_after_it():
    phases = []
    for seed in (41, 42, 43):
        blade, rev, psi = _pulse_then_blade_0(seed)
        assert len(blade) >= 2 and np.all(blade == 0) and np.array_equal(rev, np.arange(len(rev)))
        assert 0.0 <= psi < 1.0
        phases.append(psi)
    assert np.ptp(phases) > 0.1   # not always half a pitch


def test_a_fragment_calibration_shows_only_its_blades():
    s = ClearanceScenario(kind="calibration", seed=44, blades=40, pitch_mm=24.0, rpm_start=6000, rpm_end=6000,
                          duration_s=0.05, dwell_s=0.05, noise_codes=0.0, fragment_blades=5, setpoints_mm=[1.0])
    sim = simulate(s)
    probe = parse_rig(sim.rig_text).probes[0]
    d, k = probe.ld_over_l0, probe.circuit_gain_codes
    q = -invert_code(sim.code.astype(float), d, k)
    rev = int(round(60.0 / s.rpm_start * s.rate_hz))
    x = q[rev:2 * rev]
    from scipy.signal import find_peaks
    peaks, _ = find_peaks(x, prominence=0.2 * np.ptp(x))
    assert len(peaks) == 5
    assert np.allclose(np.diff(peaks), rev / s.blades, rtol=0.01)


@pytest.mark.parametrize("field", ["lorentz", "gauss_lorentz", "sech"])
def test_the_field_and_the_rotor_sum_against_a_direct_evaluation(field):
    """EddySensor.coupling against its formula written out here, and the simulator's per-sample
    sum over the blades (numba) against a plain sum with the rim distances."""
    e = EddySensor.from_dict({"field": field, "width_mm": 1.7, "tail_exponent": 0.8, "tail_fraction": 0.3,
                              "tail_width": 2.0})
    z, y = np.linspace(-40, 40, 81), 1.3
    w = 1.7 + 0.6 * y
    u = z / w
    shape = {"lorentz": (1 + u ** 2) ** -0.8,
             "gauss_lorentz": 0.7 * np.exp(-u ** 2) + 0.3 * (1 + (u / 2.0) ** 2) ** -0.8,
             "sech": 1 / np.cosh(u)}[field]
    direct = e.ld_over_l0 * np.exp((e.y_ref_mm - y) / e.decay_mm) * shape
    assert np.allclose(e.coupling(z, y), direct, rtol=1e-12, atol=0)
    s = ClearanceScenario(seed=45, blades=20, pitch_mm=20.0, sensor=dict(e.__dict__))
    rotor = draw_rotor(s)
    phi = np.array([0.1, 1.7, 4.0])
    yy = np.full(3, 1.1)
    got = rotor_inductance(phi, yy, rotor.offsets_mm, rotor.theta, s.radius_mm, e.shape(), np.ones(3))
    for k in range(3):
        ang = (phi[k] + rotor.theta + np.pi) % (2 * np.pi) - np.pi
        assert np.isclose(got[k], e.coupling(s.radius_mm * ang, 1.1 + rotor.offsets_mm).sum(), rtol=1e-12)


def test_the_model_response_against_finite_differences_of_the_readings():
    """stages.clearance.response's kernels, from the model's response table, against the change
    of the readings Δq_b = l(b) − ½·[l(b − ½) + l(b + ½)] of a rotor of equal blades when one
    blade's clearance, or its position, moves (direct sums over the blades)."""
    s = ClearanceScenario(blades=40, pitch_mm=17.0, sensor={"width_mm": 2.5})
    e, n, p, y0 = s.eddy, 40, 17.0, 1.2

    def readings(y, z):
        circ = n * p
        def l_at(x):
            d = (x[:, None] - z[None, :] + circ / 2) % circ - circ / 2
            return e.coupling(d, y[None, :]).sum(axis=1)
        mid = np.r_[0.5 * (z[:-1] + z[1:]), 0.5 * (z[-1] + z[0] + circ)]
        l_ii = l_at(mid)
        return l_at(z) - 0.5 * (l_ii + np.roll(l_ii, 1))

    z0, y = np.arange(n) * p, np.full(n, y0)
    base = readings(y, z0)
    h = 1e-4
    dy = readings(np.r_[y0 + h, y[1:]], z0) - base
    kappa = dy / dy.sum()
    dz = (readings(y, np.r_[z0[0] + h * p, z0[1:]]) - base) / (h * base.mean())   # per pitch
    model = model_response(s)
    taps = model["taps"]
    row = int(np.argmin(np.abs(np.asarray(model["clearance_mm"]) - y0)))
    k_model = np.asarray(model["kernel"]).reshape(-1, taps)[row]
    s_model = np.asarray(model["shift"]).reshape(-1, taps)[row]
    assert np.allclose(kappa[1:4], k_model[:3], rtol=2e-3)
    # blade b moves: the reading of blade b - k changes by σ_k (its neighbour k ahead moved)
    assert np.allclose(dz[-1:-4:-1], s_model[:3], rtol=5e-3)
