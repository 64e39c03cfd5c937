"""Rig file parsing and validation: errors name the key."""

import pytest

from pipeline.rig import RigError, parse_rig
from stages.torque.settings import TrackerSettings

GOOD = """
[torque]
tach_gearbox = "/tach1/raw"
tach_turbine = "/tach2/raw"
teeth = 40
phase_offset_rad = 0.5
inertia_turbine = 1.8
inertia_propellers = [150.0, 140.0]
gear_ratios = [5.5, 5.5]
[torque.tracker]
f_min_hz = 60.0
f_max_hz = 200.0
f_init_hz = 110.0

[[clearance.probe]]
name = "ecs1"
topic = "/ecs1/code"
blades = 60
opr_topic = "/opr/raw"
circuit_gain_codes = 50000.0
ld_over_l0 = 0.0187
[clearance.probe.calibration]
clearance_mm = [0.3, 0.4, 0.5]
code_blade = [100.0, 200.0, 280.0]
code_gap = [900.0, 905.0, 908.0]
"""


def test_parses_the_contract_example():
    rig = parse_rig(GOOD)
    t = rig.torque
    assert t.teeth == 40 and t.gear_ratios == (5.5, 5.5)
    assert t.setting(TrackerSettings).f_init_hz == 110.0
    assert t.setting(TrackerSettings).gain == 0.016          # a default
    (p,) = rig.probes
    assert p.name == "ecs1" and p.blades == 60 and p.opr_topic == "/opr/raw"
    assert p.calibration.clearance_mm == (0.3, 0.4, 0.5)


@pytest.mark.parametrize("old,new,key", [
    ("teeth = 40", "teeth = \"forty\"", "torque.teeth"),
    ("teeth = 40\n", "", "torque.teeth: missing"),
    ("gear_ratios = [5.5, 5.5]", "gear_ratios = [5.5]", "torque.gear_ratios"),
    ("inertia_turbine = 1.8", "inertia_turbine = -1.8", "torque.inertia_turbine"),
    ("f_init_hz = 110.0", "f_init_hz = 300.0", "torque.tracker.f_init_hz"),
    ("blades = 60", "blades = 0", "clearance.probe[0].blades"),
    ("ld_over_l0 = 0.0187", "ld_over_l0 = 1.5", "clearance.probe[0].ld_over_l0"),
    ("code_gap = [900.0, 905.0, 908.0]", "code_gap = [900.0, 905.0]", "calibration.code_gap"),
    ("code_blade = [100.0, 200.0, 280.0]", "code_blade = [100.0, 300.0, 200.0]", "not monotone"),
    ("clearance_mm = [0.3, 0.4, 0.5]", "clearance_mm = [0.3, 0.5, 0.4]", "increase strictly"),
    ("teeth = 40", "teeth = ", "not valid TOML"),
    ("teeth = 40", "teeth = 4611686018427387904", "torque.teeth: 4611686018427387904 is out of range"),
    ("blades = 60", "blades = 1000000000", "clearance.probe[0].blades: 1000000000 is out of range"),
    ("inertia_turbine = 1.8", "inertia_turbine = 5e-324", "torque.inertia_turbine: 5e-324 is out of range"),
    ("f_init_hz = 110.0", "f_init_hz = 110.0\ngian = 0.5", "torque.tracker.gian: unknown key (did you mean gain?)"),
    ("f_init_hz = 110.0", "f_init_hz = 110.0\ngain = \"high\"", "torque.tracker.gain: expected a finite number > 0, ≤ 1, got 'high'"),
    ("teeth = 40", "teeth = 40\noutput_rate_hz = \"fast\"", "torque.output_rate_hz: expected a finite number"),
    ("teeth = 40", "teeth = 40\noutput_rate_hz = 0", "torque.output_rate_hz: 0 is out of range"),
    ("teeth = 40", "teeth = 40\nvibration_rate_hz = [1, 2]", "torque.vibration_rate_hz: expected a finite number"),
    ("teeth = 40", "teeth = 40\nteeht = 40", "torque.teeht: unknown key (did you mean teeth?)"),
    ("code_gap = [900.0, 905.0, 908.0]", "code_gap = [900.0, 905.0, inf]", "calibration.code_gap[2]"),
    ("clearance_mm = [0.3, 0.4, 0.5]", "clearance_mm = [0.3, 0.4, inf]", "calibration.clearance_mm[2]"),
    ('opr_topic = "/opr/raw"', 'opr_topic = "/ecs1/code"', "clearance.probe[0].opr_topic: is the same channel"),
    ('name = "ecs1"', 'name = "a/b"', "clearance.probe[0].name: 'a/b' is not a plain name"),
    ("blades = 60", "blades = 60\ndetect_enter = nan", "clearance.probe[0].detect_enter: expected a finite number"),
    ("[torque]", "[torqe]", "torqe: unknown table (did you mean [torque]?)"),
])
def test_errors_name_the_key(old, new, key):
    assert old in GOOD
    with pytest.raises(RigError) as e:
        parse_rig(GOOD.replace(old, new, 1), "bench.toml")
    assert key in str(e.value) and str(e.value).startswith("bench.toml: ") and "\n" not in str(e.value)


def test_a_rig_with_no_chain_is_an_error():
    with pytest.raises(RigError, match="no chain"):
        parse_rig("[clearance]\n")
    with pytest.raises(RigError, match="unknown table"):
        parse_rig("[other]\nx = 1\n")


def test_deep_nesting_is_one_line():
    with pytest.raises(RigError, match="nest too deeply"):
        parse_rig("x = " + "[" * 100_000 + "]" * 100_000)


def test_dump_round_trips():
    rig = parse_rig(GOOD)
    again = parse_rig(rig.dumps())
    assert again.raw == rig.raw
