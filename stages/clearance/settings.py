"""Settings of the clearance chain's stages: the keys of ``[[clearance.probe]]`` beyond the
contract (see docs/rig.md, generated from these types)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.settings import SettingsError, key

from .response import TAPS_MAX

MIN_DIP_PER_GAIN = 1e-4  # default detect_min_dip_codes, per code of K: far below any blade's dip


@dataclass(frozen=True, kw_only=True)
class DetectSettings:
    """Blade passage detection and the fits of the blade and gap extremes."""

    detect_enter: float = key(0.5, "a blade starts this fraction of the mean dip depth below the gap's maximum",
                              gt=0.0, lt=1.0)
    detect_exit: float = key(0.6, "a blade ends this fraction of the way back from its minimum to the gap's maximum",
                             gt=0.0, lt=1.0)
    detect_min_dip_codes: float | None = key(None, "the code span that arms the detection", "code",
                                             gt=0.0, le=1e12, default_doc="1e-4·circuit_gain_codes")
    fit_blade_fraction: float = key(0.1, "half-width of the blade extreme's fit, fraction of the blade's width",
                                    gt=0.0, le=1.0)
    fit_gap_fraction: float = key(0.1, "half-width of the gap extreme's fit, fraction of the gap's length",
                                  gt=0.0, le=1.0)
    opr_high_v: float = key(3.0, "once-per-revolution TTL: a rising edge above this", "V", ge=-1e3, le=1e3)
    opr_low_v: float = key(2.0, "once-per-revolution TTL: re-armed below this", "V", ge=-1e3, le=1e3)
    dip_shape_exponent: float = key(0.0, "p of the dip shape (1 + (z/w)²)^-p (written by calibrate "
                                    "clearance); 0: parabola fit only", ge=0.0, le=20.0)

    def check(self) -> None:
        if not self.opr_low_v < self.opr_high_v:
            raise SettingsError("opr_low_v", f"must be below opr_high_v ({self.opr_low_v} >= {self.opr_high_v})")

    def min_dip_codes(self, circuit_gain_codes: float) -> float:
        if self.detect_min_dip_codes is not None:
            return self.detect_min_dip_codes
        return MIN_DIP_PER_GAIN * circuit_gain_codes


@dataclass(frozen=True, kw_only=True)
class NumberingSettings:
    """Blade numbering from the once-per-revolution pulse or from passage timing."""

    opr_blade0_pitches: float | None = key(None, "blade 0 passes this many pitches after the pulse "
                                           "(checked against the data)", ge=0.0, lt=1.0,
                                           default_doc="learnt: the first blade after the pulse")
    blade_rotation: int = key(0, "with the pulse: the blade numbered 0 is this many blades after "
                              "the first blade after the pulse (the rig's own numbering)", ge=0, le=999)


@dataclass(frozen=True, kw_only=True)
class EstimateSettings:
    """Clearance per passage and per-blade summaries."""

    summary_revolutions: int = key(10, "per-blade means over blocks of this many revolutions",
                                   ge=1, le=1_000_000)


@dataclass(frozen=True, kw_only=True)
class Response:
    """The sensor's response along the rim, for the neighbour compensation (written by calibrate
    clearance): the reading kernel κ of stages/clearance/response.py at each clearance."""

    clearance_mm: tuple[float, ...] = key(doc="clearances where the kernel is given", unit="mm",
                                          min_length=1, increasing=True, ge=0.0, le=100.0)
    taps: int = key(doc="taps per clearance: κ_1 … κ_taps (κ_0 = 1 − 2·Σκ_k)", ge=1, le=TAPS_MAX)
    kernel: tuple[float, ...] = key(doc="κ_k, the share of blades b ± k in blade b's Δq: taps values "
                                    "per clearance, one clearance after the other", ge=-0.5, le=0.5)
    shift: tuple[float, ...] = key((), doc="σ_k, Δq_b's change per pitch blade b + k moves (over Δq; "
                                   "σ_−k = −σ_k), laid out as kernel; none: stagger not compensated",
                                   ge=-10.0, le=10.0)

    def check(self) -> None:
        n = self.taps * len(self.clearance_mm)
        for name in ("kernel", "shift"):
            got = len(getattr(self, name))
            if got != n and (name == "kernel" or got):
                raise SettingsError(name, f"{got} values for {self.taps} taps at "
                                    f"{len(self.clearance_mm)} clearances")
        if np.any(1.0 - 2.0 * self.rows().sum(axis=1) <= 0.0):
            raise SettingsError("kernel", "the blade's own share 1 - 2·Σκ_k must be positive")

    def rows(self, name: str = "kernel") -> np.ndarray:
        """The kernel (or the shift kernel: zeros if none) as a (clearances, taps) array."""
        v = np.asarray(getattr(self, name) or np.zeros(self.taps * len(self.clearance_mm)), float)
        return v.reshape(len(self.clearance_mm), self.taps)
