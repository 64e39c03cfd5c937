"""Replay stored recordings and compare their results with the expectations stored beside them.

Each recording NAME.mcap is judged against NAME.expected.toml: per result topic, statistics,
a decimated trace and per-blade clearance summaries, each within the tolerance written in the
file. Exit status 0 when everything is within tolerance, 1 when something moved (each
recording and quantity is named, with the size of the move), 2 for bad input. --update
rewrites the expectations instead.
"""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

NAME = "regress"
GROUP = None
HELP = "compare the results of stored recordings with their expected results"


def add_arguments(p) -> None:
    from ..options import count

    p.add_argument("paths", nargs="*", type=Path, metavar="PATH",
                   help="recordings (NAME.mcap) or folders searched for them (default: recordings/)")
    p.add_argument("--update", action="store_true",
                   help="rewrite NAME.expected.toml from the current results instead of comparing")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write PNG plots of what moved (expected over actual) and DIR/index.md")
    p.add_argument("--intermediates", action="store_true",
                   help="also compare (or with --update, store) the intermediate topics")
    p.add_argument("--jobs", type=count, default=1, metavar="N",
                   help="replay N recordings at once in local processes (default 1)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="replay on the Dask cluster at ADDRESS, one task per recording "
                        "(the recordings must be visible to its workers at the same paths)")


def _recordings(args) -> list[Path]:
    from ..fanout import find_recordings
    return find_recordings(args.paths or [Path("recordings")])


def paths(args):
    """Reads the recordings (and their expectations); writes the expectations with --update,
    the report folder with --report."""
    from ..paths import Output
    from ..regress import expected_path

    recordings = _recordings(args)
    expectations = [expected_path(r) for r in recordings]
    outputs = [Output(args.report, "--report", folder=True)] if args.report else []
    if args.update:
        outputs += [Output(e, "--update") for e in expectations]
        return recordings, outputs
    return recordings + expectations, outputs


def _progress(recordings: list[Path]):
    done = []

    def on_done(k: int, summary) -> None:
        done.append(k)
        print(f"regress: [{len(done)}/{len(recordings)}] {recordings[k].name} replayed",
              file=sys.stderr, flush=True)
    return on_done


def run(args) -> int:
    from ..errors import UserError
    from ..fanout import check_workers
    from ..regress import summarize_all
    from ..regress_expect import compare, load_expectation, write_expectation
    from ..regress_report import Outcome, format_table, table_rows, write_report

    check_workers(args.jobs, args.dask)
    if args.update and args.report:
        raise UserError("--report compares; it does not go with --update")
    recordings = _recordings(args)
    where = f"on Dask at {args.dask}" if args.dask else f"with {args.jobs} jobs" if args.jobs > 1 else ""
    t0 = time.perf_counter()
    if args.update:
        print(f"regress: replaying {len(recordings)} recording(s) {where}".rstrip(), file=sys.stderr)
        summaries = summarize_all(recordings, intermediates=args.intermediates, jobs=args.jobs,
                                  dask=args.dask, on_done=_progress(recordings))
        command = shlex.join(["rotorscope", "regress", "--update"]
                             + (["--intermediates"] if args.intermediates else []))
        for rec, s in zip(recordings, summaries):
            path = write_expectation(rec, s, command)
            note = "" if s["topics"] else "  (warning: the replay gave no result topic)"
            print(f"wrote {path}: {len(s['topics'])} topics, {path.stat().st_size / 1024:.1f} KB{note}")
        return 0
    expected = [load_expectation(rec) for rec in recordings]
    if args.intermediates:
        for rec, e in zip(recordings, expected):
            if not e["intermediates"]:
                raise UserError(f"{rec}: its expectations hold no intermediates; make them with "
                                f"`rotorscope regress --update --intermediates {rec}`")
    print(f"regress: replaying {len(recordings)} recording(s) {where}".rstrip(), file=sys.stderr)
    summaries = summarize_all(recordings, intermediates=args.intermediates,
                              trace_points=[e["trace_points"] for e in expected], jobs=args.jobs,
                              dask=args.dask, on_done=_progress(recordings))
    outcomes = [Outcome(rec, e, s, compare(e, s, intermediates=args.intermediates))
                for rec, e, s in zip(recordings, expected, summaries)]
    print(format_table(table_rows(outcomes, args.intermediates)))
    if args.report:
        index = write_report(args.report, outcomes, args.intermediates)
        print(f"report: {index}", file=sys.stderr)
    moved = [o for o in outcomes if o.moves]
    wall = time.perf_counter() - t0
    if not moved:
        print(f"regress: {len(outcomes)} recording(s) within tolerance ({wall:.1f} s)")
        return 0
    print()
    for o in moved:
        for m in o.moves:
            print(m.describe())
    print(f"regress: {len(moved)} of {len(outcomes)} recording(s) moved: "
          + ", ".join(o.recording.name for o in moved) + f" ({wall:.1f} s)")
    return 1
