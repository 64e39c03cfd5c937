"""Tuning keys of a probe's rig table (beyond the contract), with their defaults."""

from __future__ import annotations

from pipeline.rig import ProbeRig, RigError

DEFAULTS = {
    "detect_enter": 0.5,          # a blade starts 0.5 of the mean dip depth below the gap's maximum
    "detect_exit": 0.6,           # ... and ends 0.6 of the way back from its minimum to that maximum
    "fit_blade_fraction": 0.1,    # parabola half-width, fraction of the blade's width
    "fit_gap_fraction": 0.1,     # parabola half-width, fraction of the gap's length
    "opr_high_v": 3.0,            # once-per-revolution TTL: rising edge above, re-armed below low
    "opr_low_v": 2.0,
    "opr_blade0_pitches": 0.5,    # blade 0 passes this many pitches after the pulse
    "summary_revolutions": 10,
    "dip_shape_exponent": 0.0,    # p of the dip shape (1 + (z/w)²)^-p; 0: parabola fit only    # per-blade means over blocks of this many revolutions
}


def probe_param(probe: ProbeRig, key: str) -> float:
    """A tuning key from the probe's table, or its default; ``detect_min_dip_codes`` (to arm the
    detection): 1e-4·K."""
    if key == "detect_min_dip_codes":
        default = 1e-4 * probe.circuit_gain_codes
    else:
        default = DEFAULTS[key]
    v = probe.extra.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RigError(f"clearance.probe {probe.name}: {key}: expected a number, got {v!r}")
    return float(v)
