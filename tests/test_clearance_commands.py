"""The clearance chain through the commands a user runs: simulate, replay (results file with the
flags, intermediates, diagnostics on stderr and in /diagnostics), calibrate over a whole rotor and
over a fragment, and the seed's workflow on the demo (calibrate, then measure)."""

from pathlib import Path

import numpy as np
import pytest

from benchmarks.clearance_rotors import run
from pipeline.cli import main
from pipeline.results import load
from pipeline.rig import dump_rig, parse_rig
from pipeline.sim.clearance import ClearanceScenario, calibration_curves, model_response, simulate, write
from pipeline.sim.clearance_score import score_passages
from stages.clearance import flags as F
from stages.clearance.accounting import summary_lines
from stages.clearance.circuit import invert_code
from stages.clearance.settings import DetectSettings, Response

ROOT = Path(__file__).resolve().parents[1] / "recordings"


def passages(path, topic="/clearance/ecs1/passages", rate_hz=1e6):
    """A BladePassages topic of a results file, its times as sample indices."""
    _, tables = load(path)
    t = dict(tables[topic])
    t["index"] = np.round(t.pop("t_ns") * rate_hz / 1e9).astype(np.int64)
    return t


@pytest.mark.parametrize("opr", [True, False])
def test_gaps_in_the_recording_cause_no_numbering_slip(tmp_path, opr):
    s = ClearanceScenario(seed=313, duration_s=0.2, blades=44, pitch_mm=22.0, rpm_start=11000, rpm_end=11500,
                          opr=opr, gaps_s=[[0.05, 0.0031], [0.12, 0.0007]])
    sim = simulate(s)
    path = tmp_path / "gaps.mcap"
    write(sim, path)
    assert main(["replay", str(path), "--out", str(tmp_path / "res.mcap"), "--quiet", "--chunk-ms", "7"]) == 0
    sc = score_passages(passages(tmp_path / "res.mcap"), sim.truth, s.blades)
    assert sc.slips == 0 and sc.extra == 0
    lost = np.sum(~sim.keep[sim.truth["index"]])
    assert sc.matched >= sc.truth - lost - 1   # the first, which arms the detector
    assert sc.valid == sc.matched and sc.rms_um <= 1.3   # measured 0.78-0.86


def test_simulate_then_replay_end_to_end(tmp_path, capsys):
    rec, res = tmp_path / "rec.mcap", tmp_path / "res.mcap"
    assert main(["simulate", "clearance", "--out", str(rec), "--seed", "321", "--duration", "0.2",
                 "--blades", "56", "--pitch", "19", "--rpm", "12500", "--clearance", "1.1",
                 "--clearance-end", "0.9"]) == 0
    capsys.readouterr()                    # what simulate printed
    assert main(["replay", str(rec), "--out", str(res), "--quiet"]) == 0
    assert capsys.readouterr().err == ""   # nothing dropped, nothing to report
    signals, tables = load(rec)
    truth = dict(tables["/truth/ecs1/passages"])
    truth["index"] = np.round(truth.pop("t_ns") * 1e6 / 1e9).astype(np.int64)
    got = passages(res)
    sc = score_passages(got, truth, 56)
    assert sc.matched >= sc.truth - 1 and sc.extra == 0 and sc.slips == 0 and sc.unnumbered == 0
    assert sc.rms_um <= 0.95 and abs(sc.mean_um) <= 0.3 and sc.blade_std_um <= 0.15   # measured 0.63 / -0.02 / 0.10
    # the flags travel in the file (field 8); NaN only where no value can be formed
    assert got["flags"].dtype == np.uint32 and np.all(np.isfinite(got["clearance_mm"]))
    unc = passages(res, "/clearance/ecs1/uncorrected")
    assert np.array_equal(unc["index"], got["index"]) and not np.array_equal(unc["clearance_mm"], got["clearance_mm"])
    sig, out = load(res)
    for topic in ("baseline", "threshold", "temperature"):
        assert f"/clearance/ecs1/{topic}" in sig
    for topic in ("blade_extremes", "gap_extremes", "delta_code", "uncorrected", "correction", "response",
                  "blade_mean"):
        assert f"/clearance/ecs1/{topic}" in out
    kappa = out["/clearance/ecs1/response"]
    assert np.all(kappa["blade"][kappa["blade"] == 0] == 0) and np.all(kappa["delta_code"][kappa["blade"] == 0] > 1)


