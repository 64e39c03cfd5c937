"""The torque chain a ``[torque]`` rig table describes, as a list of stages.

Optional ``[torque]`` keys (defaults in brackets): ``output_rate_hz`` [1000],
``speed_min_rpm`` [1500], ``carrier_min_v`` [0.05], ``carrier_highpass_hz`` [4·f_max],
``vibration_rate_hz`` [10000]; ``[torque.tracker]``: ``delta_rel`` [0.06], ``bandwidth_rel``
[0.06], ``gain`` [0.15], ``step_s`` [0.005].
"""

from __future__ import annotations

from pipeline.rig import TorqueRig
from pipeline.stage import Stage

from .combine import StiffnessTorque
from .phase import PhaseDifference
from .separate import Separate
from .tracker import FrequencyTracker

SENSORS = ("gearbox", "turbine")


def build(torque_rig: TorqueRig) -> list[Stage]:
    r, tr = torque_rig, torque_rig.tracker
    ex, tex = r.extra, tr.extra
    out_rate = float(ex.get("output_rate_hz", 1000.0))
    band = (0.5 * tr.f_min_hz, 2.0 * tr.f_max_hz)
    stages: list[Stage] = []
    for name, raw in zip(SENSORS, (r.tach_gearbox, r.tach_turbine)):
        stages.append(Separate(raw, f"/torque/{name}/carrier", f"/torque/{name}/vibration",
                               carrier_highpass_hz=float(ex.get("carrier_highpass_hz", 4 * tr.f_max_hz)),
                               vibration_band_hz=band, output_rate_hz=out_rate,
                               vibration_rate_hz=float(ex.get("vibration_rate_hz", 10_000.0))))
        stages.append(FrequencyTracker(
            f"/torque/{name}/vibration", f"/torque/tracker/{name}", f_min_hz=tr.f_min_hz,
            f_max_hz=tr.f_max_hz, f_init_hz=tr.f_start_hz, output_rate_hz=out_rate,
            **{k: float(tex[k]) for k in ("delta_rel", "bandwidth_rel", "gain", "search_gain", "search_when", "step_s", "envelope_s", "lock_step", "power_share") if k in tex}))
    stages.append(PhaseDifference("/torque/gearbox/carrier", "/torque/turbine/carrier",
                                  teeth=r.teeth, psi0=r.phase_offset_rad, output_rate_hz=out_rate,
                                  speed_min_rpm=float(ex.get("speed_min_rpm", 1500.0)),
                                  carrier_min_v=float(ex.get("carrier_min_v", 0.05))))
    (j1, j2), (i1, i2) = r.inertia_propellers, r.gear_ratios
    stages.append(StiffnessTorque("/torque/twist", "/torque/phase/flags",
                                  "/torque/tracker/gearbox/nu", "/torque/tracker/gearbox/lock",
                                  "/torque/tracker/turbine/nu", "/torque/tracker/turbine/lock",
                                  k_j=r.k_j, amplitude_ratio=r.inertia_turbine * (i1 ** 2 / j1 + i2 ** 2 / j2)))
    return stages
