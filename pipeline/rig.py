"""The rig file (TOML): parsing and validation per DESIGN.md's contract, through one validator.

Every table a chain reads is declared by the chain (:mod:`pipeline.chains`): its contract keys
(the types below) and the settings of its stages, each a type of :mod:`pipeline.settings`.
:func:`parse_rig` checks every key of every table against those declarations: an unknown key is
an error naming the closest valid one, a wrong type or a value out of range an error naming the
key (``RigError: bench.toml: torque.teeth: expected an integer, got 'forty'``). The parsed
file's raw dictionary travels along so that ``calibrate`` can write it back with new values.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import tomli_w

from .settings import REQUIRED, SettingsError, _join, fields, key, parse_table

#: a probe's name becomes part of topic names (/clearance/<name>/...) and file names
PROBE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")


class RigError(ValueError):
    """A rig file that does not follow the contract; the message names the file and the key."""


@dataclass(frozen=True, kw_only=True)
class TorqueRig:
    """Contract keys of the torque chain (seed 000)."""

    tach_gearbox: str = key(doc="channel of the speed sensor at the gearbox end (α_T1)")
    tach_turbine: str = key(doc="channel of the speed sensor at the turbine end (α_T2)")
    teeth: int = key(doc="teeth n of each toothed wheel", ge=2, le=1000)
    phase_offset_rad: float = key(doc="ψ0: the carriers' phase difference ψ at zero torque",
                                  unit="rad", ge=-1e4, le=1e4)
    inertia_turbine: float = key(doc="J_T, the free turbine's moment of inertia", unit="kg*m^2",
                                 ge=1e-4, le=1e6)
    inertia_propellers: tuple[float, ...] = key(doc="J_B1, J_B2 of the two propellers",
                                                unit="kg*m^2", length=2, ge=1e-4, le=1e8)
    gear_ratios: tuple[float, ...] = key(doc="i1, i2 of the differential gearbox", length=2,
                                         ge=1e-3, le=1e3)
    settings: Mapping[type, Any] = field(default_factory=dict, repr=False, compare=False)

    def check(self) -> None:
        if self.tach_gearbox == self.tach_turbine:
            raise SettingsError("tach_turbine", "is the same channel as tach_gearbox")

    def setting(self, cls: type):
        """The chain's settings of type ``cls`` (its defaults when the rig gives none)."""
        return self.settings[cls]


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """Calibration curves of a probe at nominal temperature (seed 001), same geometry."""

    clearance_mm: tuple[float, ...] = key(doc="clearances of the calibration points", unit="mm",
                                          min_length=2, increasing=True, ge=0.0, le=100.0)
    code_blade: tuple[float, ...] = key(doc="C_I, the blade extreme at each clearance",
                                        unit="code", min_length=2, ge=-1e12, le=1e12)
    code_gap: tuple[float, ...] = key(doc="C_II, the gap extreme at each clearance",
                                      unit="code", min_length=2, ge=-1e12, le=1e12)

    def check(self) -> None:
        n = len(self.clearance_mm)
        for name in ("code_blade", "code_gap"):
            if len(getattr(self, name)) != n:
                raise SettingsError(name, f"{len(getattr(self, name))} values for {n} clearances")
        d = np.diff(np.subtract(self.code_gap, self.code_blade))
        if not (np.all(d > 0) or np.all(d < 0)):
            raise SettingsError("code_gap", "code_gap - code_blade is not monotone in clearance_mm")

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(clearance_mm, code_blade, code_gap) as float64 arrays."""
        return (np.asarray(self.clearance_mm, float), np.asarray(self.code_blade, float),
                np.asarray(self.code_gap, float))


@dataclass(frozen=True, kw_only=True)
class ProbeRig:
    """Contract keys of one eddy-current probe's clearance chain (seed 001)."""

    name: str = key(doc="the probe's name: results go to /clearance/<name>/... "
                        "(letters, digits, _ . -)")
    topic: str = key(doc="channel of the probe's digital code")
    blades: int = key(doc="blades N on the rotor", ge=2, le=1000)
    opr_topic: str | None = key(None, doc="channel of the once-per-revolution TTL pulse",
                                default_doc="none: blades numbered from the first seen")
    circuit_gain_codes: float = key(doc="K = K_M·K_C·E of the measuring circuit (eq. 5)",
                                    unit="code", gt=0.0, le=1e12)
    ld_over_l0: float = key(doc="d = L_d*/L0 of the measuring circuit (eq. 5)", ge=0.0, lt=1.0)
    settings: Mapping[type, Any] = field(default_factory=dict, repr=False, compare=False)

    def check(self) -> None:
        if not PROBE_NAME.fullmatch(self.name):
            raise SettingsError("name", f"{self.name!r} is not a plain name (letters, digits, "
                                "_ . -; it becomes part of topic and file names)")
        if self.opr_topic == self.topic:
            raise SettingsError("opr_topic", "is the same channel as topic")

    @property
    def calibration(self) -> Calibration | None:
        return self.settings.get(Calibration)

    def setting(self, cls: type):
        """The chain's settings of type ``cls`` (its defaults when the rig gives none)."""
        return self.settings[cls]


