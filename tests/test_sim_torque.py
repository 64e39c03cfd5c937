"""The torque bench simulator: its truth agrees with its raw signals, and it is reproducible."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from pipeline.cli import main
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.torque import load_scenario, scenario_from_dict, simulate
from stages.torque.model import rig_inertia_factor
from stages.torque.settings import TrackerSettings

REPO = Path(__file__).resolve().parents[1]
# a bench unlike the demo's: other seed, teeth, speed, mode, sample rate
SCENARIO = dict(seed=11, duration_s=1.5, sample_rate_hz=80_000.0, truth_rate_hz=4_000.0, teeth=52,
                speed_rpm=7_500.0, natural_frequency_hz=210.0, damping_ratio=0.012,
                inertia_turbine=2.3, inertia_propellers=[120.0, 170.0], gear_ratios=[6.1, 5.2],
                design_torque_nm=20_000.0, torque_nm=[[0.0, 20_000.0], [0.8, 20_000.0], [1.2, 24_000.0]],
                mount_phase_rad=-2.0, pitch_error_rad=0.05, f_min_hz=100.0, f_max_hz=300.0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    s = scenario_from_dict(dict(SCENARIO))
    path = tmp_path_factory.mktemp("sim") / "bench.mcap"
    simulate(s, path)
    src = McapSource(path)
    return s, parse_rig(src.rig_text), collect(src)


def test_magnitudes_within_design_ranges(recording):
    s, rig, d = recording
    tw = np.degrees(d["/truth/twist"])
    assert 0.5 < np.median(tw) < 1.5
    rpm = d["/truth/speed"] * 60 / (2 * math.pi)
    assert 6_000 < rpm.min() and rpm.max() < 15_000
    assert 3_000 < s.teeth * rpm.min() / 60 and s.teeth * rpm.max() / 60 < 15_000
    assert d["/tach1/raw"].dtype == np.float32 and d["/tach2/raw"].dtype == np.float32
    assert rig.torque.teeth == s.teeth and rig.torque.setting(TrackerSettings).f_max_hz == 300.0


def test_truth_relations(recording):
    """Torque = c·δα (eq. 17) and ω̃² = c·k_J with the rig's inertias (eq. 22)."""
    _, rig, d = recording
    assert np.allclose(d["/truth/torque"], d["/truth/stiffness"] * d["/truth/twist"], rtol=1e-12)
    w = 2 * math.pi * d["/truth/frequency"]
    assert np.allclose(w ** 2, d["/truth/stiffness"] * rig_inertia_factor(rig.torque), rtol=1e-12)


def _carrier_phase(u, fs, f_lo, f_hi):
    sos = signal.butter(4, [f_lo, f_hi], "bandpass", fs=fs, output="sos")
    return np.unwrap(np.angle(signal.hilbert(signal.sosfiltfilt(sos, u.astype(np.float64)))))


