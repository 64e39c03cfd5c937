"""The torque chain scored against the simulator truth on test bench A (one run, held out), and
its behaviour through gaps, bad samples and a twist out of range.

Bench A (recordings/scenarios/torque_bench_a.toml, seed 21) was not used while tuning. Its
limits were fixed, before this version of the chain was run on it, from 40 other realisations
of its scenario (seeds 2000-2039, tuning): each near their 90th percentile and never looser than
issue 14's targets (one run's error of a noise-driven line is itself random; the medians over
realisations are tests/test_torque_realisations.py's). Bench B's single run is no longer scored:
the family of low, lightly damped modes it stood for is (issue 20).
"""

import math

import numpy as np
import pytest

from benchmarks.frequency_limit import bench
from pipeline import Chunk, Pipeline
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.torque import scenario_from_dict, simulate
from stages.torque import flags as F
from stages.torque.chain import build

OUT_RATE = 1000.0
BENCH_A = bench("a")
#: bench A's limits: median |relative error| after 0.5 s (twist and speed after 0.3 s; the
#: frequency also during the stiffness fall), and the least share of valid torque after 0.5 s
LIMITS_A = dict(frequency=0.006, ramp=0.006, stiffness=0.012, torque=0.012, twist=0.0005,
                speed=2e-5, valid=0.98)


def run_chain(items, rig):
    pipe = Pipeline(build(rig.torque))
    out = {}
    for it in items:
        for o in pipe.push(it):
            out.setdefault(o.signal, []).append(o)
    for o in pipe.finish():
        out.setdefault(o.signal, []).append(o)
    return {k: np.concatenate([c.samples for c in v]) for k, v in out.items() if v}, out


def simulated(tmp_path_factory, bench, name):
    path = tmp_path_factory.mktemp(name) / f"{name}.mcap"
    simulate(scenario_from_dict(dict(bench)), path)
    src = McapSource(path, chunk_ms=50)
    rig = parse_rig(src.rig_text)
    items = list(src)
    truth = collect(i for i in items if i.signal.startswith("/truth/"))
    raw = [i for i in items if not i.signal.startswith("/truth/")]
    return rig, raw, truth


@pytest.fixture(scope="module")
def bench_a(tmp_path_factory):
    return simulated(tmp_path_factory, BENCH_A, "bench_a")


@pytest.fixture(scope="module")
def scored(bench_a):
    rig, raw, truth = bench_a
    d, _ = run_chain(raw, rig)
    decim = int(2000 / OUT_RATE)  # truth at 2 kHz
    truth = {k.split("/")[-1]: v[::decim][: len(d["/torque/twist"])] for k, v in truth.items()}
    return d, truth


def rel_err(est, true):
    return np.abs(est / true - 1)


def test_twist_and_speed(scored):
    d, t = scored
    e = rel_err(d["/torque/twist"][300:], t["twist"][300:])
    assert np.isnan(e).mean() < 0.01
    assert np.nanmedian(e) < LIMITS_A["twist"], np.nanmedian(e)
    assert np.nanmedian(rel_err(d["/torque/speed"][300:], t["speed"][300:])) < LIMITS_A["speed"]


def test_frequency_found_from_10_percent_and_tracked_through_stiffness_fall(scored):
    d, t = scored
    assert abs(BENCH_A["f_init_hz"] / BENCH_A["natural_frequency_hz"] - 1) == pytest.approx(0.1, abs=0.005)
    f = d["/torque/frequency"]
    after = slice(500, None)
    assert np.nanmedian(rel_err(f[after], t["frequency"][after])) < LIMITS_A["frequency"]
    ramp = slice(1000, 1600)  # stiffness falls 4 % over these 0.6 s
    assert np.nanmedian(rel_err(f[ramp], t["frequency"][ramp])) < LIMITS_A["ramp"]
    for pre in ("/torque", "/torque/causal"):
        valid = d[f"{pre}/valid"]
        assert np.all(np.isnan(d[f"{pre}/frequency"]) == ((valid & F.NOT_LOCKED) != 0))


def test_stiffness_and_torque(scored):
    d, t = scored
    after = slice(500, None)
    assert np.nanmedian(rel_err(d["/torque/stiffness"][after], t["stiffness"][after])) < LIMITS_A["stiffness"]
    assert np.nanmedian(rel_err(d["/torque/torque"][after], t["torque"][after])) < LIMITS_A["torque"]
    for pre in ("/torque", "/torque/causal"):
        ok = d[f"{pre}/valid"] == 0
        assert np.all(np.isfinite(d[f"{pre}/torque"][ok])) and np.all(np.isnan(d[f"{pre}/torque"][~ok]))
    assert F.valid_share(d["/torque/valid"][500:]) >= LIMITS_A["valid"]


