"""The clearance chain's structure: detection, numbering, the temperature indicator, per-blade
means, chunk invariance and the single-purpose cases, with each recording's attached rig (the
simulator's model curves and response). The chain's accuracy as a user meets it (calibrated over
a fragment) is scored by tests/test_clearance_heldout.py; the commands by
tests/test_clearance_commands.py.

The rotors 301-305 (recordings/scenarios/clearance_test_rotors.toml: 3.6-20 kHz blade passing,
0.5-2 MHz, the sensor temperature moving a from 0 to 0.05) are tuning rotors now (their results
were published before issue 15); the single-purpose cases use seeds 311-351.
"""

import numpy as np
import pytest

from benchmarks.clearance_rotors import run
from pipeline import Chunk, EventChunk
from pipeline.rig import RigError, dump_rig, parse_rig
from pipeline.sim.clearance import ClearanceScenario, draw_rotor, held_out_rotors, rig_dict, simulate
from pipeline.sim.clearance_score import score_passages
from pipeline.settings import settings_record
from pipeline.testing import assert_chunk_invariant
from stages.clearance import flags as F
from stages.clearance.chain import build
from stages.clearance.circuit import invert_code
from stages.clearance.compensate import NeighbourCompensation
from stages.clearance.detect import PassageDetector
from stages.clearance.estimate import ClearanceEstimator
from stages.clearance.numbering import BladeNumbering, new_state
from stages.clearance.numbering_kernel import NUMBER_SETTINGS, learn_kernel, number_kernel

ROTORS = {seed: kw for seed, kw in held_out_rotors().items() if seed <= 305}  # blade passing 3.6-20 kHz, 0.5-2 MHz
EDGE_PITCHES = 0.02   # a pulse closer than this to a blade: blade 0 may be the blade either side of it


def run_chain(sim, chunk=65536):
    """The chain over a simulated recording in memory, with its attached rig; returns the probe
    and every output by signal."""
    out, _ = run(sim, sim.rig_text, chunk)
    return parse_rig(sim.rig_text).probes[0], out


def columns(items):
    return {k: np.concatenate([i.fields[k] for i in items]) for k in items[0].fields}


def pulse_phase(s: ClearanceScenario) -> float:
    """Pitches from the pulse to the first blade after it, as the simulator drew them."""
    rotor = draw_rotor(s)
    b = rotor.first_after_pulse()
    return float((-rotor.theta[b] - rotor.pulse) % (2 * np.pi) * s.blades / (2 * np.pi))


@pytest.fixture(scope="module", params=sorted(ROTORS))
def scored(request):
    s = ClearanceScenario(seed=request.param, duration_s=0.25, a_start=0.0, a_end=0.05, **ROTORS[request.param])
    sim = simulate(s)
    probe, out = run_chain(sim)
    res = columns(out[f"/clearance/{probe.name}/passages"])
    return s, sim, out, res, score_passages(res, sim.truth, s.blades)


def test_every_passage_detected_once_and_numbered_without_slips(scored):
    s, sim, out, res, ours = scored
    assert ours.extra == 0 and ours.slips == 0
    assert ours.matched >= ours.truth - 1  # the passage that arms the detector
    assert ours.unnumbered == 0 and ours.valid == ours.matched   # from the first, every one
    if s.opr and min(pulse_phase(s), 1 - pulse_phase(s)) > EDGE_PITCHES:
        assert ours.blade_offset == 0  # blade 0: the first after the pulse, as the truth's


def test_temperature_indicator_follows_a(scored):
    s, sim, out, *_ = scored
    temp = out["/clearance/ecs1/temperature"]
    a = np.concatenate([c.samples for c in temp])
    g = (temp[0].start + np.arange(len(a))) * (s.rate_hz / temp[0].rate_hz) / s.rate_hz  # window end, s
    truth = np.interp(g - 0.0005, np.arange(len(sim.temperature)) / 1000.0, sim.temperature)
    ok = np.isfinite(a)
    assert ok.mean() > 0.99
    assert np.max(np.abs(a[ok] - truth[ok])) < 5e-5   # measured 0.9-3.2e-5


