"""The chains a rig file describes, as lists of stages.

Each chain lives in ``stages/`` and exposes ``build(section) -> list[Stage]``; this module only
maps rig sections to them, so that ``replay``, ``regress`` and the benchmarks share one wiring.
"""

from __future__ import annotations

import importlib

from .errors import UserError
from .rig import Rig
from .stage import Stage

TORQUE_CHAIN = "stages.torque.chain"
CLEARANCE_CHAIN = "stages.clearance.chain"


def _builder(module: str):
    try:
        return importlib.import_module(module).build
    except ModuleNotFoundError as e:
        if e.name and module.startswith(e.name):
            raise UserError(f"this rotorscope has no {module.split('.')[1]} chain ({module})") from None
        raise


def build_stages(rig: Rig) -> list[Stage]:
    """Every stage of every chain the rig describes."""
    stages: list[Stage] = []
    if rig.torque is not None:
        stages += _builder(TORQUE_CHAIN)(rig.torque)
    for probe in rig.probes:
        stages += _builder(CLEARANCE_CHAIN)(probe)
    return stages
