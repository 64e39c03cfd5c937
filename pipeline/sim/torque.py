"""Torque bench simulator: a scenario (small TOML) in, a recording with its truth out.

The same scenario and seed give the same file bit for bit (all randomness comes from one
``numpy`` generator drawn in fixed blocks). Topics: ``/tach1/raw`` (gearbox end, α_T1) and
``/tach2/raw`` (turbine end, α_T2) as f32 volts at ``sample_rate_hz``; truth at
``truth_rate_hz``: ``/truth/twist`` (rad), ``/truth/frequency`` (Hz, undamped natural torsional
frequency sqrt(c·k_J)/2π, eq. 22), ``/truth/stiffness`` (N*m/rad), ``/truth/torque`` (elastic shaft
torque c·δα, N*m, eq. 17) and ``/truth/speed`` (gearbox-end shaft speed, rad/s).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.chunk import Chunk
from pipeline.errors import UserError
from pipeline.mcap_sink import McapSink
from pipeline.rig import dump_rig
from pipeline.settings import settings_record
from stages.torque.model import amplitude_ratio, inertia_factor, stiffness  # the forward forms (eq. 9, 22)

from . import libm
from .torque_families import is_family, realise
from .torque_physics import SENSOR, TRANSMISSION, _derivs, first_order_lowpass, integrate, sensor_signal

BLOCK_S = 0.5  # seconds of recording integrated and written at a time


@dataclass
class TorqueScenario:
    """Every knob of a simulated torque bench run (TOML keys of the same names)."""

    seed: int = 0
    duration_s: float = 3.0
    sample_rate_hz: float = 100_000.0
    truth_rate_hz: float = 2_000.0
    # shaft and transmission
    teeth: int = 40
    inertia_turbine: float = 1.8
    inertia_propellers: tuple[float, float] = (150.0, 140.0)
    gear_ratios: tuple[float, float] = (5.5, 5.5)
    natural_frequency_hz: float = 120.0
    damping_ratio: float = 0.02
    speed_rpm: float = 10_000.0
    design_torque_nm: float = 10_000.0
    torque_nm: list = field(default_factory=lambda: [[0.0, 10_000.0]])
    stiffness_factor: list = field(default_factory=lambda: [[0.0, 1.0]])
    ripple_nm: float = 50.0
    ripple_bandwidth_hz: float = 1_000.0
    ripple_modulation: float = 0.9
    ripple_modulation_hz: float = 0.7
    # sensors
    gain_v_per_rad_s: float = 0.002
    gain_mismatch: float = 0.1
    harmonic2: float = 0.1
    pitch_error_rad: float = 0.03
    wheel_seed: int | None = None  # the wheels' pitch errors (None: from ``seed``); same bench = same wheels
    vibration_v_per_rad_s: float = 3.0
    noise_v: float = 0.005
    mount_phase_rad: float = 0.5
    # rig file written into the recording
    rig_phase_offset_rad: float | None = None  # None: the true ψ0 (= mount_phase_rad)
    f_min_hz: float = 60.0
    f_max_hz: float = 200.0
    f_init_hz: float | None = None

    @property
    def k_j(self) -> float:
        """k_J = 1/J_T + Σ i_k²/J_Bk (eq. 22)."""
        return inertia_factor(self.inertia_turbine, self.inertia_propellers, self.gear_ratios)

    @property
    def stiffness0(self) -> float:
        """c0 from the natural frequency: ω̃² = c·k_J (eq. 22)."""
        return stiffness(self.natural_frequency_hz, self.k_j)

    def rig_dict(self) -> dict:
        psi0 = self.mount_phase_rad if self.rig_phase_offset_rad is None else self.rig_phase_offset_rad
        tracker = {"f_min_hz": self.f_min_hz, "f_max_hz": self.f_max_hz}
        if self.f_init_hz is not None:
            tracker["f_init_hz"] = self.f_init_hz
        return {"torque": {
            "tach_gearbox": "/tach1/raw", "tach_turbine": "/tach2/raw", "teeth": self.teeth,
            "phase_offset_rad": float(math.remainder(psi0, 2 * math.pi)),
            "inertia_turbine": self.inertia_turbine,
            "inertia_propellers": list(self.inertia_propellers),
            "gear_ratios": list(self.gear_ratios), "tracker": tracker}}


def load_scenario(path: str | Path, **overrides) -> TorqueScenario:
    """Read a scenario TOML; ``overrides`` (e.g. seed, duration_s) win over the file. A family
    (``torque_families.py``) gives its realisation ``seed``."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise UserError(f"{p}: cannot read scenario: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{p}: not valid TOML: {e}") from None
    over = {k: v for k, v in overrides.items() if v is not None}
    if is_family(raw):  # a family: the seed picks the realisation
        raw = realise(raw, over.pop("seed", raw.get("seed", 0)), feasible)
    return scenario_from_dict(raw | over, str(p))