def test_per_blade_means_and_corrections_per_block_of_revolutions(scored):
    s, sim, out, res, ours = scored
    bm = columns(out["/clearance/ecs1/blade_mean"])
    if len(bm["blade"]) == 0:
        pytest.skip("recording shorter than a block of revolutions")
    assert set(np.unique(bm["blade"])) == set(range(s.blades))
    assert np.all(bm["revolution"] % 10 == 0)
    cor = columns(out["/clearance/ecs1/correction"])
    assert np.array_equal(cor["blade"], bm["blade"]) and np.array_equal(cor["index"], bm["index"])
    assert np.nanmax(np.abs(cor["clearance_mm"])) < 0.05   # mm: the neighbours' share is a few per cent


def test_chain_and_each_stage_are_chunk_invariant():
    s = ClearanceScenario(seed=311, duration_s=0.03, blades=30, pitch_mm=24.0, rpm_start=15000, rpm_end=15000)
    sim = simulate(s)
    probe = parse_rig(sim.rig_text).probes[0]
    inputs = {probe.topic: Chunk(probe.topic, 0, s.rate_hz, sim.code, "code"),
              probe.opr_topic: Chunk(probe.opr_topic, 0, s.rate_hz, sim.opr, "V")}
    assert_chunk_invariant(lambda: build(probe), inputs)
    assert_chunk_invariant(lambda: [PassageDetector(probe)], inputs)
    # the event stages alone: their input cut into random pieces, empty ones included
    _, out = run_chain(sim, chunk=len(sim.code))
    for stage_cls, topic in ((BladeNumbering, "blade_extremes"), (ClearanceEstimator, "delta_code"),
                             (NeighbourCompensation, "uncorrected")):
        whole = columns(out[f"/clearance/ecs1/{topic}"])
        ev = out[f"/clearance/ecs1/{topic}"][0]
        ref = _run_events(stage_cls(probe), whole, ev, [len(whole["index"])])
        rng = np.random.default_rng(1)
        for _ in range(3):
            cuts = sorted(rng.integers(0, len(whole["index"]) + 1, 15).tolist()) + [len(whole["index"])]
            got = _run_events(stage_cls(probe), whole, ev, cuts)
            for sig in ref:
                for col in ref[sig]:
                    assert np.array_equal(ref[sig][col], got[sig][col], equal_nan=True), (sig, col)


def _run_events(stage, cols, like: EventChunk, cuts):
    out: dict[str, list] = {}
    lo = 0
    for hi in cuts:
        part = {k: v[lo:hi] for k, v in cols.items()}
        stop = int(cols["index"][hi]) if hi < len(cols["index"]) else like.stop
        for item in stage.process(EventChunk(like.signal, part, like.rate_hz, stop, like.kind, like.origin_ns)):
            out.setdefault(item.signal, []).append(item)
        lo = hi
    res = {}
    for sig, items in out.items():
        if isinstance(items[0], EventChunk):
            res[sig] = columns(items)
        else:
            res[sig] = {"samples": np.concatenate([i.samples for i in items]), "start": np.array([items[0].start])}
    return res


def _numbering(blades, use_opr, blade0=np.nan, rotation=0):
    return (settings_record(NUMBER_SETTINGS, blades=blades, use_opr=use_opr, blade0=blade0, rotation=rotation).base,
            new_state())


