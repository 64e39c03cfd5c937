"""The torque chain a ``[torque]`` rig table describes, as a list of stages (settings: docs/rig.md)."""

from __future__ import annotations

from pipeline.rig import TorqueRig
from pipeline.stage import Stage

from .combine import StiffnessTorque
from .model import rig_amplitude_ratio, rig_inertia_factor
from .phase import PhaseDifference
from .separate import Separate
from .settings import PhaseSettings, SeparateSettings, TorqueOutput, TrackerSettings
from .tracker import FrequencyTracker

SENSORS = ("gearbox", "turbine")


def build(torque_rig: TorqueRig) -> list[Stage]:
    """Separate and track each sensor, phase-difference the carriers, fuse into stiffness/torque."""
    r = torque_rig
    tracker, out_rate = r.setting(TrackerSettings), r.setting(TorqueOutput).output_rate_hz
    stages: list[Stage] = []
    for name, raw in zip(SENSORS, (r.tach_gearbox, r.tach_turbine)):
        stages.append(Separate(raw, f"/torque/{name}/carrier", f"/torque/{name}/vibration",
                               r.setting(SeparateSettings), output_rate_hz=out_rate,
                               search_hz=(tracker.f_min_hz, tracker.f_max_hz)))
        stages.append(FrequencyTracker(f"/torque/{name}/vibration", f"/torque/tracker/{name}",
                                       tracker, output_rate_hz=out_rate))
    stages.append(PhaseDifference("/torque/gearbox/carrier", "/torque/turbine/carrier",
                                  r.setting(PhaseSettings), teeth=r.teeth, psi0=r.phase_offset_rad,
                                  output_rate_hz=out_rate))
    stages.append(StiffnessTorque("/torque/twist", "/torque/phase/flags",
                                  "/torque/tracker/gearbox/frequency", "/torque/tracker/gearbox/lock",
                                  "/torque/tracker/turbine/frequency", "/torque/tracker/turbine/lock",
                                  k_j=rig_inertia_factor(r), amplitude_ratio=rig_amplitude_ratio(r)))
    return stages
