"""Rig file parsing and validation: errors name the key."""

import pytest

from pipeline.rig import RigError, parse_rig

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
    assert t.teeth == 40 and t.gear_ratios == (5.5, 5.5) and t.tracker.f_init_hz == 110.0
    assert t.k_j == pytest.approx(1 / 1.8 + 5.5**2 / 150 + 5.5**2 / 140)
    (p,) = rig.probes
    assert p.name == "ecs1" and p.blades == 60 and p.opr_topic == "/opr/raw"
    assert p.calibration.clearance_mm.tolist() == [0.3, 0.4, 0.5]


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
])
def test_errors_name_the_key(old, new, key):
    assert old in GOOD
    with pytest.raises(RigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        parse_rig(GOOD.replace(old, new), "bench.toml")


def test_a_rig_with_no_chain_is_an_error():
    with pytest.raises(RigError, match="no chain"):
        parse_rig("[other]\nx = 1\n")


def test_dump_round_trips():
    rig = parse_rig(GOOD)
    again = parse_rig(rig.dumps())
    assert again.raw == rig.raw
