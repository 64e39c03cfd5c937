"""Export results into tidy CSV or Parquet tables: one table per sample grid (a row per sample,
a column per topic with its unit), one per blade-passage topic (a row per passage)."""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "export"
GROUP = None
HELP = "results as tidy CSV or Parquet tables (units in the column names)"


def add_arguments(p) -> None:
    p.add_argument("results", type=Path, help="results (or any contract) MCAP")
    p.add_argument("--format", choices=["csv", "parquet"], default="csv", help="file format (default csv)")
    p.add_argument("--out-dir", type=Path, metavar="DIR",
                   help="folder for the tables (default: RESULTS name + _export, in the current folder)")
    p.add_argument("--topics", nargs="+", metavar="GLOB",
                   help="topics to export (default: the contract's result topics)")
    p.add_argument("--all", action="store_true", help="export every topic (intermediates too)")


def _out_dir(args) -> Path:
    return args.out_dir or Path(args.results.name.removesuffix(".mcap") + "_export")


def paths(args):
    """Reads the results; writes the tables into a folder (each file checked as it is written)."""
    from ..paths import Output
    return [args.results], [Output(_out_dir(args), "--out-dir", folder=True)]


def run(args) -> int:
    from ..errors import UserError
    from ..export import write

    if not args.results.exists():
        raise UserError(f"{args.results}: no such file")
    out = _out_dir(args)
    topics = ["*"] if args.all else args.topics
    for f, rows in write(args.results, out, args.format, topics):
        print(f"{f}: {rows} rows", file=sys.stderr)
    return 0
