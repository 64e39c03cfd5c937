"""The benchmark's plain numpy/scipy references compute what their stages compute.

Each reference is run on the inputs its stage sees in a replay of the demo recording and its
result compared with the stage's output from the same replay.
"""

from __future__ import annotations

import copy
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from benchmarks import plain as P
from benchmarks.chain_stages import batches, stage_inputs

ROOT = Path(__file__).resolve().parents[1]


def _demo(name):
    rec = ROOT / "recordings" / name
    if not rec.exists():
        pytest.skip(f"{rec} missing")
    stages, seen = stage_inputs(rec)
    return {type(s).__name__ + (f":{s.inputs[0]}" if type(s).__name__ == "FrequencyTracker" else ""): s
            for s in stages}, seen


@pytest.fixture(scope="module")
def torque():
    return _demo("torque_demo.mcap")


@pytest.fixture(scope="module")
def clearance():
    return _demo("clearance_demo.mcap")


def _cat(seen, signal):
    return np.concatenate([c.samples for c in seen[signal]])


def _events(seen, signal):
    evs = seen[signal]
    return {k: np.concatenate([e.fields[k] for e in evs]) for k in evs[0].fields}


def test_phase_difference_twist_and_speed(torque):
    stages, seen = torque
    x1, x2, start, kw = P.torque._phase_args(stages["PhaseDifference"], seen)
    psi, speed, twist, teeth, rate = P.torque.phase_difference(x1, x2, start, **kw)
    ref_twist, ref_speed = _cat(seen, "/torque/causal/twist"), _cat(seen, "/torque/speed")
    assert len(twist) == len(ref_twist)
    both = np.isfinite(twist) & np.isfinite(ref_twist)
    assert both.sum() > 0.95 * np.isfinite(ref_twist).sum() > 0.9 * len(ref_twist)
    rel = np.abs(twist[both] / ref_twist[both] - 1)
    assert np.median(rel) < 1e-6 and np.percentile(rel, 99) < 0.01
    assert np.nanmax(np.abs(speed / ref_speed - 1)) < 0.01
    assert np.nanmax(np.abs(psi - _cat(seen, "/torque/phase"))) < 0.05
    ref_teeth, ref_rate = _cat(seen, "/torque/phase/teeth"), _cat(seen, "/torque/phase/vibration")
    n = len(ref_teeth)
    assert np.array_equal(np.isnan(teeth[:n]), np.isnan(ref_teeth)) and np.isfinite(ref_teeth).mean() > 0.9
    assert np.nanmax(np.abs(teeth[:n] / ref_teeth - 1)) < 1e-6
    assert np.array_equal(np.isnan(rate[:n]), np.isnan(ref_rate))
    assert np.nanmax(np.abs(rate[:n] - ref_rate)) < 1e-6 * np.nanmax(np.abs(ref_rate))
    # the same revolution means from a later start on the global grid (after a revolution to
    # acquire; the learnt pattern has a history of its own)
    cut = 50 * kw["period"]
    later, _, _, _, _ = P.torque.phase_difference(x1[cut:], x2[cut:], start + cut, **kw)
    assert np.allclose(later[100:], psi[150:], rtol=1e-9, atol=0) and np.isfinite(later[100:]).all()


@pytest.mark.parametrize("sensor", ["gearbox", "turbine", "phase"])
def test_frequency_tracker_follows_the_same_line(torque, sensor):
    stages, seen = torque
    stage = stages[f"FrequencyTracker:/torque/{sensor}/vibration"]
    env, nu, freq, lock, spread, lbr = P.tracker.frequency_tracker(*P.tracker.tracker_args(stage, seen))
    pre = f"/torque/tracker/{sensor}"
    ref = {k: _cat(seen, f"{pre}/{k}") for k in ("nu", "frequency", "lock", "spread", "lbr", "env_mid")}
    assert len(nu) == len(ref["nu"])
    assert np.max(np.abs(nu / ref["nu"] - 1)) < 1e-9
    for x, k in ((freq, "frequency"), (spread, "spread"), (lbr, "lbr")):
        assert np.array_equal(np.isnan(x), np.isnan(ref[k])) and np.isfinite(ref[k]).mean() > 0.9, k
        assert np.nanmax(np.abs(x / ref[k] - 1)) < 1e-9, k
    assert np.array_equal(lock, ref["lock"]) and ref["lock"].mean() > 0.9
    assert np.allclose(env[1], ref["env_mid"], rtol=1e-5, atol=1e-9)


