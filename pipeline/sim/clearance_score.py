"""A clearance chain's passages scored against a simulated recording's truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_PER_BLADE = 3  # passages a blade needs for its mean error to count in the per-blade spread


@dataclass
class PassageScore:
    """A chain's passages scored against the truth (matched by time, within a quarter pitch)."""

    truth: int
    matched: int
    extra: int
    rms_um: float
    mean_um: float
    max_um: float
    valid: int                 # matched passages with a finite clearance
    blade_offset: int          # chain blade - truth blade (mod N), most common
    slips: int                 # numbered passages whose offset or revolution step differs
    unnumbered: int
    error_mm: np.ndarray       # per matched passage (NaN where the chain gave none)
    truth_index: np.ndarray    # index into the truth of each matched passage
    result_index: np.ndarray   # and the row of the result that matched it
    blade_std_um: float        # std over blades of each blade's mean error (per-blade systematic error)


def score_passages(result: dict[str, np.ndarray], truth: dict[str, np.ndarray], blades: int) -> PassageScore:
    """Match result passages (columns ``index``, ``blade``, ``revolution``, ``clearance_mm``, all on
    the code's sample grid) to the truth passages and measure errors and numbering slips."""
    ti, ri = truth["index"], result["index"]
    tol = max(1, int(np.median(np.diff(ti)) // 4)) if len(ti) > 1 else 1
    j = np.clip(np.searchsorted(ti, ri), 1, max(1, len(ti) - 1))
    j = np.where(np.abs(ti[j - 1] - ri) <= np.abs(ti[np.minimum(j, len(ti) - 1)] - ri), j - 1, j)
    ok = np.abs(ti[j] - ri) <= tol
    ok &= np.r_[True, j[1:] != j[:-1]]
    j = j[ok]
    err = result["clearance_mm"][ok] - truth["clearance_mm"][j]
    fin = np.isfinite(err)
    e = err[fin] * 1000
    b = result["blade"][ok]
    numbered = b >= 0
    off = (b - truth["blade"][j]) % blades
    mode = int(np.bincount(off[numbered]).argmax()) if numbered.any() else 0
    # revolution of the chain minus the truth's, after shifting the truth by the blade offset
    shifted = truth["revolution"][j] + (truth["blade"][j] + mode >= blades)
    dr = result["revolution"][ok] - shifted
    dr0 = int(np.bincount(dr[numbered] - dr[numbered].min()).argmax() + dr[numbered].min()) if numbered.any() else 0
    slips = int(np.sum(numbered & ((off != mode) | (dr != dr0))))
    tb = truth["blade"][j][fin]
    per_blade = [e[tb == b].mean() for b in np.unique(tb) if np.sum(tb == b) >= MIN_PER_BLADE]
    return PassageScore(len(ti), int(ok.sum()), int((~ok).sum()),
                        float(np.sqrt(np.mean(e ** 2))) if len(e) else np.nan,
                        float(np.mean(e)) if len(e) else np.nan, float(np.max(np.abs(e))) if len(e) else np.nan,
                        int(fin.sum()), mode, slips, int((~numbered).sum()), err, j, np.flatnonzero(ok),
                        float(np.std(per_blade)) if len(per_blade) > 1 else np.nan)