def test_dropped_passages_are_reported_on_stderr_and_in_diagnostics(tmp_path, capsys):
    """A rig without calibration: no passage has a value; each second says so once."""
    s = ClearanceScenario(seed=322, duration_s=0.3, blades=40, pitch_mm=24.0)
    sim = simulate(s)
    rec, res, rig = tmp_path / "rec.mcap", tmp_path / "res.mcap", tmp_path / "rig.toml"
    write(sim, rec)
    raw = parse_rig(sim.rig_text).raw
    del raw["clearance"]["probe"][0]["calibration"]
    rig.write_text(dump_rig(raw))
    assert main(["replay", str(rec), "--rig", str(rig), "--out", str(res), "--quiet"]) == 0
    (line,) = capsys.readouterr().err.splitlines()
    n = len(passages(res)["index"])
    assert line == (f"rotorscope: dropped: /clearance/ecs1/passages at 0.000000 s: {n} of {n} passages in this "
                    f"second: {n} without a value (no calibration)")
    got = passages(res)
    assert np.all(np.isnan(got["clearance_mm"])) and np.all(got["flags"] & F.NO_CALIBRATION)


def test_a_rig_whose_pulse_phase_contradicts_the_data_is_reported(tmp_path, capsys):
    s = ClearanceScenario(seed=323, duration_s=0.1, blades=40, pitch_mm=24.0, opr_phase_pitches=0.3)
    sim = simulate(s)
    out, pipe = run(sim, sim.rig_text)
    assert not pipe.diagnostics
    raw = parse_rig(sim.rig_text).raw
    for blade0, rotation in ((0.3, 0), (0.3, 5)):   # blade 0 passes 0.3 pitch after the pulse
        raw["clearance"]["probe"][0].update(opr_blade0_pitches=blade0, blade_rotation=rotation)
        again, pipe = run(sim, dump_rig(raw))
        assert not pipe.diagnostics
        a = again["/clearance/ecs1/passages"]
        b = np.concatenate([c.fields["blade"] for c in a])
        assert np.array_equal(b, (np.concatenate([c.fields["blade"] for c in out["/clearance/ecs1/passages"]])
                                  - rotation) % 40)
    raw["clearance"]["probe"][0].update(opr_blade0_pitches=0.9, blade_rotation=0)
    again, pipe = run(sim, dump_rig(raw))
    (d,) = pipe.diagnostics
    assert d.kind == "rig_mismatch" and "opr_blade0_pitches = 0.9, but the blades pass 0.29" in d.detail
    # the rig's blade 0 wins: the blade nearest 0.9 pitch after the pulse, the second after it
    b = np.concatenate([c.fields["blade"] for c in again["/clearance/ecs1/passages"]])
    assert np.array_equal(b, (np.concatenate([c.fields["blade"] for c in out["/clearance/ecs1/passages"]]) - 1) % 40)


def test_summary_lines_count_detected_numbered_valued():
    s = ClearanceScenario(seed=324, duration_s=0.05, blades=40, pitch_mm=24.0)
    sim = simulate(s)
    out, pipe = run(sim, sim.rig_text)
    n = sum(len(c) for c in out["/clearance/ecs1/passages"])
    assert summary_lines(pipe.stages) == [f"probe ecs1: {n} passages detected, {n} kept, {n} numbered, "
                                          f"{n} with a clearance"]


def _dq(table, d, k):
    return invert_code(np.asarray(table["code_gap"]), d, k) - invert_code(np.asarray(table["code_blade"]), d, k)


def _curve_error_um(cal, model, d, k):
    """The measured curve's Δq against the model's, in µm of clearance."""
    y = np.asarray(model["clearance_mm"])
    m = _dq(model, d, k)
    slope = np.gradient(m, y)
    return 1000 * (_dq(cal, d, k) - np.interp(cal["clearance_mm"], y, m)) / np.interp(cal["clearance_mm"], y, slope)


def test_calibrate_over_a_whole_rotor_measures_the_model_curves(tmp_path, capsys):
    rec, rig = tmp_path / "cal.mcap", tmp_path / "rig.toml"
    assert main(["simulate", "clearance", "--calibration", "--out", str(rec), "--seed", "331",
                 "--blades", "50", "--pitch", "21", "--rpm", "4000"]) == 0
    assert main(["calibrate", "clearance", str(rec), "--out", str(rig)]) == 0
    assert "a whole rotor: no response" in capsys.readouterr().err
    probe = parse_rig(rig.read_text()).probes[0]
    cal = probe.calibration
    table = {"clearance_mm": cal.clearance_mm, "code_blade": cal.code_blade, "code_gap": cal.code_gap}
    err = _curve_error_um(table, calibration_curves(ClearanceScenario(blades=50, pitch_mm=21.0)),
                          probe.ld_over_l0, probe.circuit_gain_codes)
    assert len(cal.clearance_mm) >= 25
    assert np.max(np.abs(err)) < 1.3   # µm; measured 0.84
    assert abs(probe.setting(DetectSettings).dip_shape_exponent - 0.7) < 0.03  # 0.715; the model's 0.687 (tails widen it)
    assert probe.settings.get(Response) is None


