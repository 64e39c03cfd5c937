"""Torque stages alone and the whole chain: bit-identical output whatever the chunking."""

import numpy as np
import pytest

from pipeline import Chunk
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.torque import scenario_from_dict, simulate
from pipeline.testing import assert_chunk_invariant
from stages.torque.chain import build
from stages.torque.combine import StiffnessTorque
from stages.torque.phase import PhaseDifference
from stages.torque.separate import Separate
from stages.torque.model import rig_inertia_factor
from stages.torque.settings import PhaseSettings, SeparateSettings, TrackerSettings
from stages.torque.tracker import FrequencyTracker

NU_HELD = dict(gain=0.0, search_gain=0.0, reacquire_gain=0.0)  # ν never steps


def _tracker(f_min, f_max, f_init, **keys):
    """A tracker alone, on /v at 10 kHz, its outputs under /tr at 1 kHz."""
    return FrequencyTracker("/v", "/tr", TrackerSettings(f_min_hz=f_min, f_max_hz=f_max, f_init_hz=f_init, **keys),
                            output_rate_hz=1000.0)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    s = scenario_from_dict(dict(seed=5, duration_s=0.4, sample_rate_hz=50_000.0, teeth=30,
                                speed_rpm=9_000.0, natural_frequency_hz=140.0, f_init_hz=135.0,
                                f_min_hz=80.0, f_max_hz=250.0))
    path = tmp_path_factory.mktemp("inv") / "short.mcap"
    simulate(s, path)
    src = McapSource(path)
    d = collect(src)
    raw = {t: Chunk(t, 0, s.sample_rate_hz, d[t], "V") for t in ("/tach1/raw", "/tach2/raw")}
    return parse_rig(src.rig_text), raw


def test_whole_chain_is_chunk_invariant(short):
    rig, raw = short
    assert_chunk_invariant(lambda: build(rig.torque), raw, trials=2, single_samples=1500)


def test_each_stage_alone_is_chunk_invariant(short):
    rig, raw = short
    sep = lambda: [Separate("/tach1/raw", "/c", "/v", SeparateSettings(carrier_highpass_hz=1000.0),
                            search_hz=(80.0, 250.0), output_rate_hz=1000.0)]
    assert_chunk_invariant(sep, {"/tach1/raw": raw["/tach1/raw"]}, trials=2)
    phase = lambda: [PhaseDifference("/tach1/raw", "/tach2/raw", PhaseSettings(), teeth=rig.torque.teeth,
                                     psi0=rig.torque.phase_offset_rad, output_rate_hz=1000.0)]
    assert_chunk_invariant(phase, raw, trials=2)
    g, t = (tuple(np.random.default_rng(k).normal(0, 0.03, rig.torque.teeth)) for k in (1, 2))
    tables = PhaseSettings(tooth_errors_gearbox_rad=g, tooth_errors_turbine_rad=t)
    phase_t = lambda: [PhaseDifference("/tach1/raw", "/tach2/raw", tables, teeth=rig.torque.teeth,
                                       psi0=rig.torque.phase_offset_rad, output_rate_hz=1000.0)]
    assert_chunk_invariant(phase_t, raw, trials=2)
    rng = np.random.default_rng(3)
    t = np.arange(8000) / 10_000.0
    u = np.sin(2 * np.pi * 150 * t) * (1 + 0.5 * np.sin(2 * np.pi * 3 * t)) + 0.1 * rng.standard_normal(len(t))
    u[3000:3004] = np.nan
    track = lambda: [_tracker(80.0, 250.0, 135.0)]
    assert_chunk_invariant(track, {"/v": Chunk("/v", 0, 10_000.0, u, "V")}, trials=2)
    n = 600
    cols = {"/tw": rng.normal(0.017, 1e-4, n), "/fl": rng.integers(0, 2, n).astype(np.int32) * 32,
            "/nug": rng.normal(140, 1, n), "/lg": rng.integers(0, 2, n).astype(np.int32),
            "/nut": rng.normal(140, 1, n), "/lt": rng.integers(0, 2, n).astype(np.int32)}
    comb = lambda: [StiffnessTorque(*cols, k_j=rig_inertia_factor(rig.torque), amplitude_ratio=0.75)]
    assert_chunk_invariant(comb, {k: Chunk(k, 0, 1000.0, v, "") for k, v in cols.items()}, trials=2)


def test_tracker_finds_a_clean_tone_and_holds_it_through_amplitude_swings():
    """A tone 10 % above the start, amplitude swinging by 90 %: found, then held within 1 %."""
    t = np.arange(30_000) / 10_000.0
    amp = 1 - 0.9 * 0.5 * (1 - np.cos(2 * np.pi * 1.3 * t))
    u = amp * np.sin(2 * np.pi * 165.0 * t) + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    tr = _tracker(80.0, 250.0, 150.0)
    out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
    nu, lock = out["/tr/nu"], out["/tr/lock"]
    assert np.median(np.abs(nu[500:] / 165.0 - 1)) < 0.01
    assert np.all(np.abs(nu[1000:] / 165.0 - 1) < 0.01)
    assert lock[1000:].mean() > 0.9