def _joined(raw, topic):
    cs = [c for c in raw if c.signal == topic]
    return Chunk(topic, cs[0].start, cs[0].rate_hz, np.concatenate([c.samples for c in cs]), "V",
                 cs[0].origin_ns)


def test_gap_reacquires_without_phase_slip(bench_a):
    rig, raw, truth = bench_a
    fs = raw[0].rate_hz
    lo, hi = int(0.9 * fs), int(0.95 * fs)  # 50 ms missing on both sensors
    items = []
    for topic in ("/tach1/raw", "/tach2/raw"):
        x = _joined(raw, topic)
        items += [x.slice(0, lo), x.slice(hi, x.stop)]
    items.sort(key=lambda c: c.start)
    d, out = run_chain(items, rig)
    for topic in ("/torque/causal/twist", "/torque/twist", "/torque/frequency", "/torque/valid"):
        starts = [c.start for c in out[topic] if len(c)]
        assert 950 in starts and not any(900 < s < 950 for s in starts), topic  # the same gap
    tw = np.concatenate([c.samples for c in out["/torque/causal/twist"] if c.start >= 950])
    valid = np.concatenate([c.samples for c in out["/torque/causal/valid"] if c.start >= 950])
    assert valid[0] & F.ACQUIRING and np.isnan(tw[0])
    t = truth["/truth/twist"][::2][950:950 + len(tw)]
    e = rel_err(tw[50:], t[50:])  # a revolution after the gap: back, no 2π/n slip
    assert np.isfinite(e).all() and np.median(e) < 0.005


def test_bad_samples_and_dead_sensor_are_flagged(bench_a):
    rig, raw, _ = bench_a
    fs = raw[0].rate_hz
    a, b = _joined(raw, "/tach1/raw"), _joined(raw, "/tach2/raw")
    xa, xb = a.samples.copy(), b.samples.copy()
    xa[int(0.5 * fs):int(0.5 * fs) + 3] = np.nan
    xb[int(0.8 * fs):int(0.9 * fs)] = 0.0  # turbine sensor dead for 100 ms
    d, _ = run_chain([a.derive(xa), b.derive(xb)], rig)
    for pre in ("/torque", "/torque/causal"):
        v, tw = d[f"{pre}/valid"], d[f"{pre}/twist"]
        assert v[501] & F.BAD_SAMPLES and np.isnan(tw[501])
        assert np.all(v[810:900] & F.NO_CARRIER) and np.all(np.isnan(tw[810:900]))
        assert np.all(np.isnan(d[f"{pre}/torque"][810:900]))
        assert np.isfinite(tw[300:480]).all() and np.isfinite(tw[1000:]).mean() > 0.99


def test_twist_out_of_range_is_flagged_not_wrapped(tmp_path_factory):
    bench = dict(BENCH_A, seed=44, duration_s=1.2, torque_nm=[[0.0, 14_000.0], [0.3, 14_000.0], [1.1, 30_000.0]],
                 rig_phase_offset_rad=2.7 - 2.2)  # ψ − ψ0 starts near 2.9 rad and grows past π
    rig, raw, truth = simulated(tmp_path_factory, bench, "range")
    d, _ = run_chain(raw, rig)
    psi, v, tw = d["/torque/phase"], d["/torque/valid"], d["/torque/twist"]
    end = slice(1100, 1190)
    assert np.all(v[end] & F.TWIST_RANGE) and np.all(np.isnan(tw[end]))
    assert np.all(psi[end] - rig.torque.phase_offset_rad > math.pi)  # ψ went on, unwrapped
    assert np.nanmax(np.abs(np.diff(psi[200:]))) < 0.05


def test_no_torque_where_the_reading_is_flagged():
    """M = c·δα (eq. 17) only where valid is 0: a flagged phase bit or a lost lock gives NaN even
    where twist and stiffness are numbers (the chain's own NaNs usually mask them already)."""
    from stages.torque.combine import StiffnessTorque
    n = 400
    twist = np.full(n, 0.02)
    pflags = np.zeros(n, np.int32)
    pflags[50:60] = F.SPEED_LOW
    c = np.full(n, 5.0e5)
    lock = np.ones(n)
    lock[200:260] = 0.0
    mk = lambda name, x: Chunk(name, 0, OUT_RATE, x, "")  # noqa: E731
    torque, valid = StiffnessTorque("tw", "pf", "c", "lock").process(
        mk("tw", twist), mk("pf", pflags), mk("c", c), mk("lock", lock))
    flagged = np.zeros(n, bool)
    flagged[50:60] = flagged[200:260] = True
    assert np.array_equal(valid.samples != 0, flagged)
    assert np.all(valid.samples[200:260] & F.NOT_LOCKED) and np.all(valid.samples[50:60] & F.SPEED_LOW)
    assert np.all(np.isnan(torque.samples[flagged])) and np.allclose(torque.samples[~flagged], 1.0e4)
