"""Settings: what a rig table may hold, as frozen dataclasses with one line of doc per key.

A settings type is a frozen, keyword-only dataclass whose fields are made by :func:`key`: each
with its default (or :data:`REQUIRED`), unit, range and a one-line doc. :func:`parse_table`
builds instances of one or several such types from one TOML table: unknown keys (named with
the closest valid one), wrong types and values out of range raise :class:`SettingsError`, which
names the key. :func:`markdown` renders a type's keys as a table for the docs, so the docs are
generated from the same declaration the validator reads.

Kernels get their parameters and state as numpy structured records (:func:`settings_record`,
:func:`state_record`): numba reads and writes their fields by name.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import re
import types
import typing
from typing import Any, Iterable, Mapping

import numpy as np

REQUIRED = dataclasses.MISSING


class SettingsError(ValueError):
    """A table value that is missing, unknown, ill-typed or out of range; ``path`` names the key."""

    def __init__(self, path: str, message: str):
        super().__init__(f"{path}: {message}")
        self.path, self.message = path, message


@dataclasses.dataclass(frozen=True)
class Spec:
    """How one key is checked and documented (the metadata of a :func:`key` field)."""

    doc: str
    unit: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    length: int | None = None          # a list of exactly this many values
    min_length: int | None = None      # a list of at least this many values
    increasing: bool = False           # a list that increases strictly
    choices: tuple[str, ...] | None = None   # a string that must be one of these
    default_doc: str = ""              # how a default of None is derived, for the docs

    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(self.choices)
        lo = f"≥ {self.ge:g}" if self.ge is not None else f"> {self.gt:g}" if self.gt is not None else ""
        hi = f"≤ {self.le:g}" if self.le is not None else f"< {self.lt:g}" if self.lt is not None else ""
        return ", ".join(x for x in (lo, hi) if x)

    def check_number(self, path: str, v: float) -> None:
        if ((self.ge is not None and not v >= self.ge) or (self.gt is not None and not v > self.gt)
                or (self.le is not None and not v <= self.le) or (self.lt is not None and not v < self.lt)):
            raise SettingsError(path, f"{v!r} is out of range (expected {self.range_text()})")


def key(default: Any = REQUIRED, doc: str = "", unit: str = "", **check) -> Any:
    """A settings field: ``default`` (REQUIRED: none), its ``unit``, a one-line ``doc`` and the
    checks of :class:`Spec` (``ge``/``gt``/``le``/``lt``, ``length``, ``min_length``,
    ``increasing``, ``choices``, ``default_doc``)."""
    return dataclasses.field(default=default, metadata={"spec": Spec(doc, unit, **check)})


def fields(cls: type) -> list[tuple[dataclasses.Field, Any, Spec]]:
    """(field, resolved type, spec) of each key of a settings type."""
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name], f.metadata["spec"]) for f in dataclasses.fields(cls)
            if "spec" in f.metadata]


def _kind(tp: Any) -> tuple[type, bool, bool]:
    """(scalar type, is a list, None allowed) of an annotation."""
    optional = False
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional, tp = True, args[0]
    if typing.get_origin(tp) is tuple:
        return typing.get_args(tp)[0], True, optional
    return tp, False, optional


def _value(path: str, v: Any, tp: type, spec: Spec) -> Any:
    if tp is bool:
        if not isinstance(v, bool):
            raise SettingsError(path, f"expected true or false, got {v!r}")
        return v
    if tp is str:
        if not isinstance(v, str) or not v:
            raise SettingsError(path, f"expected a non-empty string, got {v!r}")
        if spec.choices and v not in spec.choices:
            raise SettingsError(path, f"{v!r} is not {spec.range_text()}")
        return v
    within = f" {spec.range_text()}" if spec.range_text() else ""
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise SettingsError(path, f"expected an integer{within}, got {v!r}")
        spec.check_number(path, v)
        return v
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SettingsError(path, f"expected a finite number{within}, got {v!r}")
        spec.check_number(path, v)
        return float(v)
    raise TypeError(f"{path}: settings of type {tp} are not supported")


def _list(path: str, v: Any, tp: type, spec: Spec) -> tuple:
    if not isinstance(v, list):
        raise SettingsError(path, f"expected a list, got {v!r}")
    if spec.length is not None and len(v) != spec.length:
        raise SettingsError(path, f"expected {spec.length} values, got {len(v)}")
    if spec.min_length is not None and len(v) < spec.min_length:
        raise SettingsError(path, f"expected at least {spec.min_length} values, got {len(v)}")
    out = tuple(_value(f"{path}[{k}]", x, tp, spec) for k, x in enumerate(v))
    if spec.increasing and not all(b > a for a, b in zip(out, out[1:])):
        raise SettingsError(path, "must increase strictly")
    return out


def parse_table(table: Mapping[str, Any], where: str, classes: Iterable[type],
                subtables: Iterable[str] = ()) -> tuple:
    """Instances of ``classes`` from the keys of ``table`` (each key belongs to one class).

    ``subtables``: names of nested tables parsed elsewhere (skipped here). A settings type may
    define ``check(self)`` for rules across its keys (raising :class:`SettingsError`).
    """
    classes = list(classes)
    owner = {f.name: cls for cls in classes for f, _, _ in fields(cls)}
    valid = [*owner, *subtables]
    for k in table:
        if k not in owner and k not in subtables:
            close = difflib.get_close_matches(k, valid, n=1, cutoff=0.6)
            hint = f"did you mean {close[0]}?" if close else f"valid keys: {', '.join(sorted(valid))}"
            raise SettingsError(_join(where, k), f"unknown key ({hint})")
    out = []
    for cls in classes:
        values = {}
        for f, tp, spec in fields(cls):
            path = _join(where, f.name)
            if f.name not in table:
                if f.default is REQUIRED:
                    raise SettingsError(path, "missing")
                continue
            scalar, is_list, optional = _kind(tp)
            v = table[f.name]
            values[f.name] = _list(path, v, scalar, spec) if is_list else _value(path, v, scalar, spec)
        obj = cls(**values)
        check = getattr(obj, "check", None)
        if check is not None:
            try:
                check()
            except SettingsError as e:
                raise SettingsError(_join(where, e.path), e.message) from None
        out.append(obj)
    return tuple(out)


def _join(where: str, k: str) -> str:
    k = k if _BARE.fullmatch(k) else json.dumps(k)   # quoted, escapes and all, as TOML would
    return f"{where}.{k}" if where else k


_BARE = re.compile(r"[A-Za-z0-9_-]+")


def markdown(cls: type, table: str) -> str:
    """The keys of ``cls`` as a markdown table headed by the rig ``table`` they live in."""
    rows = [f"{(cls.__doc__ or cls.__name__).strip().splitlines()[0]} (`{cls.__name__}`, in `[{table}]`)", "",
            "| key | default | unit | range | meaning |", "|---|---|---|---|---|"]
    for f, _, spec in fields(cls):
        if f.default is REQUIRED:
            default = "**required**"
        elif f.default is None:
            default = spec.default_doc or "none"
        else:
            default = f"`{_toml(f.default)}`"
        rng = spec.range_text()
        if spec.length is not None:
            rng = f"{spec.length} values" + (f", each {rng}" if rng else "")
        elif spec.min_length is not None:
            rng = f"≥ {spec.min_length} values" + (f", each {rng}" if rng else "")
        rows.append(f"| `{f.name}` | {default} | {spec.unit} | {rng} | {spec.doc} |")
    return "\n".join(rows) + "\n"


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def settings_record(dtype: np.dtype, **values) -> np.void:
    """A kernel's settings: one record of ``dtype`` with every field given by name."""
    missing = set(dtype.names) - set(values)
    if missing:
        raise TypeError(f"settings record lacks {sorted(missing)}")
    return state_record(dtype, **values)


def state_record(dtype: np.dtype, **initial) -> np.void:
    """A kernel's state: one record of ``dtype``, zero but for the fields given by name.

    The record is a view of its own one-element array, so a kernel's writes to it persist.
    """
    unknown = set(initial) - set(dtype.names)
    if unknown:
        raise TypeError(f"no field {sorted(unknown)} in the record")
    rec = np.zeros(1, dtype)[0]
    for k, v in initial.items():
        rec[k] = v
    return rec


__all__ = ["REQUIRED", "SettingsError", "Spec", "fields", "key", "markdown", "parse_table",
           "settings_record", "state_record"]
