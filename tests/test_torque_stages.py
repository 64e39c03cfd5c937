"""Torque stages alone and the whole chain: bit-identical output whatever the chunking, and each
stage's own behaviour on signals whose answer is known."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter, sosfilt

from pipeline import Chunk, run_stage
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import dump_rig, parse_rig
from pipeline.sim.torque import scenario_from_dict, simulate
from pipeline.testing import assert_chunk_invariant
from stages.torque import flags as F
from stages.torque.acquire import spectral_peak
from stages.torque.chain import build
from stages.torque.combine import StiffnessTorque
from stages.torque.phase import PhaseDifference
from stages.torque.separate import VIBRATION_HP_ORDER, VIBRATION_LP_ORDER, Separate, band_sos
from stages.torque.settings import PhaseSettings, SeparateSettings, StiffnessSettings, TrackerSettings
from stages.torque.stiffness import INPUTS, ROUTES, StiffnessTracker
from stages.torque.tooth_iq import segment_sums, window_phase
from stages.torque.tracker import FrequencyTracker
from stages.torque.twist import TwistSmoother

NU_HELD = dict(gain=0.0, search_gain=0.0, reacquire_gain=0.0, acquire_s=0.0)  # ν never moves


def _tracker(f_min, f_max, f_init, **keys):
    """A tracker alone, on /v at 10 kHz, its outputs under /tr at 1 kHz."""
    return FrequencyTracker("/v", "/tr", TrackerSettings(f_min_hz=f_min, f_max_hz=f_max, f_init_hz=f_init, **keys),
                            output_rate_hz=1000.0)


def _track(u, *args, **keys):
    tr = _tracker(*args, **keys)
    return {c.signal: c.samples for c in tr.process(Chunk("/v", 0, 10_000.0, u, "V"))}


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


def test_causal_chain_is_chunk_invariant_and_carries_the_contract_topics(short):
    rig, raw = short
    table = rig.raw
    table["torque"]["reading"] = "causal"
    causal = parse_rig(dump_rig(table)).torque
    assert_chunk_invariant(lambda: build(causal), raw, trials=1, single_samples=500)
    outs = {o for st in build(causal) for o in st.outputs}
    assert {"/torque/frequency", "/torque/twist", "/torque/torque", "/torque/valid"} <= outs
    assert not any(o.startswith("/torque/causal/") for o in outs)
    assert not any(type(st).__name__ == "TwistSmoother" for st in build(causal))


def test_each_stage_alone_is_chunk_invariant(short):
    rig, raw = short
    sep = lambda: [Separate("/tach1/raw", "/c", "/v", SeparateSettings(carrier_highpass_hz=1000.0),
                            search_hz=(80.0, 250.0), output_rate_hz=1000.0)]
    assert_chunk_invariant(sep, {"/tach1/raw": raw["/tach1/raw"]}, trials=2)
    kw = dict(teeth=rig.torque.teeth, psi0=rig.torque.phase_offset_rad, output_rate_hz=1000.0,
              search_hz=(80.0, 250.0), grid_hz=10_000.0)
    phase = lambda: [PhaseDifference("/tach1/raw", "/tach2/raw", PhaseSettings(), **kw)]
    assert_chunk_invariant(phase, raw, trials=2)
    g, t = (tuple(np.random.default_rng(k).normal(0, 0.03, rig.torque.teeth)) for k in (1, 2))
    tables = PhaseSettings(tooth_errors_gearbox_rad=g, tooth_errors_turbine_rad=t)
    assert_chunk_invariant(lambda: [PhaseDifference("/tach1/raw", "/tach2/raw", tables, **kw)], raw, trials=1)
    rng = np.random.default_rng(3)
    t = np.arange(8000) / 10_000.0
    u = np.sin(2 * np.pi * 150 * t) * (1 + 0.5 * np.sin(2 * np.pi * 3 * t)) + 0.1 * rng.standard_normal(len(t))
    u[3000:3004] = np.nan
    assert_chunk_invariant(lambda: [_tracker(80.0, 250.0, 135.0)], {"/v": Chunk("/v", 0, 10_000.0, u, "V")}, trials=2)
    truth, teeth, rate, u = _twist_routes(rng, len(t))
    teeth[5000:5100] = rate[5000:5300] = np.nan
    smoother = lambda: [TwistSmoother("/g", "/r", ("/vg", "/vt"), "/tw", cutoff_hz=180.0,
                                      output_rate_hz=1000.0, search_hz=SMOOTH_SEARCH)]
    inputs = {"/g": teeth, "/r": rate, "/vg": -0.25 * u, "/vt": 0.75 * u}
    assert_chunk_invariant(smoother, {k: Chunk(k, 0, 10_000.0, v, "") for k, v in inputs.items()}, trials=2)
    n = 800
    cols = {"/tw": rng.normal(0.017, 1e-4, n), "/fl": rng.integers(0, 2, n).astype(np.int32) * 32,
            "/c": rng.normal(5e5, 1e3, n), "/lk": rng.integers(0, 2, n).astype(np.int32)}
    comb = lambda: [StiffnessTorque(*cols)]
    assert_chunk_invariant(comb, {k: Chunk(k, 0, 1000.0, v, "") for k, v in cols.items()}, trials=2)
    readings = _readings(rng, n)
    kf = lambda: [StiffnessTracker("/tr", StiffnessSettings(lag_s=0.3), k_j=0.1, reading_s=0.1)]
    assert_chunk_invariant(kf, {k: Chunk(k, 0, 1000.0, v, "") for k, v in readings.items()}, trials=2)


SMOOTH_SEARCH = (60.0, 180.0)   # the smoother's search range: the vibration band 30-360 Hz


def _twist_routes(rng, n, fs=10_000.0, emf=-4.0):
    """A twist 0.017 rad with a 110 Hz oscillation of ~3 % whose amplitude swings, on a grid at
    ``fs``: (truth, per-tooth twist with 0.3 % white noise, its rate through the vibration
    band, the EMF difference ``emf``·(the truth's rate) through the same band)."""
    t = np.arange(n) / fs
    truth = 0.017 * (1 + 0.03 * np.sin(2 * np.pi * 110 * t) * (1 + 0.5 * np.sin(2 * np.pi * 2 * t)))
    teeth = truth + 5e-5 * rng.standard_normal(n)
    band = np.concatenate([band_sos(VIBRATION_LP_ORDER, 2 * SMOOTH_SEARCH[1], "lowpass", fs),
                           band_sos(VIBRATION_HP_ORDER, 0.5 * SMOOTH_SEARCH[0], "highpass", fs)])
    rate = sosfilt(band, np.diff(teeth, prepend=teeth[0]) * fs)
    u = sosfilt(band, emf * np.diff(truth, prepend=truth[0]) * fs)
    return truth, teeth, rate, u


def test_twist_smoother_takes_the_oscillation_from_a_coherent_emf():
    """The smoothed twist with the EMF's oscillation errs at most 0.6 times as much as the
    teeth's alone (whose noise stays below the 5 Hz crossover only); with a vibration component
    of noise alone (no EMF) the output is the teeth's smoothing, bit for bit."""
    truth, teeth, rate, u = _twist_routes(np.random.default_rng(7), 20_000)

    def smoothed(u):
        st = TwistSmoother("/g", "/r", ("/vg", "/vt"), "/tw", cutoff_hz=180.0, output_rate_hz=1000.0,
                           search_hz=SMOOTH_SEARCH)
        ch = [[Chunk(k, 0, 10_000.0, v, "")] for k, v in (("/g", teeth), ("/r", rate), ("/vg", 0 * u), ("/vt", u))]
        return np.concatenate([c.samples for c in run_stage(st, *ch)])

    fused, alone = smoothed(u), smoothed(np.zeros_like(u))
    noise = smoothed(1e-3 * np.random.default_rng(8).standard_normal(len(u)))
    err = lambda y: np.median(np.abs(y[500:1900] / truth[::10][500:1900] - 1))   # noqa: E731
    assert err(fused) < 0.6 * err(alone), (err(fused), err(alone))
    assert np.array_equal(noise, alone)


def test_twist_smoother_learns_the_sensors_relative_polarity():
    """The EMF split between the two sensors in antiphase, as eq. 9 puts one mode, or with one
    sensor's leads the other way round (in phase): the smoother learns which and fuses alike.
    With equal shares and the leads reversed, the difference of the two components is zero, so a
    chain that assumed the polarity would fall back to the teeth alone."""
    truth, teeth, rate, u = _twist_routes(np.random.default_rng(7), 20_000)

    def smoothed(vg, vt):
        st = TwistSmoother("/g", "/r", ("/vg", "/vt"), "/tw", cutoff_hz=180.0, output_rate_hz=1000.0,
                           search_hz=SMOOTH_SEARCH)
        ch = [[Chunk(k, 0, 10_000.0, v, "")] for k, v in (("/g", teeth), ("/r", rate), ("/vg", vg), ("/vt", vt))]
        return np.concatenate([c.samples for c in run_stage(st, *ch)])

    err = lambda y: np.median(np.abs(y[500:1900] / truth[::10][500:1900] - 1))   # noqa: E731
    antiphase, reversed_leads = smoothed(-0.5 * u, 0.5 * u), smoothed(0.5 * u, 0.5 * u)
    alone = smoothed(np.zeros_like(u), np.zeros_like(u))
    assert err(antiphase) < 0.6 * err(alone), (err(antiphase), err(alone))
    assert err(reversed_leads) < 0.6 * err(alone), (err(reversed_leads), err(alone))
    assert abs(err(reversed_leads) / err(antiphase) - 1) < 0.1, (err(reversed_leads), err(antiphase))


def _readings(rng, n, f=140.0, gap=None):
    """Synthetic route readings for the stiffness tracker: the gearbox route reads f ± 1 %,
    the others nothing (NaN), ``gap`` a range of samples where no route reads."""
    out = {}
    for r in ROUTES:
        for k in INPUTS:
            out[f"/tr/{r}/{k}"] = np.full(n, np.nan)
    out["/tr/gearbox/frequency"] = f * (1 + 0.01 * rng.standard_normal(n))
    out["/tr/gearbox/spread"] = np.full(n, 0.01 * f)
    out["/tr/gearbox/lbr"] = np.full(n, 20.0)
    if gap is not None:  # the line gone: no reading, the band as its surroundings
        out["/tr/gearbox/frequency"][gap] = out["/tr/gearbox/spread"][gap] = np.nan
        out["/tr/gearbox/lbr"][gap] = 1.2
    return out


def _window_phase(ring, t_a, t_b, t_c, newest):
    """The phase of the two-tooth window [t_a, t_c] centred on t_b, as the phase stage forms it."""
    rise_g, _, rise_t, _ = segment_sums(ring, t_a, t_b, newest)
    _, fall_g, _, fall_t = segment_sums(ring, t_b, t_c, newest)
    return window_phase(rise_g + fall_g, rise_t + fall_t)


def test_tooth_phase_from_every_sample_is_the_carriers_phase_difference():
    """Two carriers with a second harmonic, 7-20 samples per tooth, a known phase difference:
    the two-tooth Hann window centred on a gearbox tooth (its crossings found by straight lines
    between samples) reads it within 2 mrad at 7 samples per tooth, 1 mrad at 9.4, 0.4 mrad at
    13 and 0.05 mrad at 20, whatever the tooth's sub-sample position (worst of 300 positions:
    1.4, 0.7, 0.25, 0.03 mrad; the one-tooth window of the straight lines through the samples
    needed 5, 1 and 0.1 mrad at 7, 13 and 20); with noise it scatters less than half as much
    as the zero crossings' reading."""
    rng = np.random.default_rng(0)
    for spt, tol in ((7.3, 2e-3), (9.4, 1e-3), (12.6, 4e-4), (19.9, 5e-5)):
        for psi in (-2.5, 0.3, 1.7):
            i = np.arange(400.0)
            ph = 2 * np.pi * (i + rng.uniform()) / spt
            x = lambda p: np.sin(p) + 0.15 * np.sin(2 * p + 0.7)   # noqa: E731
            ring = np.zeros((512, 2))
            ring[:400, 0], ring[:400, 1] = x(ph), 1.1 * x(ph + psi)
            t_a = _upward(ring[:, 0], 100)
            t_b = _upward(ring[:, 0], int(t_a) + 2)
            t_c = _upward(ring[:, 0], int(t_b) + 2)
            d = _window_phase(ring, t_a, t_b, t_c, 399)
            assert abs(math.remainder(d - psi, 2 * math.pi)) < tol, (spt, psi, d)
    spt, n_teeth = 12.6, 300
    i = np.arange(int(spt * (n_teeth + 2)))
    ph = 2 * np.pi * i / spt
    clean = np.sin(ph)
    noisy = np.stack([clean, np.sin(ph + 0.4)], 1) + 0.01 * rng.standard_normal((len(i), 2))
    ring = np.zeros((1 << 13, 2))
    ring[:len(i)] = noisy
    iq, cross = [], []
    t_a = _upward(noisy[:, 0], 20)
    t_b = _upward(noisy[:, 0], int(t_a) + 2)
    for _ in range(n_teeth - 10):
        t_c = _upward(noisy[:, 0], int(t_b) + 2)
        iq.append(_window_phase(ring, t_a, t_b, t_c, len(i) - 1))
        cross.append(2 * np.pi * (_upward(noisy[:, 1], int(t_b) - 8) - t_b) / spt)
        t_a, t_b = t_b, t_c
    assert np.std(iq) < 0.5 * np.std(np.mod(np.array(cross) + 0.4 + np.pi, 2 * np.pi)), (np.std(iq), np.std(cross))
    # the ring no longer holding the segment: unknown
    assert np.isnan(segment_sums(ring, 10.0, 22.6, len(ring) + 30)[0])


def _upward(x, start):
    """The first upward zero crossing of ``x`` at or after ``start`` (linear between samples)."""
    k = start + np.flatnonzero((x[start:-1] < 0) & (x[start + 1:] >= 0))[0]
    return k + x[k] / (x[k] - x[k + 1])


def test_tracker_finds_a_clean_tone_and_holds_it_through_amplitude_swings():
    """A tone 10 % above the start, amplitude swinging by 90 %: found, then held within 1 %."""
    t = np.arange(30_000) / 10_000.0
    amp = 1 - 0.9 * 0.5 * (1 - np.cos(2 * np.pi * 1.3 * t))
    u = amp * np.sin(2 * np.pi * 165.0 * t) + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    out = _track(u, 80.0, 250.0, 150.0)
    nu, lock = out["/tr/nu"], out["/tr/lock"]
    assert np.median(np.abs(nu[500:] / 165.0 - 1)) < 0.01
    assert np.all(np.abs(nu[1000:] / 165.0 - 1) < 0.01)
    assert lock[1000:].mean() > 0.9


def _noise_driven_line(seed, f0=100.0, zeta=0.01, fs=10_000.0, dur=10.0):
    """Velocity of a resonance (f0, ζ) driven by white noise whose amplitude swings by 90 % at 0.7 Hz."""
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
    out = _track(_noise_driven_line(seed), 60.0, 170.0, 110.0)
    e = np.abs(out["/tr/nu"][1000:] / 100.0 - 1)
    lock = out["/tr/lock"][1000:] > 0
    assert np.quantile(e, 0.99) < 0.035
    assert np.median(e[lock]) < 0.006
    assert lock.mean() > 0.7


def test_line_frequency_is_read_off_its_band_not_off_nu():
    """ν held 3 % below a tone (no steps, no seeding): the frequency output still reads the tone."""
    t = np.arange(20_000) / 10_000.0
    u = np.sin(2 * np.pi * 165.0 * t) + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    out = _track(u, 80.0, 250.0, 160.0, **NU_HELD)
    assert np.all(out["/tr/nu"] == 160.0)
    assert np.max(np.abs(out["/tr/frequency"][300:] / 165.0 - 1)) < 0.003
    assert np.isnan(out["/tr/frequency"][0])


@pytest.mark.parametrize("offset", [0.0, 0.03, -0.03])
def test_a_real_tone_reads_without_its_negative_frequency_image(offset):
    """A real input leaves an image at −f in any complex band; the flat band's is under 10⁻³."""
    f = 160.0 * (1 + offset)
    u = np.sin(2 * np.pi * f * np.arange(20_000) / 10_000.0)
    out = _track(u, 80.0, 250.0, 160.0, **NU_HELD)
    assert abs(out["/tr/frequency"][-1] / f - 1) < 0.0005


@pytest.mark.parametrize("seed", [3, 4])
def test_reading_of_a_noise_driven_line_hardly_leans_towards_nu(seed):
    """ν held 3 % below and 3 % above a noise-driven line: the mean reading moves by under 0.2 %
    either way (read off the three filters' sum, 0.24-0.29 %)."""
    u = _noise_driven_line(seed)
    means = [np.mean(_track(u, 60.0, 170.0, nu, **NU_HELD)["/tr/frequency"][1000:]) for nu in (97.0, 103.0)]
    assert abs(means[1] - means[0]) / 2 < 0.2  # Hz, of 100


def test_a_background_rising_with_frequency_does_not_lean_the_reading():
    """A noise-driven line under a differentiated white noise band-passed like the phase route's
    (its background, line to background about 7): the tilt's share of the lag product is taken
    out, so the reading leans by under 0.1 % against the same line alone."""
    from scipy.signal import butter, sosfilt
    rng = np.random.default_rng(8)
    line = _noise_driven_line(5)
    band = butter(4, 340.0, fs=10_000.0, output="sos"), butter(2, 30.0, "highpass", fs=10_000.0, output="sos")
    noise = sosfilt(band[1], sosfilt(band[0], np.diff(rng.standard_normal(len(line) + 1)))) * 40.0
    out = _track((line + noise).astype(np.float32), 60.0, 170.0, 100.0, **NU_HELD)
    clean = _track(line, 60.0, 170.0, 100.0, **NU_HELD)
    lean = np.mean(out["/tr/frequency"][1000:]) - np.mean(clean["/tr/frequency"][1000:])
    assert 3 < np.median(out["/tr/lbr"][1000:]) < 8
    assert abs(lean) < 0.1, lean  # Hz, of 100


@pytest.mark.parametrize("seed", [20, 23])
def test_tracker_stays_locked_on_a_noise_driven_line(seed):
    """Once found, the lock holds while the line stays within a filter spacing of ν, and the
    frequency output follows it; its spread is about the line's half-width (1 Hz)."""
    out = _track(_noise_driven_line(seed), 60.0, 170.0, 110.0)
    lock = out["/tr/lock"][1000:] > 0
    e = np.abs(out["/tr/frequency"][1000:] / 100.0 - 1)
    assert lock.mean() > 0.95
    assert np.median(e[lock]) < 0.01 and np.quantile(e[lock], 0.99) < 0.05
    spread = out["/tr/spread"][1000:]
    assert np.array_equal(np.isnan(spread), ~lock)
    assert 0.4 < np.median(spread[lock]) < 3.0


def test_tracker_does_not_lock_on_noise():
    out = _track(np.random.default_rng(4).standard_normal(40_000).astype(np.float32), 60.0, 170.0, 110.0)
    assert out["/tr/lock"].mean() < 0.01
    assert np.nanmedian(out["/tr/lbr"]) < 1.5


@pytest.mark.parametrize("seed,f0", [(30, 70.0), (31, 150.0), (32, 240.0)])
def test_acquisition_seeds_nu_at_a_noise_driven_line_from_a_short_spectrum(seed, f0):
    """From 10 % off, a 1 % damped line: 0.1 s of input put ν within 5 % (the line's own scatter
    over so short a time), the tracker locked by 0.15 s and its reading within 2 % at 0.25 s
    (the search of eq. 20 alone took most of 0.5 s, seed 000's fig. 4)."""
    u = _noise_driven_line(seed, f0=f0, dur=1.0)
    f, prominence = spectral_peak(u[:1000].astype(np.float64), 1e-4, 0.6 * f0, 1.6 * f0)
    assert abs(f / f0 - 1) < 0.05 and prominence > 15
    out = _track(u, 0.6 * f0, 1.6 * f0, 1.1 * f0)
    assert 0 < np.argmax(out["/tr/lock"] > 0) < 150
    assert abs(out["/tr/frequency"][250] / f0 - 1) < 0.02 and out["/tr/lock"][250] == 1
    _, flat = spectral_peak(np.random.default_rng(seed).standard_normal(1000), 1e-4, 0.6 * f0, 1.6 * f0)
    assert flat < 15


def test_stiffness_tracker_smooths_fuses_and_says_when_it_cannot_measure():
    """Readings of 140 Hz ± 1 % on one route, none for 1.5 s in the middle: the causal and the
    smoothed readings are 140 Hz within 0.3 %, the smoothed one lag_s late and on the same grid,
    both invalid in the silence but for hold_s at its edges, and one cannot_measure names the
    routes' line-to-background ratios."""
    rng = np.random.default_rng(2)
    n = 4000
    readings = _readings(rng, n, gap=slice(1500, 3000))
    st = StiffnessTracker("/tr", StiffnessSettings(lag_s=0.5), k_j=0.1, reading_s=0.1)
    items = run_stage(st, *([Chunk(k, s, 1000.0, v[s:s + 250], "") for s in range(0, n, 250)]
                            for k, v in readings.items()))
    d = collect(items)
    assert st.delay == 500
    for pre in ("/torque", "/torque/causal"):
        f, lock = d[f"{pre}/frequency"], d[f"{pre}/lock"]
        assert len(f) == n and np.array_equal(np.isnan(f), lock == 0)
        ok = lock > 0
        assert np.nanmedian(np.abs(f[ok] / 140.0 - 1)) < 0.003
        assert lock[300:1400].all() and not lock[1900:2500].any() and lock[3300:].all()
        assert np.allclose(d[f"{pre}/stiffness"], (2 * np.pi * f) ** 2 / 0.1, equal_nan=True)
    said = [i for i in items if not isinstance(i, Chunk)]
    assert len(said) == 1 and said[0].kind == "cannot_measure"
    assert "gearbox 1.2" in said[0].detail and "phase nan" in said[0].detail
    assert said[0].t_ns == pytest.approx(1.5e9, abs=0.06e9)


def test_torque_is_stiffness_times_twist_and_valid_says_why_not():
    n = 6
    tw = np.array([0.01, 0.01, np.nan, 0.01, np.nan, 0.01])
    fl = np.array([0, 0, 0, F.SPEED_LOW, F.SPEED_LOW, 0], dtype=np.int32)
    c = np.full(n, 2e5)
    lk = np.array([1, 0, 1, 1, 1, 1], dtype=np.int32)
    out = collect(StiffnessTorque("/tw", "/fl", "/c", "/lk").process(
        *(Chunk(k, 0, 1000.0, v, "") for k, v in (("/tw", tw), ("/fl", fl), ("/c", c), ("/lk", lk)))))
    assert list(out["/torque/valid"]) == [0, F.NOT_LOCKED, F.ACQUIRING, F.SPEED_LOW, F.SPEED_LOW, 0]
    assert np.array_equal(out["/torque/torque"], np.where(out["/torque/valid"] == 0, 2e3, np.nan), equal_nan=True)
    assert F.valid_share(out["/torque/valid"]) == pytest.approx(2 / 6)
