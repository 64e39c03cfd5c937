"""The torque chain scored against the simulator truth, on benches not used while tuning."""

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
# tuned on the demo (seed 0, 40 teeth, 120 Hz), seeds 1-2 and the tracker's tuning set; these
# benches (recordings/scenarios/torque_bench_{a,b}.toml) differ in all of it
BENCH_A, BENCH_B = bench("a"), bench("b")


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


MISSED_B = pytest.mark.xfail(strict=True, reason=(
    "target missed on bench B (95 Hz, 1 % damping, start 10 % high): frequency median error "
    "1.04 % after 0.5 s and 1.02 % during the stiffness fall, stiffness 2.09 %, torque 2.04 %; "
    "the line itself sits up to 3 % low for 0.2-0.8 s of this realisation, and an ideal reading given "
    "the noise-free twist and the true frequency misses it too at 0.15-0.3 s of memory "
    "(docs/torque.md, 'How close to the limit'; tests/test_torque_realisations.py)"))


@pytest.fixture(scope="module", params=[BENCH_A, BENCH_B], ids=["A", "B"])
def scored(request, tmp_path_factory):
    rig, raw, truth = simulated(tmp_path_factory, request.param, "bench")
    d, _ = run_chain(raw, rig)
    decim = int(2000 / OUT_RATE)  # truth at 2 kHz
    truth = {k.split("/")[-1]: v[::decim][: len(d["/torque/twist"])] for k, v in truth.items()}
    return request.param, d, truth


def rel_err(est, true):
    return np.abs(est / true - 1)


def test_twist_and_speed(scored):
    _, d, t = scored
    e = rel_err(d["/torque/twist"][300:], t["twist"][300:])
    assert np.isnan(e).mean() < 0.01
    assert np.nanmedian(e) < 0.005, np.nanmedian(e)
    assert np.nanmedian(rel_err(d["/torque/speed"][300:], t["speed"][300:])) < 1e-3


def test_frequency_found_from_10_percent_and_tracked_through_stiffness_fall(scored, request):
    bench, d, t = scored
    if bench is BENCH_B:
        request.applymarker(MISSED_B)
    assert abs(bench["f_init_hz"] / bench["natural_frequency_hz"] - 1) == pytest.approx(0.1, abs=0.005)
    f = d["/torque/frequency"]
    after = slice(500, None)
    assert np.isfinite(f[after]).mean() > 0.6  # locked most of the time once found
    assert np.nanmedian(rel_err(f[after], t["frequency"][after])) < 0.01
    ramp = slice(1000, 1600)  # stiffness falls 4 % over these 0.6 s
    assert np.nanmedian(rel_err(f[ramp], t["frequency"][ramp])) < 0.01
    valid = d["/torque/valid"]
    assert np.all(np.isnan(f) == ((valid & F.NOT_LOCKED) != 0))


def test_stiffness_and_torque(scored, request):
    bench, d, t = scored
    if bench is BENCH_B:
        request.applymarker(MISSED_B)
    after = slice(500, None)
    assert np.nanmedian(rel_err(d["/torque/stiffness"][after], t["stiffness"][after])) < 0.02
    assert np.nanmedian(rel_err(d["/torque/torque"][after], t["torque"][after])) < 0.02
    ok = d["/torque/valid"] == 0
    assert np.all(np.isfinite(d["/torque/torque"][ok]))
    assert np.all(np.isnan(d["/torque/torque"][~ok]))


@pytest.fixture(scope="module")
def bench_a(tmp_path_factory):
    return simulated(tmp_path_factory, BENCH_A, "gap")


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
    starts = [c.start for c in out["/torque/twist"] if len(c)]
    assert 950 in starts  # the outputs have the same gap
    tw = np.concatenate([c.samples for c in out["/torque/twist"] if c.start >= 950])
    valid = np.concatenate([c.samples for c in out["/torque/valid"] if c.start >= 950])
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
    v, tw = d["/torque/valid"], d["/torque/twist"]
    assert v[501] & F.BAD_SAMPLES and np.isnan(tw[501])
    assert np.all(v[810:900] & F.NO_CARRIER) and np.all(np.isnan(tw[810:900]))
    assert np.all(np.isnan(d["/torque/torque"][810:900]))
    assert np.isfinite(tw[300:499]).all() and np.isfinite(tw[1000:]).mean() > 0.99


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
