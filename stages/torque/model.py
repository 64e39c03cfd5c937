"""The transmission's equations that the chain inverts (seed 000), each in one place.

The simulators use the same forward forms; tests check them against the seed's figures and an
independent integration of the transmission, so that a mistake here cannot hide in both.
"""

from __future__ import annotations

import math


def inertia_factor(inertia_turbine: float, inertia_propellers, gear_ratios) -> float:
    """k_J = 1/J_T + i1²/J_B1 + i2²/J_B2, 1/(kg·m²) (eq. 22)."""
    (j1, j2), (i1, i2) = inertia_propellers, gear_ratios
    return 1.0 / inertia_turbine + i1 * i1 / j1 + i2 * i2 / j2


def amplitude_ratio(inertia_turbine: float, inertia_propellers, gear_ratios) -> float:
    """x̃1/x̃2 = J_T·Σ i_k²/J_Bk: the gearbox-end to turbine-end vibration amplitudes (eq. 9)."""
    (j1, j2), (i1, i2) = inertia_propellers, gear_ratios
    return inertia_turbine * (i1 * i1 / j1 + i2 * i2 / j2)


def stiffness(frequency_hz, k_j: float):
    """c = ω̃²/k_J, N·m/rad, from the torsional frequency in Hz (eq. 22); arrays too."""
    return (2 * math.pi * frequency_hz) ** 2 / k_j


def frequency(stiffness_nm_rad, k_j: float):
    """ω̃/2π = √(c·k_J)/2π, Hz (eq. 22, forward); arrays too."""
    return (stiffness_nm_rad * k_j) ** 0.5 / (2 * math.pi)


def rig_inertia_factor(rig) -> float:
    """k_J of a ``[torque]`` section."""
    return inertia_factor(rig.inertia_turbine, rig.inertia_propellers, rig.gear_ratios)