def scenario_from_dict(raw: dict, source: str = "scenario") -> TorqueScenario:
    known = TorqueScenario.__dataclass_fields__
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise UserError(f"{source}: unknown scenario keys {unknown}")
    s = TorqueScenario(**raw)
    for name in ("inertia_propellers", "gear_ratios"):
        setattr(s, name, tuple(float(v) for v in getattr(s, name)))
    if s.duration_s <= 0 or s.sample_rate_hz <= 0:
        raise UserError(f"{source}: duration_s and sample_rate_hz must be positive")
    if not float(s.sample_rate_hz / s.truth_rate_hz).is_integer():
        raise UserError(f"{source}: truth_rate_hz must divide sample_rate_hz")
    return s


def feasible(raw: dict) -> bool:
    """Whether a scenario dict can be simulated: its damping exceeds the propeller loads' own."""
    s = scenario_from_dict(dict(raw))
    (i1, i2) = s.gear_ratios
    wb0 = s.speed_rpm * 2 * math.pi / 60 / (i1 + i2)
    q1, q2 = (i * s.design_torque_nm / wb0 ** 2 for i in (i1, i2))
    return s.damping_ratio > modal_damping(s, 0.0, q1, q2, wb0)


def family_scenario(path: str | Path, seed: int) -> TorqueScenario:
    """Realisation ``seed`` of a family file (``recordings/scenarios/torque_family_*.toml``)."""
    return load_scenario(path, seed=seed)


def _profile(points: list, t: np.ndarray) -> np.ndarray:
    """Piecewise-linear profile of [[time_s, value], ...] (held outside the points)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return np.interp(t, pts[:, 0], pts[:, 1])


def transmission(s: TorqueScenario, beta: float, q1: float, q2: float) -> np.void:
    """The scenario's TRANSMISSION record with shaft damping ``beta`` and loads ``q1``, ``q2``."""
    (jb1, jb2), (i1, i2) = s.inertia_propellers, s.gear_ratios
    return settings_record(TRANSMISSION, beta=beta, jt=s.inertia_turbine, jb1=jb1, jb2=jb2,
                           i1=i1, i2=i2, q1=q1, q2=q2)


def modal_damping(s: TorqueScenario, beta: float, q1: float, q2: float, wb0: float) -> float:
    """Damping ratio of the torsional mode, linearised at the design point (loads included)."""
    i1, i2 = s.gear_ratios
    m, c = s.design_torque_nm, s.stiffness0
    x0 = np.array([m / c, (i1 + i2) * wb0, 0.0, wb0, 0.0, wb0])
    f0, f1, jac = np.zeros(6), np.zeros(6), np.zeros((6, 6))
    args = (m, c, transmission(s, beta, q1, q2))
    _derivs(x0, *args, f0)
    for j in range(6):
        h = 1e-6 * max(1.0, abs(x0[j]))
        x = x0.copy()
        x[j] += h
        _derivs(x, *args, f1)
        jac[:, j] = (f1 - f0) / h
    ev = np.linalg.eigvals(jac)
    mode = ev[np.argmax(np.abs(ev.imag))]
    return float(-mode.real / abs(mode))


def shaft_damping(s: TorqueScenario, q1: float, q2: float, wb0: float) -> float:
    """β such that the torsional mode's damping ratio is ``damping_ratio``.

    The quadratic propeller loads damp the mode too (through the gearbox end); the shaft supplies
    the rest: 2·ζ_shaft·ω̃ = β·k_J (eq. 11).
    """
    zeta_loads = modal_damping(s, 0.0, q1, q2, wb0)
    if s.damping_ratio <= zeta_loads:
        raise UserError(f"damping_ratio {s.damping_ratio} is below the propellers' own damping "
                        f"of the torsional mode ({zeta_loads:.4f})")
    return 2.0 * (s.damping_ratio - zeta_loads) * 2 * math.pi * s.natural_frequency_hz / s.k_j


