"""Describe a recording: channels, rates, durations, gaps and the rig."""

from __future__ import annotations

import json
from pathlib import Path

NAME = "info"
GROUP = None
HELP = "channels, rates, durations, gaps and the rig of a recording"


def add_arguments(p) -> None:
    p.add_argument("recording", type=Path)
    p.add_argument("--json", action="store_true", help="machine-readable output")


def paths(args):
    return [args.recording], []


def run(args) -> int:
    from ..chains import describe_rig
    from ..describe import describe
    from ..diagnostics import printable
    from ..errors import UserError
    from ..rig import RigError, parse_rig

    if not args.recording.exists():
        raise UserError(f"{args.recording}: no such file")
    d = describe(args.recording)
    if args.json:
        print(json.dumps(d, indent=2, default=str))
        return 0
    lines = []
    read = ("" if d["indexed"] else f" ({d['index_problem']})" if d["index_problem"]
            else " (no summary: the file was not finished; read linearly)")
    lines.append(f"{d['path']}: {d['duration_s']:.3f} s, {len(d['channels'])} channels{read}")
    lines.append(f"  {'topic':<34} {'schema':<26} {'rate':>11} {'unit':<8} {'type':<5} "
                 f"{'samples':>10} {'msgs':>6} {'start s':>8} {'dur s':>8} gaps")
    for c in d["channels"]:
        rate = f"{c['rate_hz']:.0f} Hz" if c.get("rate_hz") and c["schema"] != "rotorscope.BladePassages" else ""
        gaps = c.get("gaps", [])
        gap_txt = str(len(gaps)) if not gaps else f"{len(gaps)} ({sum(g[1] for g in gaps)} samples)"
        lines.append(f"  {c['topic']:<34} {c['schema']:<26} {rate:>11} {c.get('unit', ''):<8} "
                     f"{_dtype(c.get('dtype', '')):<5} {c['samples']:>10} {c['messages']:>6} "
                     f"{c.get('start_s', 0.0):>8.3f} {c.get('duration_s', 0.0):>8.3f} {gap_txt}")
    for p in d.get("diagnostics", []):
        lines.append(f"  problem {p['kind']}: {p['topic'] or '(file)'} at {p['time_s']:.6f} s: {p['detail']}")
    for name, size in d["attachments"].items():
        lines.append(f"  attachment {name}: {size} bytes")
    for name, meta in d["metadata"].items():
        lines.append(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    if d["rig_text"] is not None:
        try:
            rig = parse_rig(d["rig_text"], "rig.toml")
            lines += [f"  rig {line}" for line in describe_rig(rig)]
        except RigError as e:
            lines.append(f"  rig: invalid: {e}")
    else:
        lines.append("  rig: none attached")
    print("\n".join(printable(line) for line in lines))
    return 0


def _dtype(s: str) -> str:
    return {"<f8": "f64", "<f4": "f32", "<i4": "i32"}.get(s, s)
