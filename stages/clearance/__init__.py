"""The blade tip clearance chain (seed 001): passage detection, numbering, clearance."""

from pipeline.chains import ChainSpec
from pipeline.rig import Calibration, ProbeRig

from .display import DISPLAY
from .settings import DetectSettings, EstimateSettings, NumberingSettings


def _build(section):
    from .chain import build
    return build(section)


CHAIN = ChainSpec(
    name="clearance", table="clearance.probe",
    display=DISPLAY,
    settings={"": (ProbeRig, DetectSettings, NumberingSettings, EstimateSettings),
              "calibration": (Calibration,)},
    build=_build,
    inputs=lambda p: [(f"probe {p.name} topic", p.topic)]
    + ([(f"probe {p.name} opr_topic", p.opr_topic)] if p.opr_topic else []),
    analog=lambda p: [p.topic],
    describe=lambda p: (f"probe {p.name}: {p.topic}, {p.blades} blades, K {p.circuit_gain_codes:g}, "
                        f"d {p.ld_over_l0:g}, "
                        f"{'calibrated' if p.calibration is not None else 'no calibration'}"
                        + (f", once-per-rev {p.opr_topic}" if p.opr_topic else "")))
