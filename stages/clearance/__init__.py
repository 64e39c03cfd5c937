"""The blade tip clearance chain (seed 001): passage detection, numbering, clearance."""

import numpy as np

from pipeline.chains import ChainSpec
from pipeline.rig import Calibration, ProbeRig
from pipeline.settings import SettingsError

from .display import DISPLAY
from .settings import DetectSettings, EstimateSettings, NumberingSettings, Response


def _build(section):
    from .chain import build
    return build(section)


def _check(probe: ProbeRig) -> None:
    """The calibration must be invertible: Δq = q_II - q_I monotone in clearance (eq. 5/7)."""
    if probe.calibration is None:
        return
    from .circuit import invert_code
    _, code_blade, code_gap = probe.calibration.arrays()
    d, k = probe.ld_over_l0, probe.circuit_gain_codes
    step = np.diff(invert_code(code_gap, d, k) - invert_code(code_blade, d, k))
    if not (np.all(step < 0) or np.all(step > 0)):
        raise SettingsError("calibration.code_gap", "q_II - q_I (the codes through the inverted circuit "
                            "transfer) is not monotone in clearance_mm")


def _summary(stages) -> list[str]:
    from .accounting import summary_lines
    return summary_lines(stages)


def _calibrate(probe: ProbeRig, recording, options: dict) -> tuple[dict, str]:
    from .calibrate import calibrate
    return calibrate(probe, recording, options)


CHAIN = ChainSpec(
    name="clearance", table="clearance.probe",
    display=DISPLAY,
    settings={"": (ProbeRig, DetectSettings, NumberingSettings, EstimateSettings),
              "calibration": (Calibration,), "response": (Response,)},
    build=_build,
    inputs=lambda p: [(f"probe {p.name} topic", p.topic)]
    + ([(f"probe {p.name} opr_topic", p.opr_topic)] if p.opr_topic else []),
    analog=lambda p: [p.topic],
    describe=lambda p: (f"probe {p.name}: {p.topic}, {p.blades} blades, K {p.circuit_gain_codes:g}, "
                        f"d {p.ld_over_l0:g}, "
                        f"{'calibrated' if p.calibration is not None else 'no calibration'}"
                        + (f", once-per-rev {p.opr_topic}" if p.opr_topic else "")),
    check=_check,
    calibrate=_calibrate,
    summary=_summary)
