"""Batch replay of a campaign: many recordings, one results file each, one table at the end.

:func:`replay_one` replays one recording into its results file and returns a small summary
(picklable: it is what travels back from a worker process or a Dask task); it never raises, so
one damaged file never stops the others. :func:`replay_all` fans the recordings out
(:mod:`pipeline.fanout`, as ``regress`` does) and :func:`table` shows the summaries.

A recording **failed** when it could not be replayed at all (not an MCAP, no rig, a channel the
rig names is missing, nothing readable) and is **damaged** when the file itself was (truncated,
unfinished, corrupt records, undecodable messages): its results hold what could be trusted.
The share of valid outputs is the share of finite values over the contract's result topics
(outputs flagged invalid are NaN).
"""

from __future__ import annotations

import fnmatch
import io
from collections import Counter
from pathlib import Path
from typing import Callable

import numpy as np

from .chunk import EventChunk
from .fanout import fan_out
from .regress import CONTRACT_PATTERNS, EVENT_COLUMNS
from .regress_report import format_table

#: diagnostic kinds that mean the file itself was damaged
DAMAGE_KINDS = ("truncated", "unfinished", "corrupt", "bad_message")


class ValidShare:
    """A sink counting the finite values of the contract's result topics it is given."""

    def __init__(self):
        self.finite = self.total = 0
        self._chosen: dict[str, bool] = {}

    def write(self, item) -> None:
        ok = self._chosen.get(item.signal)
        if ok is None:
            ok = self._chosen[item.signal] = any(fnmatch.fnmatchcase(item.signal, p)
                                                 for p in CONTRACT_PATTERNS)
        if not ok or not len(item):
            return
        if isinstance(item, EventChunk):
            column = next((c for c in EVENT_COLUMNS if c in item.fields), None)
            if column is None:
                return
            x = item.fields[column]
        else:
            x = item.samples
        self.finite += int(np.count_nonzero(np.isfinite(x)))
        self.total += len(x)

    def close(self) -> None:
        pass

    @property
    def share(self) -> float | None:
        return self.finite / self.total if self.total else None


def replay_one(recording: str, out: str, options: dict) -> dict:
    """Replay ``recording`` into ``out`` (``options``: rig, start_s, end_s, chunk_ms, topics,
    raw, compression); its summary, or why it failed."""
    from .cli import error_line
    from .plan import plan_replay
    from .replay import replay

    row = {"recording": recording, "out": out, "status": "ok", "error": "", "duration_s": 0.0,
           "wall_s": 0.0, "valid": None, "problems": {}}
    valid = ValidShare()
    try:
        plan = plan_replay(recording, options.get("rig"))
        opts = {k: v for k, v in options.items() if k != "rig"}
        stats = replay(plan, out=out, sinks=[valid], quiet=True, stderr=io.StringIO(), **opts)
    except Exception as e:   # noqa: BLE001  (one recording's failure is its row, never the batch's)
        row.update(status="failed", error=error_line(e))
        return row
    row.update(duration_s=stats.recording_s, wall_s=stats.wall_s, valid=valid.share,
               problems=dict(stats.problems))
    damage = [k for k in DAMAGE_KINDS if k in stats.problems]
    if damage:
        row.update(status="damaged", error=", ".join(damage))
    return row


def output_for(recording: Path, out_dir: Path | None) -> Path:
    """``DIR/NAME.results.mcap`` (the current folder without ``out_dir``)."""
    return (out_dir or Path(".")) / f"{recording.stem}.results.mcap"


def replay_all(recordings: list[Path], outputs: list[Path], options: dict, *, jobs: int = 1,
               dask: str | None = None, on_done: Callable[[int, dict], None] | None = None) -> list[dict]:
    """:func:`replay_one` of every recording (absolute paths, so Dask workers find them)."""
    calls = [(str(r.resolve()), str(o.resolve()), options) for r, o in zip(recordings, outputs)]
    return fan_out(replay_one, calls, jobs=jobs, dask=dask, on_done=on_done)


def _problems(p: dict) -> str:
    return ", ".join(f"{k} {n}" for k, n in Counter(p).most_common()) or "-"


def table(rows: list[dict]) -> str:
    """One line per recording: duration, speed, share of valid outputs, problems, status."""
    lines = [["recording", "duration s", "speed", "valid", "problems", "status"]]
    for r in rows:
        speed = f"{r['duration_s'] / r['wall_s']:.1f}x" if r["wall_s"] > 0 else "-"
        valid = "-" if r["valid"] is None else f"{100 * r['valid']:.1f} %"
        status = r["status"] if not r["error"] else f"{r['status']}: {r['error']}"
        lines.append([Path(r["recording"]).name, f"{r['duration_s']:.2f}", speed, valid,
                      _problems(r["problems"]), status])
    return format_table(lines)


__all__ = ["DAMAGE_KINDS", "ValidShare", "output_for", "replay_all", "replay_one", "table"]
