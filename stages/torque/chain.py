"""The torque chain a ``[torque]`` rig table describes, as a list of stages.

Optional ``[torque]`` keys (defaults in brackets): ``output_rate_hz`` [1000],
``speed_min_rpm`` [1500], ``carrier_min_v`` [0.05], ``carrier_highpass_hz`` [4·f_max],
``vibration_rate_hz`` [10000], ``tooth_errors_gearbox_rad``/``tooth_errors_turbine_rad``
[none: no ``/torque/twist_tooth``]. Optional ``[torque.tracker]`` keys: see ``TRACKER_KEYS``
and ``stages.torque.tracker.FrequencyTracker`` for their defaults.
"""

from __future__ import annotations

import numpy as np

from pipeline.rig import RigError, TorqueRig
from pipeline.stage import Stage

from .combine import StiffnessTorque
from .phase import PhaseDifference
from .separate import Separate
from .tracker import FrequencyTracker

SENSORS = ("gearbox", "turbine")
TABLE_KEYS = ("tooth_errors_gearbox_rad", "tooth_errors_turbine_rad")
TRACKER_KEYS = ("delta_rel", "bandwidth_rel", "gain", "search_gain", "reacquire_gain", "search_when",
                "step_s", "envelope_s", "lock_step", "power_share", "frequency_s",
                "band_rel")


def _tooth_tables(r: TorqueRig) -> tuple[np.ndarray, np.ndarray] | None:
    """``[torque] tooth_errors_{gearbox,turbine}_rad`` (written by ``calibrate torque``), checked."""
    got = [r.extra.get(k) for k in TABLE_KEYS]
    if all(t is None for t in got):
        return None
    for k, t in zip(TABLE_KEYS, got):
        if (not isinstance(t, list) or len(t) != r.teeth
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in t)):
            raise RigError(f"torque.{k}: expected {r.teeth} numbers (one per tooth)")
    return tuple(np.asarray(t, dtype=np.float64) for t in got)


def build(torque_rig: TorqueRig) -> list[Stage]:
    """Separate and track each sensor, phase-difference the carriers, fuse into stiffness/torque."""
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
            **{k: float(tex[k]) for k in TRACKER_KEYS if k in tex}))
    stages.append(PhaseDifference("/torque/gearbox/carrier", "/torque/turbine/carrier",
                                  teeth=r.teeth, psi0=r.phase_offset_rad, output_rate_hz=out_rate,
                                  speed_min_rpm=float(ex.get("speed_min_rpm", 1500.0)),
                                  carrier_min_v=float(ex.get("carrier_min_v", 0.05)),
                                  tooth_tables=_tooth_tables(r)))
    (j1, j2), (i1, i2) = r.inertia_propellers, r.gear_ratios
    stages.append(StiffnessTorque("/torque/twist", "/torque/phase/flags",
                                  "/torque/tracker/gearbox/frequency", "/torque/tracker/gearbox/lock",
                                  "/torque/tracker/turbine/frequency", "/torque/tracker/turbine/lock",
                                  k_j=r.k_j,
                                  amplitude_ratio=r.inertia_turbine * (i1 ** 2 / j1 + i2 ** 2 / j2)))
    return stages