@dataclass(frozen=True)
class Rig:
    """A parsed, validated rig: the sections of each chain, the raw tables and the text."""

    sections: Mapping[str, tuple[Any, ...]]   # chain name -> its parsed root sections
    raw: dict[str, Any]
    text: str

    @property
    def torque(self) -> TorqueRig | None:
        s = self.sections.get("torque", ())
        return s[0] if s else None

    @property
    def probes(self) -> tuple[ProbeRig, ...]:
        return tuple(self.sections.get("clearance", ()))

    def dumps(self) -> str:
        return dump_rig(self.raw)


def _parse_section(spec, table: Any, where: str):
    """One chain section: its root table's types, then each declared subtable's."""
    if not isinstance(table, dict):
        raise SettingsError(where, "expected a table")
    subs = {t: classes for t, classes in spec.settings.items() if t}
    root, *rest = parse_table(table, where, spec.settings[""], subtables=subs)
    settings = {type(s): s for s in rest}
    for name, classes in subs.items():
        sub = table.get(name, {})
        if not isinstance(sub, dict):
            raise SettingsError(f"{where}.{name}", "expected a table")
        if name not in table and any(f.default is REQUIRED for c in classes for f, _, _ in fields(c)):
            continue   # an optional subtable with required keys (a calibration) is absent
        settings.update({type(s): s for s in parse_table(sub, f"{where}.{name}", classes)})
    section = dataclasses.replace(root, settings=settings)
    if spec.check is not None:
        try:
            spec.check(section)
        except SettingsError as e:
            raise SettingsError(f"{where}.{e.path}", e.message) from None
    return section


def _sections(raw: dict[str, Any]) -> dict[str, tuple[Any, ...]]:
    from .chains import registered

    specs = registered()
    tops = {s.table.split(".")[0] for s in specs}
    for k in raw:
        if k not in tops:
            close = difflib.get_close_matches(k, tops, n=1, cutoff=0.6)
            hint = f"did you mean [{close[0]}]?" if close else f"valid tables: {', '.join(sorted(tops))}"
            raise SettingsError(_join("", k), f"unknown table ({hint})")
    out: dict[str, tuple[Any, ...]] = {}
    for spec in specs:
        top, _, child = spec.table.partition(".")
        if top not in raw:
            continue
        container = raw[top]
        if not isinstance(container, dict):
            raise SettingsError(top, "expected a table")
        if not child:
            out[spec.name] = (_parse_section(spec, container, top),)
            continue
        for k in container:
            if k != child:
                raise SettingsError(_join(top, k), f"unknown key (valid: {child})")
        entries = container.get(child, [])
        if not isinstance(entries, list):
            raise SettingsError(spec.table, f"expected an array of tables ([[{spec.table}]])")
        out[spec.name] = tuple(_parse_section(spec, t, f"{spec.table}[{k}]")
                               for k, t in enumerate(entries))
        names = [s.name for s in out[spec.name]]
        if len(set(names)) != len(names):
            raise SettingsError(spec.table, f"duplicated names {names}")
    return out


def parse_rig(text: str, source: str = "rig.toml") -> Rig:
    """Parse and validate rig TOML; raises :class:`RigError` naming the file and key."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RigError(f"{source}: not valid TOML: {e}") from None
    except RecursionError:
        raise RigError(f"{source}: not a rig file: its tables or arrays nest too deeply") from None
    try:
        sections = _sections(raw)
    except SettingsError as e:
        raise RigError(f"{source}: {e}") from None
    if not any(sections.values()):
        raise RigError(f"{source}: describes no chain: needs a [torque] table or [[clearance.probe]]")
    return Rig(sections, raw, text)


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
