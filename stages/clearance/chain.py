"""The clearance chain of one probe: detection -> numbering and ΔC -> clearance -> the
neighbours' influence compensated per revolution (seed 001, and the joint model of
:mod:`.response`)."""

from __future__ import annotations

from pipeline import Stage
from pipeline.rig import ProbeRig

from .compensate import NeighbourCompensation
from .detect import PassageDetector
from .estimate import ClearanceEstimator
from .numbering import BladeNumbering


def build(probe: ProbeRig) -> list[Stage]:
    return [PassageDetector(probe), BladeNumbering(probe), ClearanceEstimator(probe), NeighbourCompensation(probe)]
