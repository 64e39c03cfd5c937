"""Plain numpy/scipy implementations of the chains' computations, for the benchmark table only.

Each ``REFERENCES[stage class name](stage, seen) -> (samples, seconds)`` does what the stage does
with the vectorised tools an engineer would reach for first (``scipy.signal`` filters, numpy
crossings and interpolation). They are timed, not used: accuracy comes from the stages.
"""

from __future__ import annotations

import copy

import numpy as np
from scipy import signal

from .chain_stages import batches
from .timing import best_time


def _joined(stage, seen, k=0):
    return np.concatenate([b[k].samples for b in batches(stage, seen)]).astype(np.float64)


def separate(stage, seen):
    """Carrier high-pass and vibration low-pass/decimate/high-pass with sosfilt."""
    x = np.nan_to_num(_joined(stage, seen))
    stage = copy.deepcopy(stage)
    stage.process(batches(stage, seen)[0][0])  # sets the filters up for the input rate
    hp = stage.hp[None, :]
    vhp = stage.vhp[None, :]

    def run():
        car = signal.sosfilt(hp, x).astype(np.float32)
        w = signal.sosfilt(stage.lp, x)[::stage.decim]
        return car, signal.sosfilt(vhp, w).astype(np.float32)
    return len(x), best_time(run, repeat=3, min_time=0.0)


REFERENCES = {"Separate": separate}