def test_stiffness_tracker_twist_and_torque(torque):
    stages, seen = torque
    readings, start, cfg = P.stiffness._kf_args(stages["StiffnessTracker"], seen)
    causal, smooth = P.stiffness.stiffness_tracker(readings, start, cfg)
    for x, topic in ((causal, "/torque/causal/frequency"), (smooth, "/torque/frequency")):
        ref = _cat(seen, topic)
        n = len(ref)
        assert np.array_equal(np.isnan(x[:n]), np.isnan(ref)) and np.isfinite(ref[500:]).all(), topic
        assert np.nanmax(np.abs(x[:n] / ref - 1)) < 1e-9, topic
    smoother = stages["TwistSmoother"]
    from stages.torque.twist import MIN_WEIGHT
    st = P.common._set_up(smoother, seen)
    teeth, rate, vg, vt = (P.common._joined(smoother, seen, k) for k in range(4))
    fuse = SimpleNamespace(**{k: st.fuse[0][k] for k in st.fuse.dtype.names})
    assert fuse.fused and fuse.lag > 0   # the demo's EMF is fused
    smoother_start = batches(smoother, seen)[0][0].start
    y = P.stiffness.twist_smoother(P.torque.fused_twist(teeth, rate, vt, vg, smoother_start, fuse), st.taps,
                                   int(st.cfg[0].ratio), MIN_WEIGHT)
    ref = _cat(seen, "/torque/twist")
    assert np.array_equal(np.isnan(y[:len(ref)]), np.isnan(ref)) and np.isfinite(ref).mean() > 0.9
    assert np.nanmax(np.abs(y[:len(ref)] / ref - 1)) < 1e-9
    comb = next(s for s in stages.values() if type(s).__name__ == "StiffnessTorque")
    tq, valid = P.stiffness.torque_valid(*(P.common._joined(comb, seen, k) for k in range(4)))
    assert np.array_equal(valid, _cat(seen, comb.outputs[1])[:len(valid)])
    assert np.array_equal(tq, _cat(seen, comb.outputs[0])[:len(tq)], equal_nan=True)


