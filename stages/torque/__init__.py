"""The torque chain of seed 000: separate, phase-difference, track ω̃, stiffness and torque."""

from pipeline.chains import ChainSpec
from pipeline.rig import TorqueRig
from pipeline.settings import SettingsError

from .display import DISPLAY
from .model import rig_inertia_factor
from .settings import PhaseSettings, SeparateSettings, StiffnessSettings, TorqueOutput, TrackerSettings


def _build(section):
    from .chain import build
    return build(section)


def _calibrate(section, recording, options):
    from .calibrate import calibrate
    return calibrate(section, recording, options)


def _summary(stages) -> list[str]:
    """The share of valid torque of each reading (the replay's last lines)."""
    from .combine import StiffnessTorque
    out = []
    for st in stages:
        if isinstance(st, StiffnessTorque):
            share = f"{100 * st.valid_seen / st.outputs_seen:.1f} %" if st.outputs_seen else "none"
            out.append(f"torque: {share} of {st.outputs_seen} outputs valid ({st.outputs[1]})")
    return out


def _check(section: TorqueRig) -> None:
    ph = section.setting(PhaseSettings)
    for name in ("tooth_errors_gearbox_rad", "tooth_errors_turbine_rad"):
        table = getattr(ph, name)
        if table is not None and len(table) != section.teeth:
            raise SettingsError(name, f"expected {section.teeth} values (one per tooth), got {len(table)}")


CHAIN = ChainSpec(
    name="torque", table="torque",
    display=DISPLAY,
    settings={"": (TorqueRig, TorqueOutput, SeparateSettings, PhaseSettings),
              "tracker": (TrackerSettings,), "stiffness": (StiffnessSettings,)},
    build=_build,
    inputs=lambda r: [("torque.tach_gearbox", r.tach_gearbox), ("torque.tach_turbine", r.tach_turbine)],
    analog=lambda r: [r.tach_gearbox, r.tach_turbine],
    describe=lambda t: (f"torque: {t.tach_gearbox} + {t.tach_turbine}, {t.teeth} teeth, psi0 "
                        f"{t.phase_offset_rad:.4f} rad, k_J {rig_inertia_factor(t):.4g} 1/(kg m^2)"),
    check=_check,
    calibrate=_calibrate,
    summary=_summary,
    chunk_ms=1000.0)   # 2 × 100 kHz: 0.8 MB a chunk; its ~50 topics' Python a chunk weighs less
