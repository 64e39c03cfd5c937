"""Nothing dropped in silence: every passage a clearance chain discards, leaves unnumbered or
leaves without a value, counted with its reason.

The last stage of a probe's chain (:class:`.compensate.NeighbourCompensation`) counts, per second
of the recording's sample grid, the detections (the passages and the detections the numbering
dropped: doubled, or off the blade positions), the passages left unnumbered and those without a
clearance (by the flag that says why). When more than DROP_LIMIT of the detections of a second
are dropped, unnumbered or valueless, that second gives one ``dropped`` diagnostic (stderr and
``/diagnostics`` in a replay) saying how many and why. :func:`summary_lines` gives the replay
summary: detected / numbered / valued per probe.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from pipeline.chunk import NS_PER_S, index_to_ns
from pipeline.diagnostics import Diagnostic

from . import flags as F

DROP_LIMIT = 0.005  # a second with more than this share of its detections dropped, unnumbered or valueless
#: why a passage has no clearance, in the order the diagnostic names them
VALUELESS = (F.NO_CALIBRATION, F.OUT_OF_RANGE, F.NO_GAP)
REASON = {"doubled": "doubled detections dropped", "spurious": "detections off the blade positions dropped",
          "unnumbered": "unnumbered", F.NO_CALIBRATION: "without a value (no calibration)",
          F.OUT_OF_RANGE: "without a value (outside the calibration)",
          F.NO_GAP: "without a value (no gap code on either side)"}


#: the counts per second, in the columns of :func:`count_kernel`
COUNTED = ("passages", "doubled", "spurious", "unnumbered", "either", *VALUELESS, "valueless")


@njit(cache=True, nogil=True)
def count_kernel(index, blade, doubled, spurious, clearance, flags, per_s):
    """Per second of the grid (``per_s`` samples) from the first passage's: the counts of
    COUNTED. Returns (the first second, counts[second, column])."""
    n = len(index)
    if n == 0:
        return 0, np.zeros((0, len(COUNTED)), dtype=np.int64)
    first = index[0] // per_s
    out = np.zeros((index[n - 1] // per_s - first + 1, len(COUNTED)), dtype=np.int64)
    for e in range(n):
        r = index[e] // per_s - first
        valued = clearance[e] == clearance[e]
        out[r, 0] += 1
        out[r, 1] += doubled[e]
        out[r, 2] += spurious[e]
        out[r, 3] += blade[e] < 0
        out[r, 4] += blade[e] < 0 or not valued
        for k in range(len(VALUELESS)):
            out[r, 5 + k] += not valued and (flags[e] & VALUELESS[k]) == VALUELESS[k]
        out[r, 5 + len(VALUELESS)] += not valued
    return first, out


@dataclass
class PassageAccount:
    """Counts of one probe's passages per second of the sample grid, and in total."""

    topic: str
    totals: dict = field(default_factory=lambda: dict.fromkeys(("detections", "passages", "numbered",
                                                                "valued"), 0))
    _open: dict = field(default_factory=dict)   # second -> counts by reason

    def add(self, ev_cols: dict, clearance: np.ndarray, flags: np.ndarray, rate_hz: float,
            origin_ns: int, watermark: int) -> list[Diagnostic]:
        """Count passages (columns ``index``, ``blade``, ``doubled``, ``spurious``), their final
        ``clearance`` and ``flags``; returns the diagnostics of the seconds the ``watermark``
        (every passage before it is counted) closed."""
        per_s = int(round(rate_hz))
        first, sums = count_kernel(ev_cols["index"], ev_cols["blade"], ev_cols["doubled"], ev_cols["spurious"],
                                   clearance, flags, per_s)
        for r in range(len(sums)):
            if sums[r, 0]:
                cur = self._open.setdefault(first + r, dict.fromkeys(COUNTED, 0))
                for k, name in enumerate(COUNTED):
                    cur[name] += int(sums[r, k])
        total = sums.sum(axis=0)
        t = self.totals
        t["passages"] += int(total[0])
        t["detections"] += int(total[0] + total[1] + total[2])
        t["numbered"] += int(total[0] - total[3])
        t["valued"] += int(total[0] - total[-1])
        return self._close(lambda s: (s + 1) * per_s <= watermark, per_s, rate_hz, origin_ns)

    def flush(self, rate_hz: float, origin_ns: int) -> list[Diagnostic]:
        """The diagnostics of every second still open (the end of the recording)."""
        return self._close(lambda s: True, int(round(rate_hz)), rate_hz, origin_ns)

    def _close(self, done, per_s: int, rate_hz: float, origin_ns: int) -> list[Diagnostic]:
        out = []
        for s in sorted(k for k in self._open if done(k)):
            c = self._open.pop(s)
            detections = c["passages"] + c["doubled"] + c["spurious"]
            parts = [(c[k], REASON[k]) for k in ("doubled", "spurious", "unnumbered", *VALUELESS) if c[k]]
            bad = c["doubled"] + c["spurious"] + c["either"]
            if detections and bad > DROP_LIMIT * detections:
                t0 = index_to_ns(origin_ns, s * per_s, rate_hz)
                detail = (f"{bad} of {detections} passages in this second: "
                          + ", ".join(f"{n} {why}" for n, why in parts))
                out.append(Diagnostic("dropped", self.topic, t0, detail, NS_PER_S, bad))
        return out


def summary_lines(stages) -> list[str]:
    """One line per clearance probe of a replay's stages: passages detected, numbered and
    with a value (``rotorscope replay``'s summary)."""
    out = []
    for st in stages:
        account = getattr(st, "account", None)
        if isinstance(account, PassageAccount):
            t = account.totals
            probe = account.topic.split("/")[2]
            out.append(f"probe {probe}: {t['detections']} passages detected, {t['passages']} kept, "
                       f"{t['numbered']} numbered, {t['valued']} with a clearance")
    return out
