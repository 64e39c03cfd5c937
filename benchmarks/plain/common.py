"""What the plain references share: a stage's whole input, joined, and a copy of it set up."""

from __future__ import annotations

import copy

import numpy as np

from ..chain_stages import batches


def _joined(stage, seen, k=0):
    return np.concatenate([b[k].samples for b in batches(stage, seen)]).astype(np.float64)


def _fields(stage, seen):
    evs = [b[0] for b in batches(stage, seen)]
    return {k: np.concatenate([e.fields[k] for e in evs]) for k in evs[0].fields}, evs[0].rate_hz


def _set_up(stage, seen):
    """A copy of ``stage`` whose rate-dependent parameters are set (one chunk processed)."""
    stage = copy.deepcopy(stage)
    stage.process(*batches(stage, seen)[0])
    return stage
