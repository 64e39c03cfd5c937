"""Torque (eq. 17) and the validity bitmask of one reading (smoothed or causal)."""

from __future__ import annotations

import numpy as np

from pipeline import Chunk, Stage

from . import flags as F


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

    def process(self, twist: Chunk, pflags: Chunk, c: Chunk, lock: Chunk) -> list[Chunk]:
        valid = pflags.samples.astype(np.int32)
        valid |= np.where(lock.samples > 0, 0, F.NOT_LOCKED).astype(np.int32)
        unknown = np.isnan(twist.samples) & ((valid & F.PHASE_BITS_FOR_TWIST) == 0)
        valid |= np.where(unknown, F.ACQUIRING, 0).astype(np.int32)
        torque = np.where(valid == 0, c.samples * twist.samples, np.nan)
        return [twist.derive(torque, signal=self.outputs[0], unit="N*m"),
                twist.derive(valid, signal=self.outputs[1], unit="")]
