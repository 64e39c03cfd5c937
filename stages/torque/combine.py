"""Fusion of the two trackers, stiffness (eq. 22), torque (eq. 17) and the validity bitmask."""

from __future__ import annotations

import numpy as np

from pipeline import Chunk, Stage

from . import flags as F
from .model import stiffness


class StiffnessTorque(Stage):
    """(twist, phase flags, frequency and lock of both trackers) -> frequency, stiffness, torque, valid.

    Both sensors see the same ω̃ with amplitudes in the ratio x̃1/x̃2 = J_T·Σ i_k²/J_Bk (eq. 9);
    the locked estimates are averaged with weights proportional to the squared expected
    amplitude (the inverse variance of a frequency estimate scales with the SNR squared).
    Then c = ω̃²/k_J (eq. 22) and M = c·δα (eq. 17). Stateless, so trivially chunk-invariant.
    """

    def __init__(self, twist: str, phase_flags: str, freq_gearbox: str, lock_gearbox: str,
                 freq_turbine: str, lock_turbine: str, *, k_j: float, amplitude_ratio: float,
                 frequency: str = "/torque/frequency", stiffness: str = "/torque/stiffness",
                 torque: str = "/torque/torque", valid: str = "/torque/valid"):
        self.inputs = (twist, phase_flags, freq_gearbox, lock_gearbox, freq_turbine, lock_turbine)
        self.outputs = (frequency, stiffness, torque, valid)
        self.k_j = k_j
        self.w_gearbox = amplitude_ratio ** 2

    def process(self, twist: Chunk, pflags: Chunk, f_g: Chunk, lock_g: Chunk, f_t: Chunk,
                lock_t: Chunk) -> list[Chunk]:
        wg = self.w_gearbox * lock_g.samples
        wt = lock_t.samples.astype(np.float64)
        wsum = wg + wt
        locked = wsum > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(locked, (wg * np.nan_to_num(f_g.samples) + wt * np.nan_to_num(f_t.samples)) / wsum,
                         np.nan)
        c = stiffness(f, self.k_j)
        valid = pflags.samples | np.where(locked, 0, F.NOT_LOCKED).astype(np.int32)
        return [twist.derive(f, signal=self.outputs[0], unit="Hz"),
                twist.derive(c, signal=self.outputs[1], unit="N*m/rad"),
                twist.derive(c * twist.samples, signal=self.outputs[2], unit="N*m"),
                twist.derive(valid.astype(np.int32), signal=self.outputs[3], unit="")]
