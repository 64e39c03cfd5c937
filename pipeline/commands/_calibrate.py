"""What the two ``calibrate`` commands share: a recording and a rig in, a rig file out.

Each chain's calibration (its ``ChainSpec.calibrate``) measures new values for its sections'
tables; the rig is written with them once the result validates, with a line per section.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path
from typing import Any, Callable


def add_arguments(p, recording_help: str, out_help: str) -> None:
    p.add_argument("recording", type=Path, help=recording_help)
    p.add_argument("--rig", type=Path, help="rig file to start from (default: the recording's rig.toml)")
    p.add_argument("--out", type=Path, required=True, metavar="RIG_OUT", help=out_help)


def paths(args):
    """Reads the recording and the rig; writes the rig file."""
    from ..paths import Output
    return [args.recording, args.rig], [Output(args.out, "--out")]


def calibrate(args, chain: str, sections: Callable[[Any], list], table: Callable[[dict, Any], dict],
              options: dict) -> int:
    """Calibrate ``sections(rig)`` of ``chain``; ``table(raw, section)`` is where a section's new
    values go in the rig's raw document."""
    from ..chains import spec
    from ..errors import UserError
    from ..mcap_source import McapSource
    from ..plan import recording_rig
    from ..rig import dump_rig, parse_rig

    if not args.recording.exists():
        raise UserError(f"{args.recording}: no such file")
    rig = recording_rig(McapSource(args.recording), args.rig)
    chosen = sections(rig)
    raw = copy.deepcopy(rig.raw)
    lines = []
    t0 = time.perf_counter()
    for k, section in enumerate(chosen):
        print(f"calibrate {chain}: [{k + 1}/{len(chosen)}] measuring from {args.recording.name}",
              file=sys.stderr, flush=True)
        updates, line = spec(chain).calibrate(section, args.recording, options)
        table(raw, section).update(updates)
        lines.append(line)
    text = dump_rig(raw)
    parse_rig(text, "the calibrated rig")  # the result must be a valid rig
    args.out.write_text(text, encoding="utf-8")
    for line in lines:
        print(f"{args.out}: {line}", file=sys.stderr)
    print(f"{args.out}: written ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0
