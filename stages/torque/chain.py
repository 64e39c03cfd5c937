"""The torque chain a ``[torque]`` rig table describes, as a list of stages (settings: docs/rig.md)."""

from __future__ import annotations

import numpy as np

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
    tr, sep, ph = r.setting(TrackerSettings), r.setting(SeparateSettings), r.setting(PhaseSettings)
    out_rate = r.setting(TorqueOutput).output_rate_hz
    band = (0.5 * tr.f_min_hz, 2.0 * tr.f_max_hz)
    hp = sep.carrier_highpass_hz if sep.carrier_highpass_hz is not None else 4 * tr.f_max_hz
    tuning = {k: getattr(tr, k) for k in (
        "delta_rel", "bandwidth_rel", "gain", "search_gain", "reacquire_gain", "search_when", "step_s",
        "envelope_s", "lock_step", "power_share", "frequency_s", "band_rel")}
    stages: list[Stage] = []
    for name, raw in zip(SENSORS, (r.tach_gearbox, r.tach_turbine)):
        stages.append(Separate(raw, f"/torque/{name}/carrier", f"/torque/{name}/vibration",
                               carrier_highpass_hz=hp, vibration_band_hz=band, output_rate_hz=out_rate,
                               vibration_rate_hz=sep.vibration_rate_hz))
        stages.append(FrequencyTracker(
            f"/torque/{name}/vibration", f"/torque/tracker/{name}", f_min_hz=tr.f_min_hz,
            f_max_hz=tr.f_max_hz, f_init_hz=tr.f_start_hz, output_rate_hz=out_rate, **tuning))
    tables = None
    if ph.tooth_errors_gearbox_rad is not None:
        tables = (np.asarray(ph.tooth_errors_gearbox_rad), np.asarray(ph.tooth_errors_turbine_rad))
    stages.append(PhaseDifference("/torque/gearbox/carrier", "/torque/turbine/carrier",
                                  teeth=r.teeth, psi0=r.phase_offset_rad, output_rate_hz=out_rate,
                                  speed_min_rpm=ph.speed_min_rpm, carrier_min_v=ph.carrier_min_v,
                                  tooth_tables=tables))
    stages.append(StiffnessTorque("/torque/twist", "/torque/phase/flags",
                                  "/torque/tracker/gearbox/frequency", "/torque/tracker/gearbox/lock",
                                  "/torque/tracker/turbine/frequency", "/torque/tracker/turbine/lock",
                                  k_j=rig_inertia_factor(r), amplitude_ratio=rig_amplitude_ratio(r)))
    return stages
