"""Settings of the torque chain's stages: the keys of ``[torque]`` beyond the contract, and of
``[torque.tracker]`` (see docs/rig.md, generated from these types)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.settings import SettingsError, key


@dataclass(frozen=True, kw_only=True)
class TorqueOutput:
    """Output grid shared by every torque stage."""

    output_rate_hz: float = key(1000.0, "rate of every torque output; must divide the sensor rate",
                                "Hz", ge=1.0, le=1e6)
    reading: str = key("smoothed", "what /torque/* carries: the smoothed reading (lag_s late; the "
                       "causal one under /torque/causal/*) or the causal one alone",
                       choices=("smoothed", "causal"))


@dataclass(frozen=True, kw_only=True)
class SeparateSettings:
    """Separation of each speed-sensor signal into carrier and vibration component (eq. 15-16)."""

    carrier_highpass_hz: float | None = key(None, "high-pass corner that keeps the carrier",
                                            "Hz", gt=0.0, le=1e7, default_doc="4·f_max_hz")
    vibration_rate_hz: float = key(10_000.0, "least rate of the decimated vibration component",
                                   "Hz", ge=100.0, le=1e7)


@dataclass(frozen=True, kw_only=True)
class PhaseSettings:
    """Phase difference of the two carriers, twist and speed (eq. 16-17)."""

    speed_min_rpm: float = key(1500.0, "below this shaft speed the twist is flagged SPEED_LOW",
                               "rpm", gt=0.0, le=1e6)
    carrier_min_v: float = key(0.05, "below this carrier amplitude a sensor is flagged NO_CARRIER",
                               "V", gt=0.0, le=1e4)
    twist_band_hz: float | None = key(None, "cut-off of the smoothed twist's zero-phase low-pass", "Hz",
                                      gt=0.0, le=1e6, default_doc="f_max_hz of [torque.tracker]")
    pattern_revolutions: float = key(100.0, "memory of the learnt tooth-pitch pattern", "revolutions",
                                     ge=8.0, le=1e6)
    tooth_errors_gearbox_rad: tuple[float, ...] | None = key(
        None, "per-tooth phase errors of the gearbox wheel (written by calibrate torque)", "rad",
        ge=-math.pi, le=math.pi, default_doc="none: no /torque/twist_tooth")
    tooth_errors_turbine_rad: tuple[float, ...] | None = key(
        None, "per-tooth phase errors of the turbine wheel (written by calibrate torque)", "rad",
        ge=-math.pi, le=math.pi, default_doc="none")

    def check(self) -> None:
        if (self.tooth_errors_gearbox_rad is None) != (self.tooth_errors_turbine_rad is None):
            missing = "tooth_errors_turbine_rad" if self.tooth_errors_turbine_rad is None else \
                "tooth_errors_gearbox_rad"
            raise SettingsError(missing, "missing: the tooth tables come in pairs")


@dataclass(frozen=True, kw_only=True)
class StiffnessSettings:
    """Stiffness tracked as a slow quantity (eq. 22): a Kalman filter and its fixed-lag smoother."""

    rate_per_sqrt_s: float = key(0.004, "random-walk rate of the stiffness: the standard deviation of "
                                 "its relative change over 1 s", "1/√s", gt=0.0, le=10.0)
    drift_per_s_sqrt_s: float = key(0.01, "random-walk rate of the stiffness's drift (its relative "
                                    "change per second); 0: none, a pure random walk", "1/(s·√s)",
                                    ge=0.0, le=100.0)
    measure_s: float = key(0.05, "interval of the line readings the filter takes", "s", ge=1e-3, le=10.0)
    lag_s: float = key(1.0, "delay of the smoothed reading: the readings it looks ahead", "s",
                       ge=0.0, le=100.0)
    hold_s: float = key(0.25, "a reading keeps the estimate valid this long (the smoother: either way)",
                        "s", ge=0.0, le=100.0)


@dataclass(frozen=True, kw_only=True)
class TrackerSettings:
    """Search-tracking of the torsional frequency by three resonant filters (eq. 18-20)."""

    f_min_hz: float = key(50.0, "lower end of the search range", "Hz", gt=0.0, le=1e5)
    f_max_hz: float = key(300.0, "upper end of the search range", "Hz", gt=0.0, le=1e5)
    f_init_hz: float | None = key(None, "where the search starts", "Hz", gt=0.0, le=1e5,
                                  default_doc="the middle of the range")
    delta_rel: float = key(0.065, "Δ: spacing of the outer filters, fraction of ν", ge=0.005, le=0.5)
    bandwidth_rel: float = key(0.065, "k_Φ: bandwidth of each filter, fraction of ν", ge=0.005, le=1.0)
    gain: float = key(0.016, "a of eq. 20 while tracking, in units of Δ per step", gt=0.0, le=1.0)
    search_gain: float = key(0.1, "step of the search, in units of Δ", gt=0.0, le=1.0)
    reacquire_gain: float = key(0.02, "step of a re-search once locked, in units of Δ", gt=0.0, le=1.0)
    search_when: float = key(0.8, "share of non-centred steps above which ν searches", gt=0.0, le=1.0)
    step_s: float = key(0.005, "interval of the centre steps", "s", ge=1e-5, le=1.0)
    envelope_s: float = key(0.04, "smoothing of the envelopes x̄1..x̄3", "s", ge=1e-4, le=10.0)
    lock_step: float = key(0.2, "share of non-centred steps below which the tracker may lock",
                           gt=0.0, le=1.0)
    power_share: float = key(0.25, "share of the input power the middle filter holds when locked",
                             gt=0.0, le=1.0)
    frequency_s: float = key(0.1, "memory of the line-frequency reading", "s", ge=1e-3, le=100.0)
    band_rel: float = key(0.2, "half-width of the reading band, fraction of ν", ge=0.01, le=1.0)
    acquire_s: float = key(0.1, "window of the spectrum that seeds ν after a restart (0: no seeding, "
                           "by the spectrum or by the reading band)", "s", ge=0.0, le=10.0)

    def check(self) -> None:
        if self.f_min_hz >= self.f_max_hz:
            raise SettingsError("f_max_hz", f"must exceed f_min_hz ({self.f_max_hz} <= {self.f_min_hz})")
        if self.f_init_hz is not None and not self.f_min_hz <= self.f_init_hz <= self.f_max_hz:
            raise SettingsError("f_init_hz", f"{self.f_init_hz} lies outside [{self.f_min_hz}, "
                                f"{self.f_max_hz}]")

    @property
    def f_start_hz(self) -> float:
        return self.f_init_hz if self.f_init_hz is not None else 0.5 * (self.f_min_hz + self.f_max_hz)
