"""Elastic turboprop transmission of seed 000 (eq. 2) and its two toothed-wheel speed sensors.

States: turbine-end angle and speed (α_T2, ω_T2) and the two propellers (α_Bk, ω_Bk); the
gearbox-end angle is α_T1 = i1·α_B1 + i2·α_B2 (eq. 2, differential gearbox). The shaft torque
M_s = c·δα + β·δα' with δα = α_T2 − α_T1 drives

    J_T·ω_T2' = M_T − M_s,     J_Bk·ω_Bk' = i_k·M_s − q_k·ω_Bk²   (quadratic propeller loads)

integrated with RK4 at the sensor rate. The sensor signals (eq. 15-16) are the carrier
U(ω)·sin(n·α + e(α)) with U proportional to speed and tooth-pitch errors e, plus the vibration
EMF (eq. 14) proportional to the torsional velocity of that shaft end, x̃_1 = −J_T·Σi²/J_B·x̃_2
(eq. 9), plus noise.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline import _numba_cache  # noqa: F401  (before numba compiles anything)

# state vector layout
A2, W2, AB1, WB1, AB2, WB2 = range(6)
# the outputs of integrate, rows of its (6, n) array
ANGLE1, ANGLE2, SPEED1, SPEED2, TWIST, TWIST_RATE = range(6)

#: the transmission's constants (eq. 2)
TRANSMISSION = np.dtype([
    ("beta", np.float64),   # shaft damping β, N·m·s/rad
    ("jt", np.float64),     # turbine inertia J_T, kg·m²
    ("jb1", np.float64),    # propeller inertias J_B1, J_B2, kg·m²
    ("jb2", np.float64),
    ("i1", np.float64),     # gear ratios i1, i2 of the differential gearbox
    ("i2", np.float64),
    ("q1", np.float64),     # quadratic load coefficients of the propellers, N·m·s²/rad²
    ("q2", np.float64),
])

#: one toothed-wheel sensor (eq. 15-16)
SENSOR = np.dtype([
    ("teeth", np.int64),          # n
    ("mount_phase", np.float64),  # where the sensor sits, in carrier radians
    ("gain", np.float64),         # carrier amplitude per unit speed, V/(rad/s)
    ("harmonic2", np.float64),    # the carrier's second harmonic, relative
    ("vib_gain", np.float64),     # the vibration EMF per unit torsional velocity, V/(rad/s)
])


@njit(cache=True)
def _derivs(s, m_turb, c, p, out):
    """d/dt of the state ``s`` (6,) under turbine torque ``m_turb`` and stiffness ``c``, with the
    TRANSMISSION record ``p``, into ``out`` (6,)."""
    a1 = p.i1 * s[AB1] + p.i2 * s[AB2]
    w1 = p.i1 * s[WB1] + p.i2 * s[WB2]
    ms = c * (s[A2] - a1) + p.beta * (s[W2] - w1)
    out[A2] = s[W2]
    out[W2] = (m_turb - ms) / p.jt
    out[AB1] = s[WB1]
    out[WB1] = (p.i1 * ms - p.q1 * s[WB1] * abs(s[WB1])) / p.jb1
    out[AB2] = s[WB2]
    out[WB2] = (p.i2 * ms - p.q2 * s[WB2] * abs(s[WB2])) / p.jb2


@njit(cache=True)
def integrate(state, m_turb, stiff, dt, p, out):
    """RK4 over len(m_turb) steps of ``dt`` (torque and stiffness held per step).

    ``state`` (6,) is updated in place; ``p`` is a TRANSMISSION record; per step ``out`` (6, n)
    receives the gearbox-end and turbine-end angles and speeds, the twist δα and its rate (rows
    ANGLE1 … TWIST_RATE; values at the step's start).
    """
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    tmp = np.empty(6)
    for n in range(len(m_turb)):
        s = state
        a1 = p.i1 * s[AB1] + p.i2 * s[AB2]
        w1 = p.i1 * s[WB1] + p.i2 * s[WB2]
        out[ANGLE1, n] = a1
        out[ANGLE2, n] = s[A2]
        out[SPEED1, n] = w1
        out[SPEED2, n] = s[W2]
        out[TWIST, n] = s[A2] - a1
        out[TWIST_RATE, n] = s[W2] - w1
        m, c = m_turb[n], stiff[n]
        _derivs(s, m, c, p, k1)
        for j in range(6):
            tmp[j] = s[j] + 0.5 * dt * k1[j]
        _derivs(tmp, m, c, p, k2)
        for j in range(6):
            tmp[j] = s[j] + 0.5 * dt * k2[j]
        _derivs(tmp, m, c, p, k3)
        for j in range(6):
            tmp[j] = s[j] + dt * k3[j]
        _derivs(tmp, m, c, p, k4)
        for j in range(6):
            s[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def sensor_signal(angle, speed, vib_velocity, noise, pitch_error, w):
    """Toothed-wheel sensor voltage (eq. 15-16), float32, of the SENSOR record ``w``.

    ``pitch_error`` (teeth,) is each tooth's carrier-phase error (rad), indexed by the tooth
    passing the sensor; between teeth it is interpolated linearly in wheel angle, so each zero
    crossing carries the error of the tooth that makes it. Carrier amplitude ``gain``·ω; the
    vibration EMF is ``vib_gain``·x̃ (eq. 14) with x̃ the torsional velocity of this shaft end.
    """
    out = np.empty(len(angle), dtype=np.float32)
    two_pi = 2.0 * np.pi
    teeth = w.teeth
    for k in range(len(angle)):
        ph = teeth * angle[k] + w.mount_phase  # the wheel relative to its sensor, in tooth pitches·2π
        tooth_pos = ph / two_pi
        j = np.floor(tooth_pos)
        frac = tooth_pos - j
        jj = int(j) % teeth
        e = (1.0 - frac) * pitch_error[jj] + frac * pitch_error[(jj + 1) % teeth]
        ph += e
        u = w.gain * speed[k]
        x = u * (np.sin(ph) + w.harmonic2 * np.sin(2.0 * ph + 0.7))
        out[k] = x + w.vib_gain * vib_velocity[k] + noise[k]
    return out


@njit(cache=True)
def first_order_lowpass(x, alpha, state):
    """y' = alpha·(x − y) per sample (colours the broadband ripple); ``state`` (1,) in place."""
    y = np.empty(len(x))
    v = state[0]
    for k in range(len(x)):
        v += alpha * (x[k] - v)
        y[k] = v
    state[0] = v
    return y