def _noise_driven_line(seed, f0=100.0, zeta=0.01, fs=10_000.0, dur=10.0):
    """Velocity of a resonance (f0, ζ) driven by white noise whose amplitude swings by 90 % at 0.7 Hz."""
    from scipy.signal import lfilter
    rng = np.random.default_rng(seed)
    t = np.arange(int(dur * fs)) / fs
    drive = rng.standard_normal(len(t)) * (1 - 0.9 * 0.5 * (1 - np.cos(2 * np.pi * 0.7 * t)))
    w, r = 2 * np.pi * f0 / fs, np.exp(-zeta * 2 * np.pi * f0 / fs)
    y = lfilter([1.0, -1.0], [1.0, -2 * r * np.cos(w * np.sqrt(1 - zeta ** 2)), r * r], drive)
    return (y / y.std()).astype(np.float32)


@pytest.mark.parametrize("seed", [20, 23])
def test_tracker_stays_near_a_noise_driven_line_through_weak_drive(seed):
    """A 100 Hz, 1 % damped line searched from +10 %: once found, ν never runs far off when the
    drive is weak (a full-speed re-search ran it 5-18 % away on these seeds)."""
    u = _noise_driven_line(seed)
    tr = _tracker(60.0, 170.0, 110.0)
    out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
    e = np.abs(out["/tr/nu"][1000:] / 100.0 - 1)
    lock = out["/tr/lock"][1000:] > 0
    assert np.quantile(e, 0.99) < 0.035
    assert np.median(e[lock]) < 0.006
    assert lock.mean() > 0.7


def test_line_frequency_is_read_off_its_band_not_off_nu():
    """ν held 3 % below a tone (no steps at all): the frequency output still reads the tone."""
    t = np.arange(20_000) / 10_000.0
    u = np.sin(2 * np.pi * 165.0 * t) + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    tr = _tracker(80.0, 250.0, 160.0, **NU_HELD)
    out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
    assert np.all(out["/tr/nu"] == 160.0)
    assert np.max(np.abs(out["/tr/frequency"][300:] / 165.0 - 1)) < 0.003
    assert np.isnan(out["/tr/frequency"][0])


@pytest.mark.parametrize("offset", [0.0, 0.03, -0.03])
def test_a_real_tone_reads_without_its_negative_frequency_image(offset):
    """A real input leaves an image at −f in any complex band; in the three resonant filters' sum
    it read this tone about 0.25 % low until subtracted; the flat band's is under 10⁻³."""
    f = 160.0 * (1 + offset)
    u = np.sin(2 * np.pi * f * np.arange(20_000) / 10_000.0)
    tr = _tracker(80.0, 250.0, 160.0, **NU_HELD)
    out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
    assert abs(out["/tr/frequency"][-1] / f - 1) < 0.0005


@pytest.mark.parametrize("seed", [3, 4])
def test_reading_of_a_noise_driven_line_hardly_leans_towards_nu(seed):
    """ν held 3 % below and 3 % above a noise-driven line: the mean reading moves by under 0.2 %
    either way (0.15-0.17 % on these seeds; read off the three filters' sum, 0.24-0.29 %)."""
    u = _noise_driven_line(seed)
    means = []
    for nu in (97.0, 103.0):
        tr = _tracker(60.0, 170.0, nu, **NU_HELD)
        out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
        means.append(np.mean(out["/tr/frequency"][1000:]))
    assert abs(means[1] - means[0]) / 2 < 0.2  # Hz, of 100


@pytest.mark.parametrize("seed", [20, 23])
def test_tracker_stays_locked_on_a_noise_driven_line(seed):
    """Once found, the lock holds while the line stays within a filter spacing of ν (it had
    dropped whenever the envelopes looked off-centre), and the frequency output follows it."""
    u = _noise_driven_line(seed)
    tr = _tracker(60.0, 170.0, 110.0)
    out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
    lock = out["/tr/lock"][1000:] > 0
    e = np.abs(out["/tr/frequency"][1000:] / 100.0 - 1)
    assert lock.mean() > 0.95
    assert np.median(e[lock]) < 0.01 and np.quantile(e[lock], 0.99) < 0.05


def test_tracker_does_not_lock_on_noise():
    u = np.random.default_rng(4).standard_normal(40_000).astype(np.float32)
    tr = _tracker(60.0, 170.0, 110.0)
    out = {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}
    assert out["/tr/lock"].mean() < 0.01
