"""The clearance simulator: its truth agrees with its signals, and scenarios replay bit for bit."""

import numpy as np
import pytest

from pipeline.mcap_source import McapSource
from pipeline.rig import parse_rig
from pipeline.sim.clearance import ClearanceScenario, simulate, write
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
