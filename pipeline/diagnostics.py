"""Problems found in a recording, as structured records.

The source (damaged file, gaps, overlaps, rate changes, channels that end early) and the
sample-quality checks (non-finite, flat, clipped samples) report each problem as one
:class:`Diagnostic`: what (``kind``), where (``topic``, recording time ``t_ns`` and
``duration_ns``), how much (``samples``) and one line of detail. ``rotorscope replay`` prints
each as one line on stderr and writes it to the results MCAP topic ``/diagnostics``
(message encoding ``json``, schema :data:`DIAGNOSTIC_SCHEMA`, ``log_time`` = ``t_ns``).
Neighbouring problems of one kind on one topic are merged by :class:`Coalescer`, so that a
clipped carrier gives one line per clipped stretch, not one per clipped peak.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Callable

from .chunk import NS_PER_S
from .errors import printable

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTIC_SCHEMA_NAME = "rotorscope.Diagnostic"

#: every kind of problem, with what the reader of the results should know about it
KINDS = {
    "unfinished": "no summary or footer (a writer that did not finish): read linearly",
    "truncated": "the file ends inside a record; what came before it is read",
    "corrupt": "a damaged record (bad CRC, undecodable chunk, garbage bytes): skipped",
    "bad_message": "a message that does not decode as its schema: skipped",
    "gap": "samples missing on a channel's grid: the chains re-acquire after it",
    "overlap": "samples that repeat time already read (duplicated or out-of-order data): dropped",
    "reordered": "data stored out of time order in the file: delivered in time order",
    "rate_change": "messages whose rate differs from the channel's first rate: dropped",
    "rate_mismatch": "inputs of one chain at different rates: that chain is not run",
    "ended_early": "a channel whose data stops before the recording's end",
    "no_data": "a channel with no message",
    "nonfinite": "NaN or infinite samples: delivered as NaN",
    "flat": "a run of identical samples (stuck sensor): delivered as NaN",
    "clipped": "samples sitting at the channel's extreme value (saturated input): delivered as NaN",
    "cannot_measure": "a chain cannot measure over a stretch (no lock, no line): its outputs there are NaN and flagged",
    "dropped": "events a chain discarded, left unnumbered or without a value (more than its limit in a second)",
    "rig_mismatch": "a rig value the data contradict: the chain says which it used",
}

DIAGNOSTIC_SCHEMA = json.dumps({
    "title": DIAGNOSTIC_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "kind": {"type": "string", "enum": sorted(KINDS)},
        "topic": {"type": "string", "description": "channel concerned, '' for the whole file"},
        "t_ns": {"type": "integer", "description": "start, ns on the recording clock"},
        "duration_ns": {"type": "integer", "description": "span of the problem, ns"},
        "samples": {"type": "integer", "description": "samples missing, dropped or marked NaN"},
        "time_s": {"type": "number", "description": "start, seconds from the recording origin"},
        "detail": {"type": "string"},
    },
    "required": ["kind", "topic", "t_ns", "duration_ns", "samples", "detail"],
}).encode()


@dataclass(frozen=True)
class Diagnostic:
    """One problem: ``kind`` (a key of :data:`KINDS`) on ``topic`` from ``t_ns`` for ``duration_ns``."""

    kind: str
    topic: str
    t_ns: int
    detail: str
    duration_ns: int = 0
    samples: int = 0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown diagnostic kind {self.kind!r}")

    def time_s(self, origin_ns: int | None) -> float:
        return (self.t_ns - (origin_ns or 0)) / NS_PER_S

    def line(self, origin_ns: int | None) -> str:
        """The one stderr line: ``rotorscope: gap: /tach1/raw at 1.234567 s: ...``."""
        where = f"{self.topic} " if self.topic else ""
        return printable(f"rotorscope: {self.kind}: {where}at {self.time_s(origin_ns):.6f} s: {self.detail}")

    def to_json(self, origin_ns: int | None) -> bytes:
        d = asdict(self)
        d["time_s"] = self.time_s(origin_ns)
        return json.dumps(d).encode()

    @staticmethod
    def from_json(data: bytes) -> "Diagnostic":
        d = json.loads(data)
        d.pop("time_s", None)
        return Diagnostic(**d)


Report = Callable[[Diagnostic], None]

#: problems of one kind on one topic starting within this of the open one's end are merged: a
#: clipped carrier is one problem per clipped stretch, not one per clipped peak
MERGE_NS = NS_PER_S // 10


class Coalescer:
    """Merges problems of one kind on one topic that start within ``merge_ns`` of the open one's end.

    ``add`` keeps a problem open while neighbours keep arriving; it is reported when a later one
    lies further away, or at :meth:`flush`. ``describe(n_merged, samples, duration_s)`` gives
    the detail line of a merged problem.
    """

    def __init__(self, report: Report, merge_ns: int = MERGE_NS):
        self.report, self.merge_ns = report, merge_ns
        self._open: dict[tuple[str, str], list] = {}

    def add(self, kind: str, topic: str, t_ns: int, duration_ns: int, samples: int,
            describe: Callable[[int, int, float], str]) -> None:
        key = (kind, topic)
        cur = self._open.get(key)
        if cur is not None and t_ns <= cur[1] + self.merge_ns:
            cur[1] = max(cur[1], t_ns + duration_ns)
            cur[2] += 1
            cur[3] += samples
            cur[4] = describe
            return
        if cur is not None:
            self._emit(key, cur)
        self._open[key] = [t_ns, t_ns + duration_ns, 1, samples, describe]

    def note(self, kind: str, topic: str, t_ns: int, detail: str, duration_ns: int = 0,
             samples: int = 0) -> None:
        """:meth:`add` with the usual detail: ``detail`` alone, or how often, then the last one."""
        def describe(n, m, d, detail=detail):
            return detail if n == 1 else f"{n} times over {d:.3f} s ({m} samples), the last: {detail}"
        self.add(kind, topic, t_ns, duration_ns, samples, describe)

    def expire(self, now_ns: int) -> None:
        """Report the open problems that ended more than ``merge_ns`` before ``now_ns``."""
        for key in [k for k, cur in self._open.items() if cur[1] + self.merge_ns < now_ns]:
            self._emit(key, self._open.pop(key))

    def flush(self, topic: str | None = None) -> None:
        """Report the open problems (of ``topic`` only, if given), in time order."""
        keys = [k for k in self._open if topic is None or k[1] == topic]
        for key in sorted(keys, key=lambda k: self._open[k][0]):
            self._emit(key, self._open.pop(key))

    def _emit(self, key, cur) -> None:
        (kind, topic), (t0, t1, n, samples, describe) = key, cur
        self.report(Diagnostic(kind, topic, t0, describe(n, samples, (t1 - t0) / NS_PER_S),
                               t1 - t0, samples))


__all__ = ["Coalescer", "DIAGNOSTICS_TOPIC", "DIAGNOSTIC_SCHEMA", "DIAGNOSTIC_SCHEMA_NAME",
           "Diagnostic", "KINDS", "Report", "printable"]