def test_truth_twist_and_speed_from_hilbert_phase(recording):
    """Offline: Hilbert phases of the two carriers, difference over whole revolutions = n·δα + ψ0."""
    s, rig, d = recording
    fs, n = s.sample_rate_hz, s.teeth
    f_tooth = n * s.speed_rpm / 60
    p1 = _carrier_phase(d["/tach1/raw"], fs, 0.6 * f_tooth, 1.5 * f_tooth)
    p2 = _carrier_phase(d["/tach2/raw"], fs, 0.6 * f_tooth, 1.5 * f_tooth)
    rev = int(round(fs * 60 / s.speed_rpm))
    box = np.ones(rev) / rev
    psi = np.convolve(p2 - p1, box, mode="same")
    k = np.round((psi[rev] - rig.torque.phase_offset_rad - n * d["/truth/twist"][0]) / (2 * np.pi))
    twist = (psi - 2 * np.pi * k - rig.torque.phase_offset_rad) / n
    decim = int(fs / s.truth_rate_hz)
    truth = np.convolve(d["/truth/twist"], np.ones(rev // decim) / (rev // decim), mode="same")
    sl = slice(2 * rev // decim, len(truth) - 2 * rev // decim)
    err = np.abs(twist[::decim][sl] / truth[sl] - 1)
    assert np.median(err) < 0.005, np.median(err)
    speed = np.gradient(np.convolve(p1, box, mode="same"))[::decim] * fs / n
    assert np.median(np.abs(speed[sl] / d["/truth/speed"][sl] - 1)) < 1e-3


def test_truth_frequency_is_the_vibration_peak(recording):
    """The PSD peak of both sensors' low-passed signals sits at the truth's torsional frequency."""
    s, _, d = recording
    fs = s.sample_rate_hz
    sos = signal.butter(6, 2 * s.f_max_hz, fs=fs, output="sos")
    f_true = d["/truth/frequency"][0]
    amps = []
    for topic in ("/tach1/raw", "/tach2/raw"):
        v = signal.sosfiltfilt(sos, d[topic].astype(np.float64))[::8]
        f, p = signal.welch(v, fs=fs / 8, nperseg=len(v) // 4)
        band = (f > s.f_min_hz) & (f < s.f_max_hz)
        peak = f[band][np.argmax(p[band])]
        near = np.abs(f - peak) < 10.0
        centroid = np.sum(f[near] * p[near]) / np.sum(p[near])
        assert abs(centroid / f_true - 1) < 0.01, (centroid, f_true)
        amps.append(np.sqrt(p[band].sum()))
    (j1, j2), (i1, i2) = s.inertia_propellers, s.gear_ratios
    ratio = s.inertia_turbine * (i1 ** 2 / j1 + i2 ** 2 / j2)  # eq. 9
    assert amps[0] / amps[1] == pytest.approx(ratio, rel=0.05)


@pytest.mark.golden
def test_demo_regenerates_bit_for_bit(tmp_path):
    demo = REPO / "recordings" / "torque_demo.mcap"
    out = tmp_path / "again.mcap"
    assert main(["simulate", "torque", "--scenario", str(REPO / "recordings" / "torque_demo.scenario.toml"),
                 "--out", str(out)]) == 0
    a, b = collect(McapSource(demo)), collect(McapSource(out))
    assert a.keys() == b.keys() and len(a) == 7
    for topic in a:
        assert a[topic].dtype == b[topic].dtype and np.array_equal(a[topic], b[topic]), topic
    assert McapSource(demo).rig_text == McapSource(out).rig_text


def test_bad_scenario_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("teeth = 40\nspeeed_rpm = 3\n")
    assert main(["simulate", "torque", "--scenario", str(bad), "--out", str(tmp_path / "x.mcap")]) == 2
    assert "speeed_rpm" in capsys.readouterr().err


def test_seed_override_changes_noise_only(tmp_path):
    s = load_scenario(REPO / "recordings" / "torque_demo.scenario.toml", seed=5, duration_s=0.05)
    assert s.seed == 5 and s.duration_s == 0.05 and s.teeth == 40


def test_damping_ratio_is_the_modal_damping():
    """The scenario's damping is that of the torsional mode, propeller loads included."""
    from pipeline.sim.torque import modal_damping, shaft_damping
    s = scenario_from_dict(dict(SCENARIO))
    (i1, i2) = s.gear_ratios
    wb0 = s.speed_rpm * 2 * math.pi / 60 / (i1 + i2)
    q1, q2 = (i * s.design_torque_nm / wb0 ** 2 for i in (i1, i2))
    beta = shaft_damping(s, q1, q2, wb0)
    assert modal_damping(s, beta, q1, q2, wb0) == pytest.approx(s.damping_ratio, rel=0.02)
    assert 0 < modal_damping(s, 0.0, q1, q2, wb0) < s.damping_ratio


FAMILIES = {name: REPO / "recordings" / "scenarios" / f"torque_family_{name}.toml" for name in ("emf", "phase", "low")}


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_family_draws_stay_within_design_magnitudes(name):
    """Every realisation of a family is a bench DESIGN.md allows: 30-60 teeth, 6-15 krpm, a
    carrier of 3-15 kHz with five samples a tooth, a mode of 50-300 Hz inside the search range,
    a ±10 % start, 0.5-1.5° of twist; the draws are reproducible and differ between seeds."""
    from pipeline.sim.torque import family_scenario
    seen = set()
    for seed in range(0, 400, 7):
        s = family_scenario(FAMILIES[name], seed)
        assert s == family_scenario(FAMILIES[name], seed)
        tooth = s.teeth * s.speed_rpm / 60
        assert 30 <= s.teeth <= 60 and 6000 <= s.speed_rpm <= 15000
        assert 3000 <= tooth <= 15000 and tooth <= s.sample_rate_hz / 5
        assert 50 <= s.natural_frequency_hz <= 300 and s.f_min_hz < s.natural_frequency_hz < s.f_max_hz
        assert abs(s.f_init_hz / s.natural_frequency_hz - 1) == pytest.approx(0.1)
        twist = math.degrees(s.design_torque_nm / s.stiffness0)
        assert 0.5 <= twist <= 1.5
        assert (s.vibration_v_per_rad_s == 0) == (name == "phase")
        seen.add(round(s.natural_frequency_hz, 6))
    assert len(seen) > 50


def test_phase_only_sensors_carry_the_mode_in_the_carrier_alone(tmp_path):
    """With no additive EMF the sensors' low band holds no torsional line, while the twist does:
    the vibration reaches them only as the carrier's phase and speed-proportional amplitude."""
    from pipeline.sim.torque import family_scenario
    s = family_scenario(FAMILIES["phase"], 7)
    simulate(scenario_from_dict(dict(vars(s), duration_s=1.0)), tmp_path / "p.mcap")
    d = collect(McapSource(tmp_path / "p.mcap"))
    fs, f0 = s.sample_rate_hz, s.natural_frequency_hz

    def prominence(x, rate):
        f, p = signal.welch(x, fs=rate, nperseg=len(x) // 4)
        near = np.abs(f - f0) < 0.05 * f0
        band = (f > 0.5 * f0) & (f < 2 * f0)
        return p[near].max() / np.median(p[band])

    low = signal.sosfiltfilt(signal.butter(6, 2 * s.f_max_hz, fs=fs, output="sos"), d["/tach1/raw"].astype(float))
    assert prominence(low[::10], fs / 10) < 5
    assert prominence(d["/truth/twist"] - d["/truth/twist"].mean(), s.truth_rate_hz) > 100
