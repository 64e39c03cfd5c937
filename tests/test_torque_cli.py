"""End to end: simulate torque -> replay -> score against the truth; calibrate ψ0."""

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.graph import collect
from pipeline.mcap_source import McapSource
from pipeline.rig import dump_rig, load_rig
from stages.torque.settings import PhaseSettings, TrackerSettings

SCENARIO = """seed = 57
duration_s = 1.6
sample_rate_hz = 60000.0
teeth = 44
speed_rpm = 11000.0
natural_frequency_hz = 230.0
damping_ratio = 0.011
design_torque_nm = 16000.0
torque_nm = [[0.0, 16000.0]]
mount_phase_rad = 1.3
f_min_hz = 120.0
f_max_hz = 300.0
f_init_hz = 207.0
"""


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    scen = tmp / "bench.toml"
    scen.write_text(SCENARIO)
    rec, res = tmp / "bench.mcap", tmp / "results.mcap"
    assert main(["simulate", "torque", "--scenario", str(scen), "--out", str(rec)]) == 0
    assert main(["replay", str(rec), "--out", str(res), "--quiet"]) == 0
    r, t = collect(McapSource(res)), collect(McapSource(rec))
    return r, {k: v[::2] for k, v in t.items() if k.startswith("/truth/")}


def test_simulate_then_replay_scores_against_truth(replayed):
    r, truth = replayed
    for topic in ("speed", "twist", "frequency", "stiffness", "torque", "valid"):
        assert len(r[f"/torque/{topic}"]) == 1600
    for topic in ("gearbox/carrier", "turbine/vibration", "tracker/turbine/env_mid", "phase"):
        assert len(r[f"/torque/{topic}"])
    after = slice(600, None)
    tw = r["/torque/twist"][after] / truth["/truth/twist"][after] - 1
    assert np.nanmedian(np.abs(tw)) < 0.005
    sp = r["/torque/speed"][after] / truth["/truth/speed"][after] - 1
    assert np.nanmedian(np.abs(sp)) < 1e-3
    f = r["/torque/frequency"][after] / truth["/truth/frequency"][after] - 1
    assert np.isfinite(f).mean() > 0.5


def test_replayed_torque_within_2_percent(replayed):
    r, truth = replayed
    tq = r["/torque/torque"][600:] / truth["/truth/torque"][600:] - 1
    assert np.nanmedian(np.abs(tq)) < 0.02


def test_calibrate_psi0_from_zero_torque_then_twist_is_right(tmp_path):
    zero = tmp_path / "zero.toml"
    zero.write_text(SCENARIO.replace("design_torque_nm = 16000.0", "design_torque_nm = 0.0")
                    .replace("[[0.0, 16000.0]]", "[[0.0, 0.0]]").replace("seed = 57", "seed = 58")
                    .replace("duration_s = 1.6", "duration_s = 0.6")
                    + "rig_phase_offset_rad = 0.0\n")
    rec, rig_out = tmp_path / "zero.mcap", tmp_path / "rig.toml"
    assert main(["simulate", "torque", "--scenario", str(zero), "--out", str(rec)]) == 0
    assert main(["calibrate", "torque", str(rec), "--start", "0.1", "--end", "0.6",
                 "--out", str(rig_out)]) == 0
    rig = load_rig(rig_out)
    assert rig.torque.phase_offset_rad == pytest.approx(1.3, abs=2e-3)
    assert rig.torque.setting(TrackerSettings).f_max_hz == 300.0  # the rest of the rig kept
    loaded = tmp_path / "loaded.toml"
    loaded.write_text(SCENARIO.replace("duration_s = 1.6", "duration_s = 0.8") + "rig_phase_offset_rad = 0.0\n")
    rec2, res = tmp_path / "loaded.mcap", tmp_path / "res.mcap"
    assert main(["simulate", "torque", "--scenario", str(loaded), "--out", str(rec2)]) == 0
    assert main(["replay", str(rec2), "--rig", str(rig_out), "--out", str(res), "--quiet"]) == 0
    tw = collect(McapSource(res))["/torque/twist"][200:]
    truth = collect(McapSource(rec2))["/truth/twist"][::2][200:len(tw) + 200]
    assert np.nanmedian(np.abs(tw / truth - 1)) < 0.005


def test_calibrate_rejects_a_segment_without_carrier(tmp_path, capsys):
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO.replace("duration_s = 1.6", "duration_s = 0.3"))
    rec = tmp_path / "s.mcap"
    assert main(["simulate", "torque", "--scenario", str(scen), "--out", str(rec)]) == 0
    assert main(["calibrate", "torque", str(rec), "--start", "0.2", "--end", "0.1",
                 "--out", str(tmp_path / "r.toml")]) == 2
    assert main(["calibrate", "torque", str(rec), "--start", "5", "--end", "6",
                 "--out", str(tmp_path / "r.toml")]) == 2
    assert "no usable phase" in capsys.readouterr().err


def test_tooth_table_resolves_twist_within_a_revolution(tmp_path):
    """calibrate measures the wheels' per-tooth errors; then the twist of each single tooth is right."""
    common = "wheel_seed = 7\npitch_error_rad = 0.05\n"
    zero = tmp_path / "zero.toml"
    zero.write_text(SCENARIO.replace("design_torque_nm = 16000.0", "design_torque_nm = 0.0")
                    .replace("[[0.0, 16000.0]]", "[[0.0, 0.0]]").replace("seed = 57", "seed = 61")
                    .replace("duration_s = 1.6", "duration_s = 0.6") + common)
    loaded = tmp_path / "loaded.toml"
    loaded.write_text(SCENARIO.replace("duration_s = 1.6", "duration_s = 0.6").replace("seed = 57", "seed = 62")
                      + common)
    rz, rl, rig, res = (tmp_path / n for n in ("zero.mcap", "loaded.mcap", "rig.toml", "res.mcap"))
    assert main(["simulate", "torque", "--scenario", str(zero), "--out", str(rz)]) == 0
    assert main(["simulate", "torque", "--scenario", str(loaded), "--out", str(rl)]) == 0
    assert main(["calibrate", "torque", str(rz), "--start", "0.05", "--end", "0.6", "--out", str(rig)]) == 0
    assert len(load_rig(rig).torque.setting(PhaseSettings).tooth_errors_turbine_rad) == 44
    assert main(["replay", str(rl), "--rig", str(rig), "--out", str(res), "--quiet"]) == 0
    truth = collect(McapSource(rl))["/truth/twist"][::2]

    def tooth_error(rig_path):
        assert main(["replay", str(rl), "--rig", str(rig_path), "--out", str(res), "--quiet"]) == 0
        tw = collect(McapSource(res))["/torque/twist_tooth"]
        e = np.abs(tw[100:] / truth[100:len(tw)] - 1)
        assert np.isfinite(e).all()
        return np.median(e)

    corrected = tooth_error(rig)
    flat = load_rig(rig).raw
    flat["torque"]["tooth_errors_gearbox_rad"] = [0.0] * 44
    flat["torque"]["tooth_errors_turbine_rad"] = [0.0] * 44
    (tmp_path / "flat.toml").write_text(dump_rig(flat))
    uncorrected = tooth_error(tmp_path / "flat.toml")
    assert corrected < 0.03 and corrected < uncorrected / 5, (corrected, uncorrected)
    assert main(["replay", str(rl), "--out", str(res), "--quiet"]) == 0  # no table: no such topic
    assert "/torque/twist_tooth" not in collect(McapSource(res))
