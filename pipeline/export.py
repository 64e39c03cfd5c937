"""Results into the tools engineers already use: tidy tables for CSV, Parquet and pandas.

A results (or any contract) MCAP becomes a few tables, each a row per observation:

* one table per **sample grid**: the SampleChunk topics that share a rate and their samples (the
  five torque results at 1 kHz) become the columns of one table, a row per sample: ``t_s``
  (seconds from the recording origin), ``t_ns`` (the recording clock), then a column per topic
  named ``<name> [<unit>]``;
* one table per **BladePassages** topic, a row per passage: ``t_s``, ``t_ns``, ``blade``,
  ``revolution``, the codes and the clearance with their units, and ``flags``.

Tables are ``pyarrow`` tables (pyarrow comes with rerun-sdk): :func:`write` stores them as CSV or
Parquet, :func:`dataframes` hands them to pandas. By default the contract's result topics are
exported; ``topics`` (glob patterns) chooses others.
"""

from __future__ import annotations

import fnmatch
import re
from pathlib import Path
from typing import Iterable

import numpy as np

from .chunk import NS_PER_S
from .errors import UserError
from .paths import Output, check_file
from .regress import CONTRACT_PATTERNS

FORMATS = ("csv", "parquet")
#: units of the BladePassages columns (the message has none of its own)
PASSAGE_UNITS = {"code_blade": "code", "code_gap": "code", "delta_code": "code", "clearance_mm": "mm"}


def _common(topics: list[str]) -> list[str]:
    """The path components all ``topics`` share (all but the last when there is one topic)."""
    parts = [t.strip("/").split("/") for t in topics]
    if len(parts) == 1:
        return parts[0][:-1]
    common = []
    for level in zip(*parts):
        if len(set(level)) != 1:
            break
        common.append(level[0])
    return common


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "signals"


def tables(path: str | Path, topics: Iterable[str] | None = None) -> dict[str, "object"]:
    """The tidy tables of ``path`` by name (see the module docstring); ``topics``: globs."""
    import pyarrow as pa

    from .mcap_source import McapSource
    from .results import load

    patterns = list(topics) if topics else list(CONTRACT_PATTERNS)
    src = McapSource(path)
    chosen = [t for t in src.available if any(fnmatch.fnmatchcase(t, p) for p in patterns)]
    if not chosen:
        have = ", ".join(sorted(src.available)) or "none"
        raise UserError(f"{src.path}: no topic matches {' '.join(patterns)} (it has: {have})")
    signals, events = load(path, topics=chosen)
    origin = src.origin_ns or 0
    groups: dict[tuple, list] = {}
    for topic, s in signals.items():
        key = (s.rate_hz, s.start, len(s.samples), tuple(s.gaps))
        groups.setdefault(key, []).append(s)
    out: dict[str, object] = {}
    for sigs in groups.values():
        common = _common([s.topic for s in sigs])
        t_ns = sigs[0].t_ns
        cols = {"t_s": (t_ns - origin) / NS_PER_S, "t_ns": t_ns}
        for s in sigs:
            name = "/".join(s.topic.strip("/").split("/")[len(common):])
            cols[f"{name} [{s.unit}]" if s.unit else name] = s.samples
        out[_unique(out, _safe("_".join(common)) + f"_{sigs[0].rate_hz:g}Hz")] = pa.table(cols)
    for topic, c in events.items():
        t_ns = c["t_ns"].astype(np.int64)
        cols = {"t_s": (t_ns - origin) / NS_PER_S, "t_ns": t_ns}
        for k, v in c.items():
            if k in ("t_ns", "index"):
                continue
            unit = PASSAGE_UNITS.get(k)
            name = k[:-3] if k.endswith("_mm") else k
            cols[f"{name} [{unit}]" if unit else name] = v
        out[_unique(out, _safe(topic.strip("/").replace("/", "_")))] = pa.table(cols)
    return out


def _unique(have: dict, name: str) -> str:
    k, base = 2, name
    while name in have:
        name, k = f"{base}_{k}", k + 1
    return name


def write(path: str | Path, out_dir: str | Path, fmt: str = "csv",
          topics: Iterable[str] | None = None) -> list[tuple[Path, int]]:
    """Write every table of ``path`` into ``out_dir`` as ``<name>.csv`` or ``<name>.parquet``.

    Returns (file, rows) per table written.
    """
    if fmt not in FORMATS:
        raise UserError(f"unknown format {fmt!r} (choose {', '.join(FORMATS)})")
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    out_dir = Path(out_dir)
    found = tables(path, topics)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{out_dir}: cannot create the folder: {e.strerror}") from None
    written = []
    for name, table in found.items():
        f = out_dir / f"{name}.{fmt}"
        check_file(Output(f, "--out-dir"), [Path(path)])
        try:
            if fmt == "csv":
                pcsv.write_csv(table, f)
            else:
                pq.write_table(table, f)
        except OSError as e:
            raise UserError(f"{f}: cannot write: {e.strerror or e}") from None
        written.append((f, table.num_rows))
    return written


def dataframes(path: str | Path, topics: Iterable[str] | None = None) -> dict[str, "object"]:
    """The tables of ``path`` as pandas DataFrames (pandas must be installed)."""
    try:
        import pandas  # noqa: F401
    except ModuleNotFoundError:
        raise UserError("pandas is not installed: pip install pandas") from None
    return {name: t.to_pandas() for name, t in tables(path, topics).items()}


__all__ = ["FORMATS", "dataframes", "tables", "write"]
