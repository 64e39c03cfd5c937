"""Run every chain the rig describes over a recording; write results and intermediates."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..replay import DEFAULT_CHUNK_MS

NAME = "replay"
GROUP = None
HELP = "run every chain the rig describes over a recording"


def add_arguments(p) -> None:
    p.add_argument("recording", type=Path, help="bench recording (MCAP)")
    p.add_argument("--rig", type=Path, help="rig file (TOML); default: the recording's rig.toml attachment")
    p.add_argument("--out", type=Path, help="results MCAP (default: RECORDING.results.mcap in the current folder)")
    p.add_argument("--start", type=float, metavar="S", help="start, seconds from the recording's start")
    p.add_argument("--end", type=float, metavar="S", help="end, seconds from the recording's start")
    p.add_argument("--chunk-ms", type=float, default=DEFAULT_CHUNK_MS, metavar="MS",
                   help=f"processing chunk in milliseconds of recording (default {DEFAULT_CHUNK_MS:g}); results do not depend on it")
    p.add_argument("--topics", nargs="+", metavar="GLOB", help="write only the result topics that match")
    p.add_argument("--raw", action="store_true", help="also write the raw input signals")
    p.add_argument("--compression", choices=["none", "lz4", "zstd"], default="lz4")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    from .. import follow, rerun_options
    rerun_options.add_arguments(p)
    follow.add_arguments(p)


def run(args) -> int:
    from ..errors import UserError
    from ..replay import replay

    if args.chunk_ms <= 0:
        raise UserError("--chunk-ms must be positive")
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise UserError(f"--end {args.end} is not after --start {args.start}")
    if not args.recording.exists() and not args.follow:
        raise UserError(f"{args.recording}: no such file")
    out = args.out or Path(args.recording.stem + ".results.mcap")
    from ..plan import plan_replay
    from ..reliability import ReplayInterrupted
    from ..rerun_options import RerunOutput, check_arguments

    check_arguments(args)
    command = shlex.join(["rotorscope", *sys.argv[1:]])
    if args.follow:
        from ..follow import wait_for_data
        wait_for_data(args.recording, args.follow_timeout)
    plan = plan_replay(args.recording, args.rig)
    live = RerunOutput(args, plan, command=command)
    try:
        try:
            stats = replay(plan, out=out, start_s=args.start, end_s=args.end,
                           chunk_ms=args.chunk_ms, raw=args.raw, topics=args.topics,
                           command=command, quiet=args.quiet, compression=args.compression,
                           raw_sinks=live.sinks, realtime=args.realtime, follow=args.follow,
                           follow_timeout_s=args.follow_timeout)
        except ReplayInterrupted as e:
            print(f"rotorscope: interrupted: {out} is finished and complete up to {e.complete_s:.3f} s "
                  "of recording", file=sys.stderr)
            return 130
        if not args.quiet:
            print(f"{out}: {stats.recording_s:.2f} s of recording in {stats.wall_s:.2f} s "
                  f"({stats.realtime_factor:.1f}x real time)", file=sys.stderr)
        live.finish()
    finally:
        live.stop()
    return 0
