"""The torque chain a ``[torque]`` rig table describes, as a list of stages (settings: docs/rig.md)."""

from __future__ import annotations

from pipeline.rig import TorqueRig
from pipeline.stage import Stage

from .combine import StiffnessTorque
from .model import rig_inertia_factor
from .phase import PhaseDifference
from .separate import Separate
from .settings import PhaseSettings, SeparateSettings, StiffnessSettings, TorqueOutput, TrackerSettings
from .stiffness import StiffnessTracker
from .tracker import FrequencyTracker
from .twist import TwistSmoother

SENSORS = ("gearbox", "turbine")
CAUSAL = "/torque/causal"


def build(torque_rig: TorqueRig) -> list[Stage]:
    """Separate and track each sensor, phase-difference the carriers and track the phase route,
    fuse the routes into the stiffness, twist and torque: the smoothed reading on /torque/*
    and the causal one on /torque/causal/*, or (``reading = "causal"``) the causal one alone."""
    r = torque_rig
    tracker, out = r.setting(TrackerSettings), r.setting(TorqueOutput)
    out_rate, smooth = out.output_rate_hz, out.reading == "smoothed"
    causal = CAUSAL if smooth else "/torque"
    search = (tracker.f_min_hz, tracker.f_max_hz)
    stages: list[Stage] = []
    for name, raw in zip(SENSORS, (r.tach_gearbox, r.tach_turbine)):
        stages.append(Separate(raw, f"/torque/{name}/carrier", f"/torque/{name}/vibration",
                               r.setting(SeparateSettings), output_rate_hz=out_rate, search_hz=search))
        stages.append(FrequencyTracker(f"/torque/{name}/vibration", f"/torque/tracker/{name}",
                                       tracker, output_rate_hz=out_rate))
    phase = r.setting(PhaseSettings)
    stages.append(PhaseDifference("/torque/gearbox/carrier", "/torque/turbine/carrier", phase,
                                  teeth=r.teeth, psi0=r.phase_offset_rad, output_rate_hz=out_rate,
                                  search_hz=search, grid_hz=r.setting(SeparateSettings).vibration_rate_hz,
                                  twist=f"{causal}/twist"))
    stages.append(FrequencyTracker("/torque/phase/vibration", "/torque/tracker/phase", tracker,
                                   output_rate_hz=out_rate))
    stages.append(StiffnessTracker("/torque/tracker", r.setting(StiffnessSettings), k_j=rig_inertia_factor(r),
                                   reading_s=tracker.frequency_s, smooth=smooth, causal=causal))
    readings = [causal]
    if smooth:
        stages.append(TwistSmoother("/torque/phase/teeth", "/torque/phase/vibration",
                                    tuple(f"/torque/{name}/vibration" for name in SENSORS), "/torque/twist",
                                    output_rate_hz=out_rate, search_hz=search,
                                    cutoff_hz=phase.twist_band_hz or tracker.f_max_hz))
        readings.append("/torque")
    for pre in readings:
        stages.append(StiffnessTorque(f"{pre}/twist", "/torque/phase/flags", f"{pre}/stiffness",
                                      f"{pre}/lock", torque=f"{pre}/torque", valid=f"{pre}/valid"))
    return stages