def test_passage_detector_finds_the_same_passages(clearance):
    stages, seen = clearance
    x, opr, start, kw = P.clearance._detector_args(stages["PassageDetector"], seen)
    pos, code, gap_before, _, opr_ref, _, opr_count, baseline, _ = P.clearance.passage_detector(x, opr, start, **kw)
    ref = _events(seen, "/clearance/ecs1/blade_extremes")
    ref_pos = ref["index"] + ref["frac"]
    assert abs(len(pos) - len(ref_pos)) <= 0.01 * len(ref_pos)
    j = np.clip(np.searchsorted(pos, ref_pos), 1, len(pos) - 1)
    near = np.where(np.abs(pos[j] - ref_pos) < np.abs(pos[j - 1] - ref_pos), j, j - 1)
    assert np.percentile(np.abs(pos[near] - ref_pos), 99) < 0.1  # samples
    depth = np.median(ref["gap_mean"] - ref["code_blade"])
    assert np.percentile(np.abs(code[near] - ref["code_blade"]), 99) < 0.002 * depth
    assert np.nanpercentile(np.abs(gap_before[near] - ref["gap_before"]), 99) < 0.002 * depth
    both = np.isfinite(opr_ref[near]) & np.isfinite(ref["opr_ref"])
    assert both.mean() > 0.99
    assert np.allclose(opr_ref[near][both], ref["opr_ref"][both], atol=0.01)
    assert np.array_equal(opr_count[near][both], ref["opr_count"][both])
    ref_base = _cat(seen, "/clearance/ecs1/baseline")
    assert np.nanmedian(np.abs(baseline[:len(ref_base)] - ref_base)) < 0.02 * depth
    # the same passages from a later start (global sample indices)
    cut = 100_000
    later = P.clearance.passage_detector(x[cut:], opr[cut:], start + cut, **kw)
    assert np.allclose(later[0][later[0] > cut + 1000], pos[pos > cut + 1000], rtol=0, atol=1e-6)
    on_grid = baseline[cut // kw["decim"]:]  # the window (from the period) may differ by a sample
    assert len(later[7]) == len(on_grid) and np.median(np.abs(later[7] - on_grid)) < 0.002 * depth


@pytest.mark.parametrize("use_opr", [True, False])
def test_blade_numbering_gives_the_same_numbers(clearance, use_opr):
    stages, seen = clearance
    stage = copy.deepcopy(stages["BladeNumbering"])
    stage.settings["use_opr"] = use_opr
    ev = seen[stage.inputs[0]]
    ref = [o for e in ev for o in stage.process(e)] + stage.finish()
    ref_blade = np.concatenate([r.fields["blade"] for r in ref])
    ref_index = np.concatenate([r.fields["index"] for r in ref])
    f = _events(seen, stage.inputs[0])
    p = stage.settings[0]
    blade, rev, dc, keep = P.clearance.blade_numbering(f, int(p.blades), use_opr, float(p.blade0), int(p.rotation))
    assert np.array_equal(f["index"][keep], ref_index)
    assert np.all(ref_blade >= 0)   # the first ones too, once the phase or the period is known
    # without the pulse the count starts at another blade: the same numbers up to a rotation
    shift = (blade - ref_blade) % int(p.blades)
    assert np.all(shift == (0 if use_opr else shift[0]))
    assert np.allclose(dc, np.concatenate([r.fields["delta_code"] for r in ref]))


def test_clearance_estimator_gives_the_same_clearance(clearance):
    stages, seen = clearance
    f, args = P.clearance._estimator_args(stages["ClearanceEstimator"], seen)
    y, temperature = P.clearance.clearance_estimator(f, *args)
    ref_y = _events(seen, "/clearance/ecs1/uncorrected")["clearance_mm"]
    assert np.array_equal(np.isnan(y), np.isnan(ref_y)) and np.isfinite(ref_y).mean() > 0.99
    assert np.nanmax(np.abs(y - ref_y)) < 1e-6
    ref_t = _cat(seen, "/clearance/ecs1/temperature")
    assert np.allclose(temperature[:len(ref_t)], ref_t, equal_nan=True, rtol=1e-6, atol=1e-9)


def test_neighbour_compensation_gives_the_same_clearance(clearance):
    stages, seen = clearance
    f, args = P.clearance._compensation_args(stages["NeighbourCompensation"], seen)
    y, blade_y = P.clearance.neighbour_compensation(f, *args)
    ref = _events(seen, "/clearance/ecs1/passages")   # the replay's last revolution is still held
    n = len(ref["index"])
    assert n > 0.99 * len(f["index"]) and np.array_equal(f["index"][:n], ref["index"])
    # the stage interpolates the inverse kernel (cut at 1e-5) between clearances, the reference
    # inverts the interpolated kernel: 0.01 µm apart
    assert np.isfinite(ref["clearance_mm"]).all() and np.max(np.abs(y[:n] - ref["clearance_mm"])) < 5e-5  # mm
    stage = copy.deepcopy(stages["NeighbourCompensation"])   # its per-block topics: at the end
    out = [o for e in seen[stage.inputs[0]] for o in stage.process(e)] + stage.finish()
    ref_mean = np.concatenate([o.fields["clearance_mm"] for o in out if o.signal.endswith("/blade_mean")])
    assert len(ref_mean) and np.allclose(blade_y[:len(ref_mean)], ref_mean, rtol=0, atol=5e-5, equal_nan=True)


def test_every_reference_times_its_stage(torque, clearance):
    for stages, seen in (torque, clearance):
        for st in stages.values():
            ref = P.REFERENCES.get(type(st).__name__)
            if ref is not None:
                n, t = ref(st, seen)
                assert n > 0 and t >= 0.0