@pytest.mark.parametrize("sensor", [{}, {"field": "gauss_lorentz", "width_mm": 2.5, "tail_exponent": 0.7}])
def test_calibrate_over_a_fragment_measures_the_curves_and_the_response(tmp_path, sensor):
    """The curves of the whole rotor and its response, from the field fitted over a fragment,
    against the model's (its direct sums over the rotor's blades)."""
    bench = ClearanceScenario(blades=48, pitch_mm=17.0, sensor=sensor)
    cal = ClearanceScenario(kind="calibration", seed=332, blades=48, pitch_mm=17.0, rpm_start=6000, rpm_end=6000,
                            dwell_s=0.08, fragment_blades=5, sensor=sensor)
    cal.duration_s = len(cal.setpoints_mm) * cal.dwell_s
    rec, rig = tmp_path / "cal.mcap", tmp_path / "rig.toml"
    write(simulate(cal), rec)
    assert main(["calibrate", "clearance", str(rec), "--out", str(rig)]) == 0
    probe = parse_rig(rig.read_text()).probes[0]
    c = probe.calibration
    err = _curve_error_um({"clearance_mm": c.clearance_mm, "code_blade": c.code_blade, "code_gap": c.code_gap},
                          calibration_curves(bench), probe.ld_over_l0, probe.circuit_gain_codes)
    resp, model = probe.settings[Response], model_response(bench)
    ys = np.asarray(resp.clearance_mm)
    k1, m1 = resp.rows()[:, 0], np.asarray(model["kernel"]).reshape(-1, model["taps"])[:, 0]
    s1, n1 = resp.rows("shift")[:, 0], np.asarray(model["shift"]).reshape(-1, model["taps"])[:, 0]
    m1, n1 = (np.interp(ys, model["clearance_mm"], v) for v in (m1, n1))
    assert len(c.clearance_mm) == 28 and np.max(np.abs(err)) < 1.8   # µm; measured 0.65, 1.16
    # the first taps, against the largest of the model's: measured 1.6 % and 1.3 %, 0.8 % and 0.8 %
    assert np.max(np.abs(k1 - m1)) < 0.025 * np.max(np.abs(m1))
    assert np.max(np.abs(s1 - n1)) < 0.012 * np.max(np.abs(n1))


def test_calibrate_rejects_a_bench_recording(tmp_path):
    rec = tmp_path / "bench.mcap"
    write(simulate(ClearanceScenario(seed=332, duration_s=0.02)), rec)
    assert main(["calibrate", "clearance", str(rec), "--out", str(tmp_path / "r.toml")]) == 2


def test_seed_workflow_calibrate_then_measure_the_demo(tmp_path):
    """The demo rotor's calibration run (a fragment) -> calibrate -> replay the shipped demo."""
    cal, rig, res = tmp_path / "cal.mcap", tmp_path / "rig.toml", tmp_path / "res.mcap"
    assert main(["simulate", "clearance", "--scenario", str(ROOT / "scenarios" / "clearance_calibration.toml"),
                 "--out", str(cal)]) == 0
    assert main(["calibrate", "clearance", str(cal), "--out", str(rig)]) == 0
    assert main(["replay", str(ROOT / "clearance_demo.mcap"), "--rig", str(rig), "--out", str(res), "--quiet"]) == 0
    _, rec = load(ROOT / "clearance_demo.mcap")
    truth = dict(rec["/truth/ecs1/passages"])
    truth["index"] = np.round(truth.pop("t_ns") / 1000).astype(np.int64)
    sc = score_passages(passages(res), truth, 48)
    unc = score_passages(passages(res, "/clearance/ecs1/uncorrected"), truth, 48)
    assert sc.matched == sc.truth and sc.slips == 0 and sc.valid == sc.matched and sc.unnumbered == 0
    assert sc.rms_um <= 1.05 and abs(sc.mean_um) <= 0.3 and sc.blade_std_um <= 0.1   # measured 0.71 / +0.01 / 0.06
    assert unc.blade_std_um > 10 * sc.blade_std_um                                    # measured 0.92
