"""End to end: simulate torque -> replay -> score against the truth; calibrate ψ0; a family's
realisation from the command line; replay says when it cannot measure.

The end-to-end bench (seed 57) was not used while tuning. Its limits were fixed, before this
version of the chain was run on it, from 40 other realisations of its scenario (seeds
2000-2039, tuning), near their 90th percentile and never looser than issue 14's targets but for
the twist: at 7.4 samples per tooth (60 kHz, 44 teeth, 11 krpm) the straight lines the tooth
demodulation then integrated missed the carrier's curvature by about 1 mrad a tooth, and those
realisations read the twist within 0.086 % (median; 0.090 % at the 90th percentile). The
two-tooth Hann window since misses by less; the limit stands.
"""

import numpy as np
import pytest

from stages.torque import flags as F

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
#: median |relative error| after 0.6 s, and the least share of valid torque
LIMITS_E2E = dict(frequency=0.006, stiffness=0.012, torque=0.012, twist=0.001, speed=3e-5, valid=0.98)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    scen = tmp / "bench.toml"
    scen.write_text(SCENARIO)
    rec, res = tmp / "bench.mcap", tmp / "results.mcap"
    assert main(["simulate", "torque", "--scenario", str(scen), "--out", str(rec)]) == 0
    assert main(["replay", str(rec), "--out", str(res), "--quiet"]) == 0
    r, t = collect(McapSource(res)), collect(McapSource(rec))
    return r, {k: v[::2] for k, v in t.items() if k.startswith("/truth/")}, rec


def test_simulate_then_replay_scores_against_truth(replayed):
    r, truth, _ = replayed
    for topic in ("speed", "twist", "frequency", "stiffness", "torque", "valid", "causal/frequency",
                  "causal/twist", "causal/torque", "causal/valid"):
        assert len(r[f"/torque/{topic}"]) == 1600, topic
    for topic in ("gearbox/carrier", "turbine/vibration", "tracker/turbine/env_mid", "phase",
                  "phase/teeth", "phase/vibration", "tracker/phase/lbr", "tracker/gearbox/spread"):
        assert len(r[f"/torque/{topic}"]), topic
    after = slice(600, None)
    for k in ("twist", "speed", "frequency", "stiffness", "torque"):
        e = np.abs(r[f"/torque/{k}"][after] / truth[f"/truth/{k}"][after] - 1)
        assert np.nanmedian(e) < LIMITS_E2E[k], (k, np.nanmedian(e))
    valid = r["/torque/valid"][after]
    assert F.valid_share(valid) >= LIMITS_E2E["valid"]
    assert np.array_equal(np.isnan(r["/torque/torque"]), r["/torque/valid"] != 0)


def test_reading_causal_puts_the_causal_reading_on_the_contract_topics(replayed, tmp_path, capsys):
    """--reading causal (the default of --follow and --realtime): /torque/* is the causal reading,
    the same numbers the smoothed replay wrote under /torque/causal/*; the results' rig says so,
    and the summary gives each reading's share of valid torque."""
    r, _, rec = replayed
    res = tmp_path / "causal.mcap"
    assert main(["replay", str(rec), "--out", str(res), "--reading", "causal"]) == 0
    c = collect(McapSource(res))
    for k in ("frequency", "stiffness", "twist", "torque", "valid"):
        assert np.array_equal(c[f"/torque/{k}"], r[f"/torque/causal/{k}"], equal_nan=k != "valid"), k
    assert not any(t.startswith("/torque/causal/") for t in c)
    assert 'reading = "causal"' in McapSource(res).rig_text
    share = 100 * F.valid_share(c["/torque/valid"])
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("torque: ")]
    assert lines == [f"torque: {share:.1f} % of 1600 outputs valid (/torque/valid)"]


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


def test_a_family_realisation_from_the_command_line(tmp_path):
    """``simulate torque --scenario FAMILY --seed N`` writes realisation N of the family: the
    same file for the same seed, another bench for another seed."""
    from pathlib import Path
    family = Path(__file__).resolve().parents[1] / "recordings" / "scenarios" / "torque_family_phase.toml"
    runs = {}
    for name, seed in (("a", 3150), ("b", 3150), ("c", 3151)):
        out = tmp_path / f"{name}.mcap"
        assert main(["simulate", "torque", "--scenario", str(family), "--seed", str(seed),
                     "--duration", "0.05", "--out", str(out)]) == 0
        runs[name] = (McapSource(out).rig_text, collect(McapSource(out))["/tach1/raw"])
    assert runs["a"][0] == runs["b"][0] and np.array_equal(runs["a"][1], runs["b"][1])
    assert runs["a"][0] != runs["c"][0]


def test_replay_says_once_when_no_route_finds_the_line(tmp_path, capsys):
    """No additive EMF and no ripple to drive the mode: no route has a line, the torque is never
    valid, and replay says so once on stderr and in /diagnostics, naming the routes."""
    scen = tmp_path / "quiet.toml"
    scen.write_text(SCENARIO.replace("duration_s = 1.6", "duration_s = 1.5")
                    + "vibration_v_per_rad_s = 0.0\nripple_nm = 0.0\n")
    rec, res = tmp_path / "quiet.mcap", tmp_path / "res.mcap"
    assert main(["simulate", "torque", "--scenario", str(scen), "--out", str(rec)]) == 0
    assert main(["replay", str(rec), "--out", str(res), "--quiet"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "cannot_measure" in line]
    assert len(err) == 1 and "no torsional line on any route for 1 s" in err[0]
    assert all(f"{route} " in err[0] for route in ("gearbox", "turbine", "phase"))
    r = collect(McapSource(res))
    assert F.valid_share(r["/torque/valid"]) == 0.0
    from mcap.reader import make_reader
    with open(res, "rb") as f:
        kinds = [m.data for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/diagnostics"]
    assert sum(b"cannot_measure" in k for k in kinds) == 1