def simulate(s: TorqueScenario, out: str | Path) -> None:
    """Integrate the scenario and write the recording (sensors, truth, ``rig.toml``)."""
    rng = np.random.default_rng(s.seed)
    fs, n_total = s.sample_rate_hz, int(round(s.duration_s * s.sample_rate_hz))
    i1, i2 = s.gear_ratios
    c0, k_j, jt = s.stiffness0, s.k_j, s.inertia_turbine
    js = amplitude_ratio(jt, s.inertia_propellers, s.gear_ratios)  # eq. 9: x̃1 = −js·x̃2
    w0 = s.speed_rpm * 2 * math.pi / 60.0
    wb0 = w0 / (i1 + i2)
    q1, q2 = i1 * s.design_torque_nm / wb0 ** 2, i2 * s.design_torque_nm / wb0 ** 2
    beta = shaft_damping(s, q1, q2, wb0)
    shaft = transmission(s, beta, q1, q2)
    g = s.gain_v_per_rad_s
    gearbox, turbine = (settings_record(SENSOR, teeth=s.teeth, mount_phase=mount, gain=gain,
                                        harmonic2=s.harmonic2, vib_gain=s.vibration_v_per_rad_s)
                        for mount, gain in ((0.0, g), (s.mount_phase_rad, g * (1 + s.gain_mismatch))))
    m_start = float(_profile(s.torque_nm, np.zeros(1))[0])
    f_start = float(_profile(s.stiffness_factor, np.zeros(1))[0])
    state = np.array([m_start / (c0 * f_start), w0, 0.0, wb0, 0.0, wb0])
    wheels = rng if s.wheel_seed is None else np.random.default_rng(s.wheel_seed)
    pitch = [wheels.standard_normal(s.teeth) * s.pitch_error_rad for _ in range(2)]
    pitch = [p - p.mean() for p in pitch]
    mod_phase = rng.uniform(0, 2 * math.pi)
    lp_state = np.zeros(1)
    alpha = 1.0 - math.exp(-2 * math.pi * s.ripple_bandwidth_hz / fs)
    ripple_scale = s.ripple_nm * math.sqrt((2 - alpha) / alpha)  # unit-RMS after the low-pass
    decim = int(round(fs / s.truth_rate_hz))
    block = decim * max(1, round(BLOCK_S * fs / decim))
    rig_text = dump_rig(s.rig_dict())
    with McapSink(out, rig_text=rig_text, command="rotorscope simulate torque",
                  compression="zstd", max_span_s=(block - 0.5) / fs) as sink:
        for lo in range(0, n_total, block):  # one message per topic and block: in time order
            n = min(block, n_total - lo)
            idx = np.arange(lo, lo + n)
            t = idx / fs
            ripple = first_order_lowpass(rng.standard_normal(n), alpha, lp_state) * ripple_scale
            depth = s.ripple_modulation * 0.5 * (1 - libm.cos(2 * math.pi * s.ripple_modulation_hz * t
                                                            + mod_phase))
            m_turb = _profile(s.torque_nm, t) + ripple * (1.0 - depth)
            stiff = c0 * _profile(s.stiffness_factor, t)
            motion = np.empty((6, n))
            integrate(state, m_turb, stiff, 1.0 / fs, shaft, motion)
            a1, a2, w1, w2, tw, twr = motion
            noise = rng.standard_normal((2, n)) * s.noise_v
            x_turb = twr / (1.0 + js)  # torsional velocity of each end (eq. 5, 9)
            x_gear = -js * x_turb
            u1 = sensor_signal(a1, w1, x_gear, noise[0], pitch[0], gearbox)
            u2 = sensor_signal(a2, w2, x_turb, noise[1], pitch[1], turbine)
            sink.write(Chunk("/tach1/raw", lo, fs, u1, "V"))
            sink.write(Chunk("/tach2/raw", lo, fs, u2, "V"))
            pick = (idx % decim) == 0
            start = -(-lo // decim)
            c = stiff[pick]
            truth = {"/truth/twist": (tw[pick], "rad"),
                     "/truth/frequency": (np.sqrt(c * k_j) / (2 * math.pi), "Hz"),
                     "/truth/stiffness": (c, "N*m/rad"),
                     "/truth/torque": (c * tw[pick], "N*m"),
                     "/truth/speed": (w1[pick], "rad/s")}
            for topic, (x, unit) in truth.items():
                sink.write(Chunk(topic, start, s.truth_rate_hz, x, unit))
