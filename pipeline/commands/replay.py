"""Run every chain the rig describes over a recording; write results and intermediates.

With several recordings, a folder or a glob pattern (or ``--out-dir``) it is a batch replay of a
campaign: each recording into ``DIR/NAME.results.mcap``, ``--jobs N`` at once or on a Dask
cluster (``--dask``), one summary table at the end, exit status 1 naming the recordings that
failed or were damaged (one bad file never stops the others).
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..replay_options import DEFAULT_CHUNK_MS

NAME = "replay"
GROUP = None
HELP = "run every chain the rig describes over a recording (or a campaign of them)"
#: the largest processing chunk (ms of recording): a chunk is held in memory whole
MAX_CHUNK_MS = 10_000.0
#: the chains' own chunks (``ChainSpec.chunk_ms``), said in ``--help`` without importing them
CHAINS_CHUNK_MS = "1000 for torque, 250 for clearance"


def add_arguments(p) -> None:
    from .. import options, replay_options, rerun_options

    p.add_argument("recordings", nargs="+", type=Path, metavar="RECORDING",
                   help="bench recording (MCAP); several, folders or glob patterns: a batch replay")
    p.add_argument("--rig", type=Path, help="rig file (TOML); default: the recording's rig.toml attachment")
    p.add_argument("--out", type=Path, help="results MCAP (default: RECORDING.results.mcap in the current folder)")
    p.add_argument("--out-dir", type=Path, metavar="DIR",
                   help="batch: write DIR/NAME.results.mcap for each recording (default: the current folder)")
    p.add_argument("--jobs", type=options.count, default=1, metavar="N",
                   help="batch: replay N recordings at once in local processes (default 1)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="batch: replay on the Dask cluster at ADDRESS, one task per recording")
    p.add_argument("--start", type=options.seconds, metavar="S", help="start, seconds from the recording's start")
    p.add_argument("--end", type=options.duration, metavar="S", help="end, seconds from the recording's start")
    p.add_argument("--chunk-ms", type=options.positive, metavar="MS",
                   help=f"processing chunk in milliseconds of recording, at most {MAX_CHUNK_MS:g} "
                        f"(default: the shortest of the chains' own, {CHAINS_CHUNK_MS}; "
                        f"{DEFAULT_CHUNK_MS:g} with --realtime or --follow); results do not depend on it")
    p.add_argument("--topics", nargs="+", metavar="GLOB", help="write only the result topics that match")
    p.add_argument("--raw", action="store_true", help="also write the raw input signals")
    p.add_argument("--compression", choices=["none", "lz4", "zstd"], default="lz4",
                   help="compression of the results file's chunks (default lz4: fast; zstd: "
                        "smaller, slower to write)")
    p.add_argument("--threads", type=options.count, metavar="N",
                   help="threads per replay (default: the cores available): 2 or more read the "
                        "recording ahead and write the results behind the chains; results do "
                        "not depend on it")
    p.add_argument("--reading", choices=["smoothed", "causal"],
                   help="what /torque/* carries: the smoothed reading (lag_s late; the causal one "
                        "beside it under /torque/causal/*) or the causal one alone; default: the "
                        "rig's [torque] reading, causal with --follow or --realtime")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    rerun_options.add_arguments(p)
    replay_options.add_live_arguments(p)


def _batch(args) -> bool:
    from ..fanout import GLOB_CHARS
    return (len(args.recordings) > 1 or args.out_dir is not None or args.dask is not None
            or any(r.is_dir() or (not r.exists() and any(c in str(r) for c in GLOB_CHARS))
                   for r in args.recordings))


def _campaign(args) -> tuple[list[Path], list[Path]]:
    """The recordings of a batch and their results files (names must not collide)."""
    from ..batch import output_for
    from ..errors import UserError
    from ..fanout import find_recordings

    recordings = find_recordings(args.recordings, named=False)
    outputs = [output_for(r, args.out_dir) for r in recordings]
    seen: dict[Path, Path] = {}
    for r, o in zip(recordings, outputs):
        if o in seen:
            raise UserError(f"{r} and {seen[o]} would both write {o}: rename one")
        seen[o] = r
    return recordings, outputs


def paths(args):
    """Reads the recordings and the rig; writes the results (and the .rrd)."""
    from ..paths import Output

    if _batch(args):
        recordings, outputs = _campaign(args)
        outs = [Output(o, "--out-dir") for o in outputs]
        if args.out_dir is not None:   # a folder to be made holds no input
            outs = [Output(args.out_dir, "--out-dir", folder=True), *(outs if args.out_dir.is_dir() else [])]
        return [*recordings, args.rig], outs
    rec = args.recordings[0]
    out = args.out or Path(rec.stem + ".results.mcap")
    return [rec, args.rig], [Output(out, "--out" if args.out else "the default --out"),
                             Output(args.rerun, "--rerun") if args.rerun else None]


def _check(args) -> None:
    from ..errors import UserError
    from ..fanout import check_workers
    from ..rerun_options import check_arguments

    if args.chunk_ms is not None and args.chunk_ms > MAX_CHUNK_MS:
        raise UserError(f"--chunk-ms must be at most {MAX_CHUNK_MS:g}, got {args.chunk_ms:g}")
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise UserError(f"--end {args.end:g} is not after --start {args.start:g}")
    check_arguments(args)
    check_workers(args.jobs, args.dask)
    if _batch(args):
        live = [o for o in ("out", "rerun", "rerun_connect", "rerun_serve", "rerun_spawn",
                            "follow", "realtime") if getattr(args, o)]
        if live:
            raise UserError(f"--{live[0].replace('_', '-')} replays one recording; a batch "
                            "writes DIR/NAME.results.mcap (--out-dir)")
        if args.reading:
            raise UserError("--reading is for one recording; a batch replays each with its "
                            "rig's [torque] reading")
    elif args.jobs != 1 or args.dask:
        raise UserError("--jobs and --dask are for a batch of recordings")


def run(args) -> int:
    _check(args)
    if _batch(args):
        return _run_batch(args)
    return _run_one(args)


def _run_one(args) -> int:
    from ..errors import UserError
    from ..mcap_source import McapSource
    from ..plan import plan_replay
    from ..reliability import ReplayInterrupted
    from ..replay import check_request, replay, written_topics
    from ..rerun_options import RerunOutput

    rec = args.recordings[0]
    if not rec.exists() and not args.follow:
        raise UserError(f"{rec}: no such file")
    out = args.out or Path(rec.stem + ".results.mcap")
    command = shlex.join(["rotorscope", *sys.argv[1:]])
    if args.follow:
        from ..follow import wait_for_data
        wait_for_data(rec, args.follow_timeout)
    source = McapSource(rec)   # read once: planning and the replay share what it read
    plan = plan_replay(source, _rig(source, args.rig, args.reading
                                    or ("causal" if args.follow or args.realtime else None)))
    check_request(plan, None if args.follow else args.start, args.end, args.topics,
                  written_topics(plan, plan.stages(), args.raw), each=True)
    live = RerunOutput(args, plan, command=command)
    try:
        try:
            stats = replay(plan, out=out, start_s=args.start, end_s=args.end,
                           chunk_ms=args.chunk_ms, raw=args.raw, topics=args.topics,
                           command=command, quiet=args.quiet, compression=args.compression,
                           raw_sinks=live.sinks, realtime=args.realtime, follow=args.follow,
                           follow_timeout_s=args.follow_timeout, threads=args.threads)
        except ReplayInterrupted as e:
            print(f"rotorscope: {e.word}: {out} is finished and complete up to {e.complete_s:.3f} s "
                  "of recording", file=sys.stderr)
            return e.exit_status
        if not args.quiet:
            for line in stats.summary:
                print(line, file=sys.stderr)
            print(f"{out}: {stats.recording_s:.2f} s of recording in {stats.wall_s:.2f} s "
                  f"({stats.realtime_factor:.1f}x real time)", file=sys.stderr)
        live.finish()
    finally:
        live.stop()
    return 0


def _rig(source, rig_path: Path | None, reading: str | None):
    """The rig to replay ``source`` with (``--rig`` or the attachment), its ``[torque] reading``
    set to ``reading`` if given (the results file's rig says so)."""
    if reading is None:
        return rig_path
    import copy

    from ..plan import recording_rig
    from ..rig import dump_rig, parse_rig

    rig = recording_rig(source, rig_path)
    if rig.torque is None:
        return rig
    raw = copy.deepcopy(rig.raw)
    raw["torque"]["reading"] = reading
    return parse_rig(dump_rig(raw), f"the rig with [torque] reading = {reading!r}")


def _run_batch(args) -> int:
    from ..batch import replay_all, table

    recordings, outputs = _campaign(args)
    if args.out_dir is not None:
        args.out_dir.mkdir(parents=True, exist_ok=True)
    options = {"rig": None if args.rig is None else str(args.rig.resolve()), "start_s": args.start,
               "end_s": args.end, "chunk_ms": args.chunk_ms, "topics": args.topics,
               "raw": args.raw, "compression": args.compression, "threads": args.threads,
               "command": shlex.join(["rotorscope", *sys.argv[1:]])}
    where = f" on Dask at {args.dask}" if args.dask else f" with {args.jobs} jobs" if args.jobs > 1 else ""
    print(f"replay: {len(recordings)} recordings{where}", file=sys.stderr)
    finished = []

    def on_done(k: int, row: dict) -> None:
        finished.append(k)
        if not args.quiet:
            print(f"replay: [{len(finished)}/{len(recordings)}] {recordings[k].name}: {row['status']}",
                  file=sys.stderr, flush=True)

    rows = replay_all(recordings, outputs, options, jobs=args.jobs, dask=args.dask, on_done=on_done)
    print(table(rows))
    bad = [Path(r["recording"]).name for r in rows if r["status"] != "ok"]
    if bad:
        print(f"replay: {len(bad)} of {len(rows)} recordings failed or were damaged: {', '.join(bad)}")
        return 1
    print(f"replay: {len(rows)} recordings replayed")
    return 0
