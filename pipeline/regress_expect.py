"""Expectation files (``NAME.expected.toml``) and the comparison of summaries against them.

An expectation file is a summary of :mod:`pipeline.regress` rounded to 6 significant digits,
with the tolerance of every quantity written beside it: a value passes when
``|actual - expected| <= abs + rel * |expected|``. Values use the ``tolerance`` table of their
topic (or event column); counts and times use the file's top ``[tolerance]`` table. Defaults:
``rel = 1e-4`` and ``abs = 1e-4 * scale`` with ``scale = max(|p1|, |p99|)`` of the quantity
(rounded up to one digit), far above rounding (5e-7) and floating-point noise, far below any
change of an algorithm worth a test-cell run. A reviewer may widen a tolerance by hand.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from . import __version__
from .errors import UserError
from .regress import expected_path, is_contract_topic

FORMAT = 1
DIGITS = 6
REL = 1e-4
ABS_OF_SCALE = 1e-4
COUNT_TOLERANCE = {"abs": 0, "rel": 0.0}
TIME_TOLERANCE = {"abs": 1e-6, "rel": 0.0}
COUNT_KEYS = {"count", "nonfinite", "blade"}
TIME_KEYS = {"start_s", "duration_s"}
EXACT_KEYS = {"kind", "unit", "rate_hz", "column"}


@dataclass
class Move:
    """A quantity of one topic that left its tolerance (or a topic/quantity that came or went)."""

    recording: str
    topic: str
    quantity: str
    expected: object
    actual: object
    allowed: float | None = None  # None: compared exactly
    moved: int = 1                # elements beyond tolerance (arrays)
    total: int = 1

    @property
    def ratio(self) -> float:
        """|actual - expected| / allowed (inf when not numeric or allowed is 0)."""
        try:
            d = abs(float(self.actual) - float(self.expected))
        except (TypeError, ValueError):
            return math.inf
        if math.isnan(d):
            return math.inf
        return d / self.allowed if self.allowed else (math.inf if d else 0.0)

    def describe(self) -> str:
        where = f"{self.recording}: {self.topic}: {self.quantity}"
        if isinstance(self.expected, (int, float)) and isinstance(self.actual, (int, float)) \
                and not isinstance(self.expected, bool):
            d = float(self.actual) - float(self.expected)
            arr = f" ({self.moved} of {self.total} moved, worst shown)" if self.total > 1 else ""
            if math.isnan(d):   # one side is nan: there is no size of the move
                return (f"{where} changed: {_fmt(self.expected)} -> {_fmt(self.actual)} "
                        f"(nan: no finite value){arr}")
            tol = "exact" if not self.allowed else f"allowed {self.allowed:.3g}"
            return (f"{where} moved by {d:+.4g}: {_fmt(self.expected)} -> {_fmt(self.actual)} "
                    f"({tol}){arr}")
        return f"{where}: expected {self.expected}, got {self.actual}"


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def round_sig(x: float, digits: int = DIGITS) -> float:
    if not math.isfinite(x) or x == 0:
        return x
    return float(f"{x:.{digits - 1}e}")


def _ceil_one_digit(x: float) -> float:
    if not math.isfinite(x) or x <= 0:
        return 0.0
    e = math.floor(math.log10(x))
    m = math.ceil(round(x / 10.0 ** e, 9))
    return float(f"{m}e{e}")


def _tolerance(stats: dict) -> dict:
    scale = max(abs(stats.get("p1", math.nan)), abs(stats.get("p99", math.nan)))
    return {"abs": _ceil_one_digit(ABS_OF_SCALE * scale) if math.isfinite(scale) else 0.0,
            "rel": REL}


def _rounded(v, key: str = ""):
    if isinstance(v, dict):
        return {k: _rounded(x, k) for k, x in v.items()}
    if isinstance(v, list):
        return [_rounded(x, key) for x in v]
    if isinstance(v, float) and key != "rate_hz":
        return round(v, 9) if key in TIME_KEYS else round_sig(v)
    return v


def to_expectation(summary: dict) -> dict:
    """The expectation document of a summary: rounded values, each with its tolerance."""
    topics = {}
    for name, t in summary["topics"].items():
        t = dict(t)
        if t["kind"] == "samples":
            t["tolerance"] = _tolerance(t)
        else:
            for col, block in list(t.items()):
                if isinstance(block, dict) and col != "per_blade":
                    t[col] = {**block, "tolerance": _tolerance(block)}
            if "per_blade" in t:
                t["per_blade"] = {**t["per_blade"],
                                  "tolerance": t[t["per_blade"]["column"]]["tolerance"]}
        topics[name] = t
    return {"format": FORMAT, "recording": summary["recording"], "rotorscope": __version__,
            "intermediates": summary["intermediates"], "trace_points": summary["trace_points"],
            "tolerance": {"count": COUNT_TOLERANCE, "time_s": TIME_TOLERANCE},
            "topics": _rounded(topics)}


def dumps_expectation(summary: dict, command: str) -> str:
    header = (f"# Expected results of `rotorscope regress` for {summary['recording']}.\n"
              f"# Made by: {command}\n"
              "# A value passes when |actual - expected| <= abs + rel * |expected|, with the\n"
              "# tolerance table of its topic or column; counts and times use [tolerance].\n"
              "# Widening a tolerance by hand is fine: say why in the commit message.\n\n")
    return header + tomli_w.dumps(to_expectation(summary), indent=2)


def write_expectation(recording: Path, summary: dict, command: str) -> Path:
    path = expected_path(recording)
    path.write_text(dumps_expectation(summary, command), encoding="utf-8")
    return path


def load_expectation(recording: Path) -> dict:
    """The expectations beside ``recording``; a missing or broken file is a :class:`UserError`."""
    path = expected_path(recording)
    if not path.exists():
        raise UserError(f"{recording}: has no expectations ({path.name}); create them with "
                        f"`rotorscope regress --update {recording}` and commit them after review")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not valid TOML: {e}") from None
    for key in ("format", "intermediates", "trace_points", "tolerance", "topics"):
        if key not in doc:
            raise UserError(f"{path}: not an expectation file (no key {key!r}); "
                            f"recreate it with `rotorscope regress --update {recording}`")
    if doc["format"] != FORMAT:
        raise UserError(f"{path}: expectation format {doc['format']}, this rotorscope reads {FORMAT}")
    return doc


def selected_topics(topics: dict, intermediates: bool) -> dict:
    return {k: v for k, v in topics.items() if intermediates or is_contract_topic(k)}


def compare(expected: dict, actual: dict, *, intermediates: bool = False) -> list[Move]:
    """Every quantity of ``actual`` outside its tolerance in ``expected`` (topics selected alike)."""
    rec = actual["recording"]
    exp = selected_topics(expected["topics"], intermediates)
    act = selected_topics(actual["topics"], intermediates)
    moves = [Move(rec, t, "topic", "present", "missing") for t in exp if t not in act]
    moves += [Move(rec, t, "topic", "absent", "new topic") for t in act if t not in exp]
    tol = expected["tolerance"]
    for t in exp.keys() & act.keys():
        moves += _compare_table(rec, t, "", exp[t], act[t], exp[t], None, tol)
    order = list(exp) + [t for t in act if t not in exp]
    return sorted(moves, key=lambda m: order.index(m.topic))


def _compare_table(rec, topic, prefix, e: dict, a: dict, top: dict, value_tol,
                   file_tol) -> list[Move]:
    moves = []
    value_tol = e.get("tolerance", value_tol)
    for key in [k for k in e if k != "tolerance"] + [k for k in a if k not in e]:
        q = prefix + key
        if key not in a or key not in e:
            moves.append(Move(rec, topic, q, e.get(key, "absent"), a.get(key, "absent")))
        elif isinstance(e[key], dict):
            if not isinstance(a[key], dict):
                moves.append(Move(rec, topic, q, "a table", type(a[key]).__name__))
            else:
                moves += _compare_table(rec, topic, q + ".", e[key], a[key], top, value_tol,
                                        file_tol)
        elif key in EXACT_KEYS:
            if e[key] != a[key]:
                moves.append(Move(rec, topic, q, e[key], a[key]))
        else:
            tol = (file_tol["count"] if key in COUNT_KEYS else
                   file_tol["time_s"] if key in TIME_KEYS else value_tol)
            if tol is None:
                moves.append(Move(rec, topic, q, "a tolerance", "none in the expectation file"))
                continue
            m = _compare_values(rec, topic, q, e[key], a[key], tol, e, top)
            if m is not None:
                moves.append(m)
    return moves


def _allowed(expected: float, tol: dict) -> float:
    return float(tol["abs"]) + float(tol["rel"]) * abs(expected)


def _off(e, a, tol) -> bool:
    if isinstance(e, float) and math.isnan(e) or isinstance(a, float) and math.isnan(a):
        return not (isinstance(e, float) and isinstance(a, float) and math.isnan(e) and math.isnan(a))
    return abs(a - e) > _allowed(e, tol)


def _compare_values(rec, topic, q, e, a, tol, table: dict, top: dict) -> Move | None:
    if not isinstance(e, list):
        if not isinstance(a, (int, float)) or isinstance(a, list):
            return Move(rec, topic, q, e, a)
        return Move(rec, topic, q, e, a, _allowed(e, tol)) if _off(e, a, tol) else None
    if not isinstance(a, list) or len(a) != len(e):
        n = len(a) if isinstance(a, list) else a
        return Move(rec, topic, f"length of {q}", len(e), n)
    off = [i for i, (x, y) in enumerate(zip(e, a)) if _off(x, y, tol)]
    if not off:
        return None
    worst = max(off, key=lambda i: Move("", "", "", e[i], a[i], _allowed(e[i], tol)).ratio)
    return Move(rec, topic, f"{q}{_element(q, worst, table, top, len(e))}", e[worst], a[worst],
                _allowed(e[worst], tol), len(off), len(e))


def _element(q: str, i: int, table: dict, top: dict, n: int) -> str:
    """A readable name for element ``i`` of an array: its blade, or its time for a trace."""
    if q.endswith("trace") and "start_s" in top and "duration_s" in top:
        return f"[{i}] (t = {top['start_s'] + (i + 0.5) * top['duration_s'] / n:.4g} s)"
    if q.startswith("per_blade.") and "blade" in table:
        return f"[blade {table['blade'][i]}]"
    return f"[{i}]"


__all__ = ["Move", "compare", "dumps_expectation", "load_expectation", "round_sig",
           "selected_topics", "to_expectation", "write_expectation"]
