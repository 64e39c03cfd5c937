"""Blade tip clearance bench simulator: an eddy-current probe over a bladed rotor, with truth.

A rotor of ``blades`` blades (pitch ``pitch_mm``, blades off their nominal angular positions by
``pitch_error_mm``, per-blade clearance offsets) turns at a speed ramping from ``rpm_start`` to
``rpm_end``; the nominal clearance closes
from ``clearance_start_mm`` towards ``clearance_end_mm`` (time constant ``closing_tau_s``) and the
sensor temperature term ``a`` moves smoothly from ``a_start`` to ``a_end``. Every sample sums the
inductance drop of every blade (:mod:`.eddy_sensor`), goes through the exact circuit transfer
(seed 001, eq. 5/7), gets Gaussian noise and is rounded to an integer code of ``bits`` bits.

The recording holds ``/<probe>/code`` (int32), optionally ``/opr/raw`` (V, a TTL pulse rising
``opr_phase_pitches`` before blade 0's nominal position, drawn at random unless given) and the
truth (blade 0 is the first blade after the pulse, in arrival order; DESIGN.md's convention): ``/truth/<probe>/passages`` (BladePassages: blade, revolution,
clearance at the instant the blade centre passes the sensor, on the code's sample grid) and
``/truth/<probe>/temperature`` (``a`` at 1 kHz). The attached rig carries calibration curves
computed from the same geometry at nominal temperature.

``kind = "calibration"`` makes a calibration recording instead: the blades step through
``setpoints_mm`` at nominal temperature, the set-point travelling as ``/calibration/clearance_mm``
(NaN while the device moves); its rig has no calibration table. With ``fragment_blades`` > 0 only
that many neighbouring blades carry a tip: the seed's calibration device, a rotor fragment of at
least three blades, whose waveform shows the single blade's field along the rim.

A scenario is a small TOML file of these keys (:class:`ClearanceScenario`); the same scenario and
seed give the same recording bit for bit.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ..chunk import EventChunk
from ..errors import UserError
from ..rig import dump_rig
from stages.clearance.response import reading_kernel, shift_kernel

from . import libm
from .eddy_sensor import EddySensor, rotor_inductance

CAL_GRID_MM = np.round(np.arange(0.3, 3.0001, 0.05), 4)
RESPONSE_GRID_MM = np.round(np.arange(0.3, 3.0001, 0.1), 4)  # clearances of the model's response
DERIVATIVE_MM = 1e-4  # step of the numerical clearance derivative of the field
TRUTH_TEMP_RATE_HZ = 1000.0
SETPOINT_RATE_HZ = 1000.0
TEST_ROTORS = Path(__file__).resolve().parents[2] / "recordings" / "scenarios" / "clearance_test_rotors.toml"
BROKEN_MM = 50.0   # a blade without its tip: out of the sensor's reach
OFFSET_DISTRIBUTIONS = ("normal", "uniform")


@dataclass
class ClearanceScenario:
    """Everything that defines one simulated recording (keys of the scenario TOML)."""

    kind: str = "bench"                 # "bench" or "calibration"
    seed: int = 1
    duration_s: float = 0.3
    rate_hz: float = 1_000_000.0
    t0_ns: int = 0
    probe: str = "ecs1"
    blades: int = 60
    pitch_mm: float = 18.0
    pitch_error_mm: float = 0.03        # std of the blades' angular position errors, mm at the tip
    rpm_start: float = 12000.0
    rpm_end: float = 12000.0
    clearance_start_mm: float = 1.5
    clearance_end_mm: float = 1.2
    closing_tau_s: float = 0.2
    blade_offset_mm: float = 0.04       # per-blade clearance offsets: their std, or half their range
    offset_distribution: str = "normal"  # of the offsets: "normal" or "uniform" (±blade_offset_mm)
    opr_phase_pitches: float = -1.0     # the pulse rises this many pitches before blade 0; < 0: random
    broken_blades: list = field(default_factory=list)  # blades without a tip (no dip, no truth)
    a_start: float = 0.0
    a_end: float = 0.05
    noise_codes: float = 3.0
    bits: int = 16
    opr: bool = True
    axial_shift_mm: float = 0.0
    blade_temp_rise_k: float = 0.0
    gaps_s: list = field(default_factory=list)   # [[start_s, length_s], ...] of lost data
    setpoints_mm: list = field(default_factory=lambda: [float(x) for x in np.round(np.arange(0.3, 3.0001, 0.1), 3)])
    dwell_s: float = 0.02               # calibration: time per set-point (first fifth: moving)
    fragment_blades: int = 0            # calibration: only blades 0 .. this - 1 have tips (0: all)
    sensor: dict = field(default_factory=dict)   # EddySensor overrides

    @classmethod
    def from_toml(cls, path: str | Path) -> "ClearanceScenario":
        try:
            raw = tomllib.loads(Path(path).read_text())
        except OSError as e:
            raise UserError(f"{path}: cannot read scenario: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise UserError(f"{path}: not valid TOML: {e}") from None
        return cls.from_dict(raw, str(path))

    @classmethod
    def from_dict(cls, raw: dict, source: str = "scenario") -> "ClearanceScenario":
        names = {f.name for f in fields(cls)}
        bad = sorted(set(raw) - names)
        if bad:
            raise UserError(f"{source}: unknown scenario keys {bad}")
        s = cls(**raw)
        if s.kind not in ("bench", "calibration"):
            raise UserError(f"{source}: kind must be 'bench' or 'calibration', got {s.kind!r}")
        if s.offset_distribution not in OFFSET_DISTRIBUTIONS:
            raise UserError(f"{source}: offset_distribution must be one of {OFFSET_DISTRIBUTIONS}")
        for f in fields(cls):
            v = getattr(s, f.name)
            want = {"int": int, "float": (int, float), "bool": bool, "str": str,
                    "list": list, "dict": dict}[f.type]
            if isinstance(v, bool) != (f.type == "bool") or not isinstance(v, want):
                raise UserError(f"{source}: {f.name}: expected {f.type}, got {v!r}")
        if s.blades < 2 or s.rate_hz <= 0 or s.duration_s <= 0 or not 8 <= s.bits <= 24:
            raise UserError(f"{source}: needs blades >= 2, positive rate and duration, 8-24 bits")
        if not (s.opr_phase_pitches < 1.0 and 0 <= s.fragment_blades <= s.blades):
            raise UserError(f"{source}: needs opr_phase_pitches < 1 and 0 <= fragment_blades <= blades")
        try:
            EddySensor.from_dict(s.sensor)
        except (TypeError, ValueError) as e:
            raise UserError(f"{source}: [sensor]: {e}") from None
        return s

    def to_toml(self) -> str:
        return dump_rig(asdict(self))

    @property
    def eddy(self) -> EddySensor:
        return EddySensor.from_dict(self.sensor)

    @property
    def radius_mm(self) -> float:
        return self.blades * self.pitch_mm / (2 * math.pi)


@dataclass
class Rotor:
    """The drawn rotor: blade angles (rad, blade b passes after b-1), clearance offsets (mm), the
    rotor angle at t = 0 and the angle at which the once-per-revolution pulse rises (rad)."""

    theta: np.ndarray
    offsets_mm: np.ndarray
    phi0: float
    pulse: float

    def first_after_pulse(self) -> int:
        """The blade that passes first after the pulse (blade 0 of the truth's numbering)."""
        return int(np.argmin((-self.theta - self.pulse) % (2 * np.pi)))


def draw_rotor(s: ClearanceScenario) -> Rotor:
    rng = np.random.default_rng([s.seed, 1])
    b = np.arange(s.blades)
    theta = -2 * np.pi * b / s.blades + rng.normal(0, s.pitch_error_mm, s.blades) / s.radius_mm
    if s.kind != "bench":
        offsets = np.zeros(s.blades)
    elif s.offset_distribution == "uniform":
        offsets = rng.uniform(-s.blade_offset_mm, s.blade_offset_mm, s.blades)
    else:
        offsets = rng.normal(0, s.blade_offset_mm, s.blades)
    offsets[np.asarray(s.broken_blades, dtype=np.int64)] = BROKEN_MM
    if s.kind == "calibration" and s.fragment_blades:
        offsets[s.fragment_blades:] = BROKEN_MM
    phi0 = float(rng.uniform(0, 2 * np.pi))
    psi = s.opr_phase_pitches if s.opr_phase_pitches >= 0 else float(rng.uniform(0, 1))
    return Rotor(theta, offsets, phi0, -psi * 2 * np.pi / s.blades)


def _speed(s: ClearanceScenario):
    f0 = s.rpm_start / 60.0
    fdot = (s.rpm_end - s.rpm_start) / 60.0 / s.duration_s
    return f0, fdot


def rotor_angle(s: ClearanceScenario, rotor: Rotor, t: np.ndarray) -> np.ndarray:
    f0, fdot = _speed(s)
    return rotor.phi0 + 2 * np.pi * (f0 * t + 0.5 * fdot * t * t)


def nominal_clearance(s: ClearanceScenario, t: np.ndarray) -> np.ndarray:
    """The rotor's nominal clearance (mm): the closing transient, or the calibration set-points."""
    t = np.asarray(t, float)
    if s.kind == "bench":
        return s.clearance_end_mm + (s.clearance_start_mm - s.clearance_end_mm) * libm.exp(-t / s.closing_tau_s)
    sp = np.asarray(s.setpoints_mm, float)
    k = np.clip((t // s.dwell_s).astype(np.int64), 0, len(sp) - 1)
    prev = sp[np.maximum(k - 1, 0)]
    move = np.clip((t - k * s.dwell_s) / (0.2 * s.dwell_s), 0.0, 1.0)
    return prev + (sp[k] - prev) * move


def setpoint(s: ClearanceScenario, t: np.ndarray) -> np.ndarray:
    """The calibration device's set-point (NaN while it moves)."""
    sp = np.asarray(s.setpoints_mm, float)
    k = np.clip((t // s.dwell_s).astype(np.int64), 0, len(sp) - 1)
    moving = (t - k * s.dwell_s) < 0.2 * s.dwell_s
    return np.where(moving & (k > 0), np.nan, sp[k])


def sensor_temperature(s: ClearanceScenario, t: np.ndarray) -> np.ndarray:
    """``a`` = ΔL_Θ/L0: a raised-cosine move from a_start to a_end over the recording."""
    if s.kind == "calibration":
        return np.full(len(t), s.a_start)
    u = np.clip(np.asarray(t, float) / s.duration_s, 0.0, 1.0)
    return s.a_start + (s.a_end - s.a_start) * 0.5 * (1 - libm.cos(np.pi * u))


def passages(s: ClearanceScenario, rotor: Rotor) -> dict[str, np.ndarray]:
    """Exact passage times of every blade centre under the sensor, with blade, revolution, clearance."""
    f0, fdot = _speed(s)
    n = s.blades
    phi_end = float(rotor_angle(s, rotor, np.array([s.duration_s]))[0])
    rows_t, rows_b, rows_m = [], [], []
    for b in range(n):
        th = rotor.theta[b]
        m = np.arange(math.ceil((rotor.phi0 + th) / (2 * np.pi)), math.floor((phi_end + th) / (2 * np.pi)) + 1)
        c = (2 * np.pi * m - th - rotor.phi0) / (2 * np.pi)
        t = c / f0 if fdot == 0 else (-f0 + np.sqrt(f0 * f0 + 2 * fdot * c)) / fdot
        rows_t.append(t), rows_b.append(np.full(len(m), b)), rows_m.append(2 * np.pi * m - th)
    t, blade, phi = (np.concatenate(r) for r in (rows_t, rows_b, rows_m))
    order = np.argsort(t, kind="stable")
    t, blade, phi = t[order], blade[order], phi[order]
    # revolution k begins at the k-th pulse (0: the first after t = 0)
    two_pi = 2 * np.pi
    rev = np.floor((phi - rotor.pulse) / two_pi) - (np.floor((rotor.phi0 - rotor.pulse) / two_pi) + 1)
    clearance = nominal_clearance(s, t) + rotor.offsets_mm[blade]
    index = np.round(t * s.rate_hz).astype(np.int64)
    keep = (index >= 0) & (index < round(s.duration_s * s.rate_hz)) & (rotor.offsets_mm[blade] < BROKEN_MM)
    label = (blade - rotor.first_after_pulse()) % n   # blade 0: the first after the pulse
    return {"index": index[keep], "blade": label[keep].astype(np.int32),
            "revolution": rev[keep].astype(np.int64), "clearance_mm": clearance[keep], "t_s": t[keep]}


def calibration_curves(s: ClearanceScenario) -> dict[str, list[float]]:
    """C_I and C_II of the rotor at nominal temperature (a = 0), all blades at each clearance."""
    e = s.eddy
    y = CAL_GRID_MM
    ci = e.code(0.0, e.rotor_l(y, s.pitch_mm, s.blades, "I"))
    cii = e.code(0.0, e.rotor_l(y, s.pitch_mm, s.blades, "II"))
    return {"clearance_mm": [float(v) for v in y], "code_blade": [round(float(v), 3) for v in ci],
            "code_gap": [round(float(v), 3) for v in cii]}


def model_response(s: ClearanceScenario) -> dict:
    """The ``[response]`` table of the rotor from the sensor model (:mod:`stages.clearance.response`):
    the reading kernel of the field's clearance derivative and the shift kernel of its slope along
    the rim, at each clearance (numerical derivatives of :meth:`EddySensor.coupling`)."""
    e, h, p = s.eddy, DERIVATIVE_MM, s.pitch_mm
    ys = RESPONSE_GRID_MM
    rows = [reading_kernel(lambda d, y=y: e.coupling(d * p, y + h) - e.coupling(d * p, y - h), s.blades)
            for y in ys]
    taps = max(len(r) for r in rows)
    total = e.rotor_l(ys, p, s.blades, "I") - e.rotor_l(ys, p, s.blades, "II")
    shift = [shift_kernel(lambda d, y=y: (e.coupling(d * p + h, y) - e.coupling(d * p - h, y)) * p / (2 * h),
                          t, s.blades, taps) for y, t in zip(ys, total)]
    return {"clearance_mm": [float(y) for y in ys], "taps": taps,
            "kernel": [round(float(v), 9) for r in rows for v in np.pad(r, (0, taps - len(r)))],
            "shift": [round(float(v), 9) for r in shift for v in r]}


def rig_dict(s: ClearanceScenario) -> dict:
    e = s.eddy
    probe = {"name": s.probe, "topic": f"/{s.probe}/code", "blades": s.blades,
             "circuit_gain_codes": e.gain_codes, "ld_over_l0": e.ld_over_l0}
    if s.opr:
        probe["opr_topic"] = "/opr/raw"
    if s.kind == "bench":  # what a calibration rig gives: curves, response and dip shape (seed 001)
        if e.field == "lorentz":
            probe["dip_shape_exponent"] = round(e.tail_exponent, 4)
        probe["calibration"] = calibration_curves(s)
        probe["response"] = model_response(s)
    return {"clearance": {"probe": [probe]}}


@dataclass
class Simulated:
    """One simulated recording in memory: signals, truth, rig."""

    scenario: ClearanceScenario
    code: np.ndarray
    opr: np.ndarray | None
    truth: dict[str, np.ndarray]
    temperature: np.ndarray
    setpoint: np.ndarray | None
    rig_text: str
    keep: np.ndarray       # False on samples lost in gaps


def simulate(s: ClearanceScenario) -> Simulated:
    rotor = draw_rotor(s)
    n = int(round(s.duration_s * s.rate_hz))
    t = np.arange(n) / s.rate_hz
    phi = rotor_angle(s, rotor, t)
    y = nominal_clearance(s, t)
    a = sensor_temperature(s, t)
    e = s.eddy
    factor = np.full(n, e.blade_factor(s.blade_temp_rise_k, s.axial_shift_mm))
    tip = rotor.offsets_mm < BROKEN_MM   # blades without a tip add nothing
    l = rotor_inductance(phi, y, rotor.offsets_mm[tip], rotor.theta[tip], s.radius_mm, e.shape(), factor)
    rng = np.random.default_rng([s.seed, 2])
    c = e.code(a, l) + rng.normal(0.0, s.noise_codes, n)
    lim = 2 ** (s.bits - 1)
    code = np.clip(np.round(c), -lim, lim - 1).astype(np.int32)
    opr = None
    if s.opr:
        width = 0.25 * 2 * np.pi / s.blades
        high = ((phi - rotor.pulse) % (2 * np.pi)) < width
        v = np.where(high, 4.9, 0.1) + rng.normal(0.0, 0.01, n)
        opr = (np.round(v * 409.6) / 409.6).astype(np.float32)    # a 12-bit ADC over 10 V
    keep = np.ones(n, bool)
    for g0, glen in s.gaps_s:
        keep[int(round(g0 * s.rate_hz)):int(round((g0 + glen) * s.rate_hz))] = False
    dec = int(round(s.rate_hz / TRUTH_TEMP_RATE_HZ))
    sp = setpoint(s, np.arange(0, n, int(round(s.rate_hz / SETPOINT_RATE_HZ))) / s.rate_hz) \
        if s.kind == "calibration" else None
    return Simulated(s, code, opr, passages(s, rotor) if s.kind == "bench" else {}, a[::dec],
                     sp, dump_rig(rig_dict(s)), keep)


def write(sim: Simulated, path: str | Path, *, compression: str = "zstd", command: str | None = None) -> None:
    """Write the recording (signals, truth and rig.toml) through :class:`pipeline.mcap_sink.McapSink`."""
    from ..chunk import Chunk
    from ..mcap_sink import McapSink

    s = sim.scenario
    rate = s.rate_hz
    block = 65536
    span_s = block / rate
    tr = sim.truth
    n = len(sim.code)
    with McapSink(path, rig_text=sim.rig_text, command=command, compression=compression,
                  max_samples=block, max_span_s=span_s) as sink:
        for k in range(0, n, block):  # in time order: signals, then the truth of the same stretch
            sl = slice(k, min(n, k + block))
            keep = sim.keep[sl]
            runs = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(np.int8), [0]])))
            for lo, hi in zip(runs[::2], runs[1::2]):
                sink.write(Chunk(f"/{s.probe}/code", k + lo, rate, sim.code[k + lo:k + hi], "code", s.t0_ns))
                if sim.opr is not None:
                    sink.write(Chunk("/opr/raw", k + lo, rate, sim.opr[k + lo:k + hi], "V", s.t0_ns))
            for topic, x, r, unit in ((f"/truth/{s.probe}/temperature", sim.temperature if tr else None,
                                       TRUTH_TEMP_RATE_HZ, ""),
                                      ("/calibration/clearance_mm", sim.setpoint, SETPOINT_RATE_HZ, "mm")):
                if x is not None:
                    j0, j1 = (int(np.ceil(v * r / rate)) for v in (sl.start, sl.stop))
                    sink.write(Chunk(topic, j0, r, x[j0:j1], unit, s.t0_ns))
            if tr:
                m = (tr["index"] >= sl.start) & (tr["index"] < sl.stop)
                if m.any():
                    sink.write(EventChunk(f"/truth/{s.probe}/passages",
                                          {c: tr[c][m] for c in ("index", "blade", "revolution", "clearance_mm")},
                                          rate, int(tr["index"][m][-1]) + 1, "BladePassages", s.t0_ns, "mm"))


def held_out_rotors() -> dict[int, dict]:
    """The held-out test rotors (seed -> scenario keys) of ``recordings/scenarios``."""
    with open(TEST_ROTORS, "rb") as f:
        return {int(seed): kw for seed, kw in tomllib.load(f).items()}
