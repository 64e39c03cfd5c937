"""The clearance chain of one probe: detection -> numbering and ΔC -> clearance (seed 001)."""

from __future__ import annotations

from pipeline import Stage
from pipeline.rig import ProbeRig

from .detect import PassageDetector
from .estimate import ClearanceEstimator
from .numbering import BladeNumbering


def build(probe: ProbeRig) -> list[Stage]:
    return [PassageDetector(probe), BladeNumbering(probe), ClearanceEstimator(probe)]