def test_numbering_survives_missed_and_doubled_detections():
    period, n_blades = 80.0, 12
    pos = 1000.0 + period * np.arange(60)
    keep = np.ones(60, bool)
    keep[[17, 40, 41]] = False                      # three missed passages
    extra = [pos[25] + 3.0, pos[31] + 0.5 * period]   # a doubled one and a spurious one mid-gap
    p = np.sort(np.r_[pos[keep], extra])
    nan = np.full(len(p), np.nan)
    prm, st = _numbering(n_blades, False)
    blade, rev, ok, doubled, spurious = number_kernel(p, nan, nan, nan, nan, prm, st)
    truth = np.round((p - 1000.0) / period).astype(int)
    assert ok.sum() == len(p) - 2 and not ok[np.searchsorted(p, extra)].any()
    assert doubled.sum() == 1 and spurious.sum() == 1   # counted at the passage after each
    assert np.array_equal(blade[ok], truth[ok] % n_blades)  # the warm-up passages too
    assert np.array_equal(rev[ok], truth[ok] // n_blades)
    # a blade missing from every revolution, and the stream starting across the gap it leaves
    q = 1000.0 + period * np.flatnonzero(np.arange(70) % n_blades != 3)[2:]
    nan = np.full(len(q), np.nan)
    prm, st = _numbering(n_blades, False)
    blade, rev, ok, *_ = number_kernel(q, nan, nan, nan, nan, prm, st)
    steps = np.round(np.diff(q) / period).astype(int)
    assert ok.all() and blade[0] == 0 and rev[0] == 0   # numbered from the first blade seen
    assert np.array_equal(np.diff(blade + n_blades * rev), steps)


@pytest.mark.parametrize("psi", [0.0, 0.02, 0.37, 0.5, 0.98])
def test_pulse_phase_is_learnt_blade_0_first_after_the_pulse(psi):
    """Pulse edges ψ pitches before a blade (any phase, one right at a blade too), passage times
    jittered: blade 0 is the first blade after the pulse, numbered alike every revolution, the
    passages before the first pulse too (revolution −1); the rig's opr_blade0_pitches picks
    blade 0 and blade_rotation rotates the numbers."""
    period, n_blades, n = 50.0, 10, 200
    k = np.arange(n)
    pos = 1000.0 + period * k + np.random.default_rng(1).normal(0.0, 0.01 * period, n)
    edges = 1000.0 + period * (n_blades * np.arange(25) + 3 - psi)    # the first pulse before passage 3
    m = np.searchsorted(edges, pos, side="right") - 1
    seen = m >= 0
    ref = np.where(seen, edges[np.maximum(m, 0)], np.nan)
    count = np.where(seen, m + 1.0, np.nan)
    t1 = np.where(m >= 1, n_blades * period, np.nan)
    t0 = np.where(m >= 2, n_blades * period, np.nan)
    # ψ = 0: the blade right at the pulse is the first after it or the last before it, as the
    # data's mean phase has it; every other phase has one answer
    offsets = (0, -1) if psi == 0.0 else (0,)
    for blade0, rotation in ((np.nan, 0), (np.nan, 3), (psi, 0)):
        prm, st = _numbering(n_blades, True, blade0, rotation)
        assert learn_kernel(pos, ref, t1, t0, prm, st) > 0
        blade, rev, ok, *_ = number_kernel(pos, ref, t1, t0, count, prm, st)
        assert ok.all()
        shift = (blade[3] + rotation + 1) % n_blades - 1   # the blade just after the pulse: 0 or -1
        assert shift in offsets, (psi, blade0, rotation, blade[:12])
        kk = k - 3 + shift
        assert np.array_equal(blade, (kk - rotation) % n_blades)
        assert np.array_equal(rev, kk // n_blades) and rev[0] == -1


def test_circuit_inversion_is_the_same_on_scalars_and_arrays():
    c = np.array([-100.0, 0.0, 8000.0, 30000.0])
    assert np.array_equal([invert_code(v, 0.0186, 4.5e5) for v in c], invert_code(c, 0.0186, 4.5e5))


def test_outside_the_calibration_clearance_is_nan_flagged_and_reported():
    s = ClearanceScenario(seed=312, duration_s=0.05, blades=40, pitch_mm=24.0, clearance_start_mm=3.4,
                          clearance_end_mm=3.4, opr=False)
    sim = simulate(s)
    out, pipe = run(sim, sim.rig_text)
    res = columns(out["/clearance/ecs1/passages"])
    assert len(res["index"]) > 50
    assert np.all(np.isnan(res["clearance_mm"]))
    assert np.all(res["flags"] & F.OUT_OF_RANGE)
    (d,) = pipe.diagnostics   # the recording's one second: all of its passages without a value
    assert d.kind == "dropped" and d.topic == "/clearance/ecs1/passages" and d.samples == len(res["index"])
    assert d.detail == f"{len(res['index'])} of {len(res['index'])} passages in this second: " \
                       f"{len(res['index'])} without a value (outside the calibration)"


def test_untrusted_samples_are_left_out_of_the_fits_and_flagged():
    """300 untrusted (NaN) samples in 0.1 s: the fits leave them out, every passage keeps a
    finite clearance, those whose fit windows held one are flagged UNTRUSTED."""
    s = ClearanceScenario(seed=341, duration_s=0.1, blades=40, pitch_mm=24.0)
    sim = simulate(s)
    code = sim.code.astype(np.float64)  # what replay delivers after the source's sample checks
    code[np.random.default_rng(0).integers(0, len(code), 300)] = np.nan
    sim.code = code
    probe, out = run_chain(sim)
    res = columns(out["/clearance/ecs1/passages"])
    sc = score_passages(res, sim.truth, s.blades)
    assert sc.matched >= sc.truth - 1 and sc.slips == 0 and sc.extra == 0   # the first arms the detector
    assert sc.valid == sc.matched
    untrusted = (res["flags"] & F.UNTRUSTED) != 0
    assert 60 < untrusted.sum() < 200   # measured: 124 of 800
    assert sc.rms_um <= 1.2 and abs(sc.mean_um) <= 0.3, (sc.rms_um, sc.mean_um)  # measured 0.80 / +0.01
    inputs = {probe.topic: Chunk(probe.topic, 0, s.rate_hz, code[:30000], "code"),
              probe.opr_topic: Chunk(probe.opr_topic, 0, s.rate_hz, sim.opr[:30000], "V")}
    assert_chunk_invariant(lambda: build(probe), inputs)


@pytest.mark.parametrize("opr", [True, False])
def test_a_blade_without_tip_is_skipped_without_slips(opr):
    s = ClearanceScenario(seed=351, duration_s=0.1, blades=30, pitch_mm=24.0, rpm_start=14000, rpm_end=14000,
                          opr=opr, broken_blades=[7])
    sim = simulate(s)
    probe, out = run_chain(sim)
    res = columns(out["/clearance/ecs1/passages"])
    sc = score_passages(res, sim.truth, s.blades)
    assert sc.extra == 0 and sc.slips == 0 and sc.matched >= sc.truth - 1
    assert 7 not in sim.truth["blade"]
    if opr:
        assert 7 not in res["blade"]
    # its neighbours' gap codes lack its tail, which the calibration and the response assume
    assert sc.rms_um <= 8.5   # measured 5.7


def test_a_calibration_not_invertible_through_the_circuit_is_rejected_with_the_rig():
    raw = rig_dict(ClearanceScenario(opr=False))
    # ΔC falls monotonically (300, 200, 100 codes) but Δq = q_II - q_I does not (eq. 5/7, K small)
    probe = raw["clearance"]["probe"][0]
    probe.update(circuit_gain_codes=1000.0, ld_over_l0=0.0, calibration={
        "clearance_mm": [0.3, 0.4, 0.5], "code_blade": [0.0, 500.0, 0.0], "code_gap": [300.0, 700.0, 100.0]})
    with pytest.raises(RigError, match=r"clearance\.probe\[0\]\.calibration\.code_gap: q_II - q_I"):
        parse_rig(dump_rig(raw), "bench.toml")
