"""Torque (eq. 17) and the validity bitmask of one reading (smoothed or causal)."""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline import Chunk, Stage

from . import flags as F


@njit(cache=True, nogil=True, error_model="numpy")
def torque_kernel(twist, phase_flags, c, lock):
    """M = c·δα (eq. 17) where every bit is clear, and the bits of ``/torque/valid``.

    Parameters
    ----------
    twist, c : ndarray of float64
        The twist (rad) and the stiffness (N*m/rad), sample by sample.
    phase_flags, lock : ndarray of int32
        The phase stage's bits and the stiffness's lock (1 while it has a reading).

    Returns
    -------
    torque : ndarray of float64
        N*m, NaN where any bit is set.
    valid : ndarray of int32
        The phase bits, NOT_LOCKED without a stiffness reading, ACQUIRING where the twist is
        unknown for no phase bit.
    """
    torque = np.empty(len(twist))
    valid = np.empty(len(twist), dtype=np.int32)
    for k in range(len(twist)):
        v = np.int32(phase_flags[k])
        if not lock[k] > 0:
            v |= F.NOT_LOCKED
        if np.isnan(twist[k]) and (v & F.PHASE_BITS_FOR_TWIST) == 0:
            v |= F.ACQUIRING
        valid[k] = v
        torque[k] = c[k] * twist[k] if v == 0 else np.nan
    return torque, valid


class StiffnessTorque(Stage):
    """(twist, phase flags, stiffness, stiffness lock) -> torque M = c·δα (eq. 17) and valid.

    ``valid`` holds the phase stage's bits, NOT_LOCKED where the stiffness has no reading, and
    ACQUIRING where the twist is unknown for no phase bit (the smoothed twist's window reaches
    past an acquisition). Stateless, so trivially chunk-invariant.
    """

    def __init__(self, twist: str, phase_flags: str, stiffness: str, lock: str, *,
                 torque: str = "/torque/torque", valid: str = "/torque/valid"):
        self.inputs = (twist, phase_flags, stiffness, lock)
        self.outputs = (torque, valid)
        self.outputs_seen = self.valid_seen = 0   # for the replay's summary line

    def process(self, twist: Chunk, pflags: Chunk, c: Chunk, lock: Chunk) -> list[Chunk]:
        torque, valid = torque_kernel(twist.samples, pflags.samples, c.samples, lock.samples)
        self.outputs_seen += len(valid)
        self.valid_seen += int(np.count_nonzero(valid == 0))
        return [twist.derive(torque, signal=self.outputs[0], unit="N*m"),
                twist.derive(valid, signal=self.outputs[1], unit="")]
