"""The rig file (TOML): parsing and validation per DESIGN.md's contract.

Errors name the key (``RigError: torque.teeth: expected an integer >= 1, got "forty"``). Keys
beyond the contract are kept in ``extra`` for the stages that want them; the parsed file's raw
dictionary travels along so that ``calibrate`` can write it back with its new values.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w


class RigError(ValueError):
    """A rig file that does not follow the contract; the message names the key."""


@dataclass(frozen=True)
class TrackerConfig:
    f_min_hz: float = 50.0
    f_max_hz: float = 300.0
    f_init_hz: float | None = None  # None: the middle of the search range
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def f_start_hz(self) -> float:
        return self.f_init_hz if self.f_init_hz is not None else 0.5 * (self.f_min_hz + self.f_max_hz)


@dataclass(frozen=True)
class TorqueRig:
    tach_gearbox: str
    tach_turbine: str
    teeth: int
    phase_offset_rad: float
    inertia_turbine: float
    inertia_propellers: tuple[float, float]
    gear_ratios: tuple[float, float]
    tracker: TrackerConfig
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def k_j(self) -> float:
        """k_J = 1/J_T + i1²/J_B1 + i2²/J_B2 (seed 000, eq. 22)."""
        (j1, j2), (i1, i2) = self.inertia_propellers, self.gear_ratios
        return 1.0 / self.inertia_turbine + i1 * i1 / j1 + i2 * i2 / j2


@dataclass(frozen=True)
class Calibration:
    clearance_mm: np.ndarray
    code_blade: np.ndarray
    code_gap: np.ndarray


@dataclass(frozen=True)
class ProbeRig:
    name: str
    topic: str
    blades: int
    circuit_gain_codes: float
    ld_over_l0: float
    opr_topic: str | None = None
    calibration: Calibration | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Rig:
    torque: TorqueRig | None
    probes: tuple[ProbeRig, ...]
    raw: dict[str, Any]
    text: str

    def dumps(self) -> str:
        return dump_rig(self.raw)


def _get(table: dict, key: str, where: str, kind: str, *, required: bool = True, default=None):
    path = f"{where}.{key}" if where else key
    if key not in table:
        if required:
            raise RigError(f"{path}: missing")
        return default
    v = table[key]
    if kind == "str":
        if not isinstance(v, str) or not v:
            raise RigError(f"{path}: expected a non-empty string, got {v!r}")
        return v
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise RigError(f"{path}: expected an integer >= 1, got {v!r}")
        return v
    if kind in ("float", "positive"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise RigError(f"{path}: expected a number, got {v!r}")
        if kind == "positive" and v <= 0:
            raise RigError(f"{path}: expected a positive number, got {v!r}")
        return float(v)
    if kind.startswith("list"):
        if not isinstance(v, list) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise RigError(f"{path}: expected a list of numbers, got {v!r}")
        if kind == "list2":
            if len(v) != 2 or not all(x > 0 for x in v):
                raise RigError(f"{path}: expected two positive numbers, got {v!r}")
            return (float(v[0]), float(v[1]))
        return np.asarray(v, dtype=np.float64)
    if kind == "table":
        if not isinstance(v, dict):
            raise RigError(f"{path}: expected a table, got {v!r}")
        return v
    raise AssertionError(kind)


def _parse_tracker(t: dict) -> TrackerConfig:
    w = "torque.tracker"
    known = {"f_min_hz", "f_max_hz", "f_init_hz"}
    f_min = _get(t, "f_min_hz", w, "positive", required=False, default=TrackerConfig.f_min_hz)
    f_max = _get(t, "f_max_hz", w, "positive", required=False, default=TrackerConfig.f_max_hz)
    f_init = _get(t, "f_init_hz", w, "positive", required=False)
    if f_min >= f_max:
        raise RigError(f"{w}.f_max_hz: must exceed f_min_hz ({f_max} <= {f_min})")
    if f_init is not None and not f_min <= f_init <= f_max:
        raise RigError(f"{w}.f_init_hz: {f_init} lies outside [{f_min}, {f_max}]")
    return TrackerConfig(f_min, f_max, f_init, {k: v for k, v in t.items() if k not in known})


def _parse_torque(t: dict) -> TorqueRig:
    w = "torque"
    known = {"tach_gearbox", "tach_turbine", "teeth", "phase_offset_rad", "inertia_turbine",
             "inertia_propellers", "gear_ratios", "tracker"}
    tracker = _parse_tracker(_get(t, "tracker", w, "table", required=False, default={}))
    return TorqueRig(
        tach_gearbox=_get(t, "tach_gearbox", w, "str"),
        tach_turbine=_get(t, "tach_turbine", w, "str"),
        teeth=_get(t, "teeth", w, "int"),
        phase_offset_rad=_get(t, "phase_offset_rad", w, "float"),
        inertia_turbine=_get(t, "inertia_turbine", w, "positive"),
        inertia_propellers=_get(t, "inertia_propellers", w, "list2"),
        gear_ratios=_get(t, "gear_ratios", w, "list2"),
        tracker=tracker,
        extra={k: v for k, v in t.items() if k not in known},
    )


def _parse_calibration(c: dict, w: str) -> Calibration:
    x = _get(c, "clearance_mm", w, "list")
    cb = _get(c, "code_blade", w, "list")
    cg = _get(c, "code_gap", w, "list")
    if len(x) < 2:
        raise RigError(f"{w}.clearance_mm: needs at least two points, got {len(x)}")
    for name, arr in (("code_blade", cb), ("code_gap", cg)):
        if len(arr) != len(x):
            raise RigError(f"{w}.{name}: {len(arr)} values for {len(x)} clearances")
    if not np.all(np.diff(x) > 0):
        raise RigError(f"{w}.clearance_mm: must increase strictly")
    d = np.diff(cg - cb)
    if not (np.all(d > 0) or np.all(d < 0)):
        raise RigError(f"{w}: code_gap - code_blade is not monotone in clearance_mm")
    return Calibration(x, cb, cg)


def _parse_probe(p: Any, k: int) -> ProbeRig:
    w = f"clearance.probe[{k}]"
    if not isinstance(p, dict):
        raise RigError(f"{w}: expected a table")
    known = {"name", "topic", "blades", "opr_topic", "circuit_gain_codes", "ld_over_l0",
             "calibration"}
    d = _get(p, "ld_over_l0", w, "float")
    if not 0 <= d < 1:
        raise RigError(f"{w}.ld_over_l0: expected 0 <= d < 1, got {d}")
    cal = _get(p, "calibration", w, "table", required=False)
    return ProbeRig(
        name=_get(p, "name", w, "str"),
        topic=_get(p, "topic", w, "str"),
        blades=_get(p, "blades", w, "int"),
        circuit_gain_codes=_get(p, "circuit_gain_codes", w, "positive"),
        ld_over_l0=d,
        opr_topic=_get(p, "opr_topic", w, "str", required=False),
        calibration=None if cal is None else _parse_calibration(cal, f"{w}.calibration"),
        extra={k2: v for k2, v in p.items() if k2 not in known},
    )


def parse_rig(text: str, source: str = "rig.toml") -> Rig:
    """Parse and validate rig TOML; raises :class:`RigError` naming the file and key."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RigError(f"{source}: not valid TOML: {e}") from None
    try:
        torque = None
        if "torque" in raw:
            torque = _parse_torque(_get(raw, "torque", "", "table"))
        probes: tuple[ProbeRig, ...] = ()
        if "clearance" in raw:
            cl = _get(raw, "clearance", "", "table")
            plist = cl.get("probe", [])
            if not isinstance(plist, list):
                raise RigError("clearance.probe: expected an array of tables ([[clearance.probe]])")
            probes = tuple(_parse_probe(p, k) for k, p in enumerate(plist))
            names = [p.name for p in probes]
            if len(set(names)) != len(names):
                raise RigError(f"clearance.probe: duplicated probe names {names}")
        if torque is None and not probes:
            raise RigError("describes no chain: needs a [torque] table or [[clearance.probe]]")
    except RigError as e:
        raise RigError(f"{source}: {e}") from None
    return Rig(torque, probes, raw, text)


def load_rig(path: str | Path) -> Rig:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise RigError(f"{p}: cannot read rig file: {e.strerror}") from None
    except UnicodeDecodeError:
        raise RigError(f"{p}: rig file is not UTF-8 text") from None
    return parse_rig(text, str(p))


def dump_rig(raw: dict[str, Any]) -> str:
    """TOML text of a raw rig dictionary (numpy values become plain numbers)."""
    return tomli_w.dumps(_plain(raw))


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v
