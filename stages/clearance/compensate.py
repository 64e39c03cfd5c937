"""Stage: the neighbour blades' influence compensated per revolution (the joint model of
:mod:`.response`), per-blade means, and the accounting of :mod:`.accounting`.

Each revolution's Δq of all blades is solved jointly: the blades' displacements from a uniform
pitch (stagger: the residuals of the revolution's passage times from a quadratic in the blade
slot, averaged per blade over SHIFT_REVOLUTIONS) times the shift kernel come off first, then
``u_b = Σ_k d_|k|·Δq_{b+k}`` with ``d`` the inverse of the reading kernel at the revolution's mean
clearance (both interpolated between the rig's ``[response]`` clearances), and the clearance is
read off the calibration at ``u_b``. A blade
not seen in the revolution (missed, or outside the input) is stood in for by its last Δq
(flagged NEIGHBOUR_FILLED); one never seen has no tip (no field), once a revolution has passed
whole (before, in the first revolution the recording cuts, by the revolution's mean). Passages without a number
or without a response in the rig keep their uncorrected reading (NOT_COMPENSATED).
"""

from __future__ import annotations

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from pipeline import EventChunk, Stage
from pipeline.rig import ProbeRig
from pipeline.settings import settings_record, state_record

from . import flags as F
from .accounting import PassageAccount
from .estimate import calibration_inverse, pchip_eval
from .response import inverse_table
from .settings import EstimateSettings, Response

#: columns of the uncorrected passages the stage holds while their revolution is incomplete
COLUMNS = ("index", "frac", "blade", "revolution", "c_blade", "c_gap", "dc", "clearance_mm",
           "flags", "dq", "doubled", "spurious")

BLOCK_BATCH_S = 1.0      # the per-block topics go out when their rows span this much recording
SHIFT_REVOLUTIONS = 16   # a blade's displacement: the mean of its last revolutions' (exponential)
SHIFT_MIN_BLADES = 4     # a revolution with fewer passages gives no displacements

#: settings of :func:`compensate_kernel` and :func:`block_mean_kernel` (np.record)
COMPENSATE_SETTINGS = np.dtype((np.record, [
    ("blades", np.int64),            # N, blades on the rotor
    ("compensate", np.int64),        # 1: the rig has a response (and a calibration)
    ("revs_per_block", np.int64),    # per-blade means over blocks of this many revolutions
]))
#: state of :func:`block_mean_kernel` (with one BLADE_SUMS per blade)
BLOCK_STATE = np.dtype((np.record, [
    ("block", np.int64),       # the open block of revolutions (-1: none yet)
    ("last_index", np.int64),  # sample of its last passage
]))
#: one blade's sums in the open block
BLADE_SUMS = np.dtype([("clearance", np.float64), ("correction", np.float64), ("delta_code", np.float64),
                       ("count", np.int64)])
#: one row of /response: tap k of the kernel at a revolution
RESPONSE_ROW = np.dtype([("index", np.int64), ("blade", np.int32), ("revolution", np.int64),
                         ("clearance", np.float64), ("kappa", np.float64)])
#: one blade's means over a block of revolutions
BLADE_MEAN = np.dtype([("index", np.int64), ("blade", np.int32), ("revolution", np.int64),
                       ("clearance", np.float64), ("correction", np.float64), ("delta_code", np.float64)])


@njit(cache=True, nogil=True)
def compensate_kernel(passages, settings, blades_state, table, cal):
    """Clearances of whole revolutions of passages, each solved jointly.

    Parameters
    ----------
    passages : tuple of ndarray
        Of each passage: blade and revolution (blade −1: unnumbered; revolutions in order),
        the uncorrected Δq (NaN: none), the position (samples of the global grid), the
        uncorrected clearance and the flags.
    settings : ndarray of one COMPENSATE_SETTINGS record
    blades_state : tuple of ndarray
        Each blade's last Δq and its displacement, pitches (NaN: never seen), and the number of
        revolutions solved (one int64); updated.
    table : tuple of ndarray
        The response's clearances (m,), the inverse kernels at them (m, D + 1) and the shift
        kernels σ_1 … (m, K).
    cal : tuple of ndarray
        The calibration's PCHIP (breaks, coefs) of clearance against Δq.

    Returns
    -------
    clearance : ndarray of float64
        The compensated clearance (NaN: no Δq, or outside the calibration); unnumbered
        passages keep their uncorrected one.
    flags : ndarray of int64
        The flags, with NEIGHBOUR_FILLED, OUT_OF_RANGE and NOT_COMPENSATED where they apply.
    mean_mm : ndarray of float64
        The clearance of each passage's revolution (its mean Δq through the calibration).
    """
    blade, rev, dq, pos, y0, flags0 = passages
    n_blades = settings[0].blades
    last_dq, shift, solved = blades_state
    ys, inv, sigma_rows = table
    breaks, coefs = cal
    n = len(blade)
    y = np.full(n, np.nan)
    flags = flags0 & ~F.OUT_OF_RANGE
    mean_mm = np.full(n, np.nan)
    members = np.empty(n, dtype=np.int64)
    seen = np.zeros(n_blades, dtype=np.bool_)
    d = np.empty(inv.shape[1])
    sigma = np.empty(sigma_rows.shape[1])
    corrected = np.empty(n_blades)
    e = 0
    while e < n:
        if blade[e] < 0:
            y[e], flags[e] = y0[e], flags0[e] | F.NOT_COMPENSATED
            e += 1
            continue
        m, j, r = 0, e, rev[e]
        seen[:] = False
        total, count = 0.0, 0
        while j < n and (blade[j] < 0 or rev[j] == r):
            if blade[j] < 0:
                y[j], flags[j] = y0[j], flags0[j] | F.NOT_COMPENSATED
            else:
                members[m] = j
                m += 1
                if dq[j] == dq[j]:
                    last_dq[blade[j]] = dq[j]
                    seen[blade[j]] = True
                    total += dq[j]
                    count += 1
            j += 1
        e = j
        if count == 0:
            continue
        mean_dq = total / count
        solved[0] += 1
        ybar = pchip_eval(min(max(mean_dq, breaks[0]), breaks[-1]), breaks, coefs)
        _interpolate_rows(ybar, ys, inv, d)
        _interpolate_rows(ybar, ys, sigma_rows, sigma)
        _displacements(members[:m], blade, pos, n_blades, shift)
        filled = 0
        for b in range(n_blades):
            if not seen[b]:
                filled = F.NEIGHBOUR_FILLED
            # never seen: no tip (no field) once a whole revolution has passed; before, not yet seen
            v = last_dq[b] if last_dq[b] == last_dq[b] else (0.0 if solved[0] >= 2 else mean_dq)
            for k in range(1, len(sigma) + 1):   # the neighbours' displacements' share
                up, down = shift[(b + k) % n_blades], shift[(b - k) % n_blades]
                v -= mean_dq * sigma[k - 1] * ((up if up == up else 0.0) - (down if down == down else 0.0))
            corrected[b] = v
        for i in range(m):
            p = members[i]
            mean_mm[p] = ybar
            flags[p] |= filled
            if dq[p] != dq[p]:
                continue
            b = blade[p]
            u = 0.0
            for k in range(-len(d) + 1, len(d)):
                u += d[abs(k)] * corrected[(b + k) % n_blades]
            y[p] = pchip_eval(u, breaks, coefs)
            if y[p] != y[p]:
                flags[p] |= F.OUT_OF_RANGE
    return y, flags, mean_mm


@njit(cache=True, nogil=True)
def _displacements(members, blade, pos, n_blades, shift):
    """Update each blade's displacement (pitches) from a revolution's passages: the residuals of
    their positions from the least-squares quadratic in the blade slot (the slot: blades after
    the revolution's first passage), averaged over SHIFT_REVOLUTIONS."""
    m = len(members)
    if m < SHIFT_MIN_BLADES:
        return
    b0 = blade[members[0]]
    s = np.zeros(5)
    r = np.zeros(3)
    for i in range(m):
        x = float((blade[members[i]] - b0) % n_blades)
        p = pos[members[i]] - pos[members[0]]
        xk = 1.0
        for k in range(5):
            s[k] += xk
            if k < 3:
                r[k] += p * xk
            xk *= x
    # the normal equations [s0 s1 s2; s1 s2 s3; s2 s3 s4]·c = r, by Cramer's rule
    det = s[0] * (s[2] * s[4] - s[3] * s[3]) - s[1] * (s[1] * s[4] - s[3] * s[2]) + s[2] * (s[1] * s[3] - s[2] * s[2])
    if det == 0.0:
        return
    c0 = (r[0] * (s[2] * s[4] - s[3] * s[3]) - s[1] * (r[1] * s[4] - s[3] * r[2]) + s[2] * (r[1] * s[3] - s[2] * r[2])) / det
    c1 = (s[0] * (r[1] * s[4] - s[3] * r[2]) - r[0] * (s[1] * s[4] - s[3] * s[2]) + s[2] * (s[1] * r[2] - r[1] * s[2])) / det
    c2 = (s[0] * (s[2] * r[2] - r[1] * s[3]) - s[1] * (s[1] * r[2] - r[1] * s[2]) + r[0] * (s[1] * s[3] - s[2] * s[2])) / det
    gain = 1.0 / SHIFT_REVOLUTIONS
    for i in range(m):
        x = float((blade[members[i]] - b0) % n_blades)
        slope = c1 + 2.0 * c2 * x                     # samples per pitch there
        dz = (pos[members[i]] - pos[members[0]] - (c0 + c1 * x + c2 * x * x)) / slope
        b = blade[members[i]]
        shift[b] = dz if shift[b] != shift[b] else shift[b] + gain * (dz - shift[b])


@njit(cache=True, nogil=True)
def _interpolate_rows(x, xs, rows, out):
    """``out`` = the rows of ``rows`` interpolated linearly at ``x`` between the increasing
    ``xs`` (the end rows outside them)."""
    j = np.searchsorted(xs, x) - 1
    if j < 0 or len(xs) == 1:
        out[:] = rows[0]
    elif j >= len(xs) - 1:
        out[:] = rows[len(xs) - 1]
    else:
        w = (x - xs[j]) / (xs[j + 1] - xs[j])
        out[:] = (1.0 - w) * rows[j] + w * rows[j + 1]


@njit(cache=True, nogil=True)
def response_rows(index, rev, mean_mm, ys, kernels, settings):
    """The reading kernel κ_0, κ_1, … (interpolated at the revolution's clearance ``mean_mm``
    between the rows of ``kernels`` at ``ys``) at the first passage of each revolution that
    begins a block (NaN clearance: none)."""
    revs = settings[0].revs_per_block
    taps = kernels.shape[1]
    n = len(index)
    out = np.empty((n // 2 + 1) * (taps + 1), RESPONSE_ROW)
    kappa = np.empty(taps)
    m = 0
    for e in range(n):
        if mean_mm[e] != mean_mm[e] or rev[e] % revs != 0 or (e > 0 and rev[e - 1] == rev[e]):
            continue
        _interpolate_rows(mean_mm[e], ys, kernels, kappa)
        for k in range(taps + 1):
            row = out[m]
            row["index"], row["blade"], row["revolution"], row["clearance"] = index[e], k, rev[e], mean_mm[e]
            row["kappa"] = 1.0 - 2.0 * kappa.sum() if k == 0 else kappa[k - 1]
            m += 1
    return out[:m]


@njit(cache=True, nogil=True)
def block_mean_kernel(index, blade, rev, values, settings, state, sums):
    """Per-blade means of clearance, its correction and ΔC over blocks of ``revs_per_block``
    revolutions.

    A block is emitted (one row per blade) when the first passage of a later block comes.

    Parameters
    ----------
    index, blade, rev : ndarray
        Sample index, blade and revolution of each passage (blade −1: unnumbered, left out).
    values : tuple of ndarray of float64
        Its clearance (NaN: left out), uncorrected clearance and ΔC.
    settings : ndarray of one COMPENSATE_SETTINGS record
        Reads ``blades`` and ``revs_per_block``.
    state : ndarray of one BLOCK_STATE record
        Updated: every field.
    sums : ndarray of BLADE_SUMS, one per blade
        The open block's sums; updated.

    Returns
    -------
    ndarray of BLADE_MEAN
        Per blade of each block closed: the block's last passage index, the blade, the block's
        first revolution and the means (NaN for a blade without a passage).
    """
    prm, st = settings[0], state[0]
    y, y0, dc = values
    blades, revs = prm.blades, prm.revs_per_block
    n = len(index)
    out = np.empty((n // blades + 2) * blades, BLADE_MEAN)
    m = 0
    for e in range(n):
        if blade[e] < 0:
            continue
        blk = rev[e] // revs
        if st.block != -(1 << 62) and blk != st.block:
            for b in range(blades):
                s = sums[b]
                row = out[m]
                row["index"] = st.last_index
                row["blade"] = b
                row["revolution"] = st.block * revs
                c = s["count"] if s["count"] > 0 else np.nan
                row["clearance"] = s["clearance"] / c
                row["correction"] = s["correction"] / c
                row["delta_code"] = s["delta_code"] / c
                s["clearance"] = 0.0
                s["correction"] = 0.0
                s["delta_code"] = 0.0
                s["count"] = 0
                m += 1
        st.block = blk
        st.last_index = index[e]
        if y[e] == y[e]:
            s = sums[blade[e]]
            s["clearance"] += y[e]
            s["correction"] += y[e] - y0[e] if y0[e] == y0[e] else 0.0
            s["delta_code"] += dc[e]
            s["count"] += 1
    return out[:m]


class NeighbourCompensation(Stage):
    """``/clearance/<p>/uncorrected`` -> ``/clearance/<p>/passages`` (the contract result: the
    compensated clearance); per blade, every block of ``summary_revolutions`` revolutions:
    ``/clearance/<p>/blade_mean`` (means of the compensated clearance and of ΔC) and
    ``/clearance/<p>/correction`` (the mean correction, compensated − uncorrected, mm);
    ``/clearance/<p>/response`` (the reading kernel at each block's first revolution: a row per
    tap k = 0, 1, … with ``blade`` = k, ``delta_code`` = κ_k, ``clearance_mm`` the revolution's
    clearance), these three in messages of BLOCK_BATCH_S of recording; ``dropped`` diagnostics
    (:mod:`.accounting`).
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs = (f"{p}/uncorrected",)
        self.outputs = (f"{p}/passages", f"{p}/correction", f"{p}/response", f"{p}/blade_mean")
        response = probe.settings.get(Response)
        self.cal = calibration_inverse(probe) if probe.calibration is not None else None
        on = response is not None and self.cal is not None
        self.settings = settings_record(COMPENSATE_SETTINGS, blades=probe.blades, compensate=on,
                                        revs_per_block=probe.setting(EstimateSettings).summary_revolutions).base
        if on:
            self.kernels = response.rows()
            self.table = (np.asarray(response.clearance_mm, float), inverse_table(list(self.kernels), probe.blades),
                          response.rows("shift"))
        self.blades_state = (np.full(probe.blades, np.nan), np.full(probe.blades, np.nan), np.zeros(1, np.int64))
        self.block = state_record(BLOCK_STATE, block=-(1 << 62)).base
        self.sums = np.zeros(probe.blades, BLADE_SUMS)
        self.queue: dict | None = None
        self.blocks = [np.empty(0, BLADE_MEAN), np.empty(0, RESPONSE_ROW)]   # per-block rows not yet emitted
        self.account = PassageAccount(self.outputs[0])
        self.last: EventChunk | None = None

    def process(self, ev: EventChunk) -> list:
        self.last = ev
        q = self.queue
        self.queue = {k: ev.fields[k] for k in COLUMNS} if q is None else \
            {k: np.concatenate((q[k], ev.fields[k])) for k in COLUMNS}
        blade, rev = self.queue["blade"], self.queue["revolution"]
        n = len(blade)
        if n and self.settings[0].compensate:   # hold the last revolution: it may go on
            numbered = np.flatnonzero(blade >= 0)
            if len(numbered):
                n = int(numbered[np.searchsorted(rev[numbered], rev[numbered[-1]])])
        return self._release(n, ev)

    def finish(self) -> list:
        if self.last is None:
            return []
        out = self._release(len(self.queue["index"]), self.last, final=True)
        return out + self.account.flush(self.last.rate_hz, self.last.origin_ns)

    def _release(self, n: int, ev: EventChunk, final: bool = False) -> list:
        h = {k: v[:n] for k, v in self.queue.items()}
        self.queue = {k: v[n:] for k, v in self.queue.items()}
        index, blade, rev = h["index"], h["blade"], h["revolution"]
        mean_mm = None
        if self.settings[0].compensate:
            y, flags, mean_mm = compensate_kernel(
                (blade, rev, h["dq"], index + h["frac"], h["clearance_mm"], h["flags"]), self.settings,
                self.blades_state, self.table, (self.cal.breaks, self.cal.coefs))
        else:
            y, flags = h["clearance_mm"], h["flags"] | F.NOT_COMPENSATED
        stop = int(self.queue["index"][0]) if len(self.queue["index"]) else ev.stop
        org, rate = ev.origin_ns, ev.rate_hz
        rows = block_mean_kernel(index, blade, rev, (y, h["clearance_mm"], h["dc"]), self.settings, self.block,
                                 self.sums)
        self.blocks = [np.concatenate((self.blocks[0], rows)),
                       np.concatenate((self.blocks[1], self._response(index, rev, mean_mm)))]
        out = [EventChunk(self.outputs[0], {"index": index, "blade": blade, "revolution": rev,
                                            "code_blade": h["c_blade"], "code_gap": h["c_gap"],
                                            "delta_code": h["dc"], "clearance_mm": y, "flags": flags},
                          rate, stop, "BladePassages", org, "mm")]
        out += self._per_block(stop, ev, final)
        counts = {"index": index, "blade": blade, "doubled": h["doubled"], "spurious": h["spurious"]}
        return out + self.account.add(counts, y, flags, rate, org, stop)

    def _per_block(self, stop: int, ev: EventChunk, final: bool) -> list:
        """The per-block rows (blade means and corrections, the response) held since the last
        time, once they span BLOCK_BATCH_S of recording (fewer, larger messages), or at the end."""
        rows, resp = self.blocks
        if not len(rows) or (not final and rows["index"][-1] - rows["index"][0] < BLOCK_BATCH_S * ev.rate_hz):
            return []
        self.blocks = [rows[:0], resp[:0]]
        rate, org = ev.rate_hz, ev.origin_ns
        per_blade = {"index": rows["index"].copy(), "blade": rows["blade"].copy(), "revolution": rows["revolution"].copy()}
        return [EventChunk(self.outputs[1], dict(per_blade, clearance_mm=rows["correction"].copy()), rate, stop,
                           "BladePassages", org, "mm"),
                EventChunk(self.outputs[2], {"index": resp["index"].copy(), "blade": resp["blade"].copy(),
                                             "revolution": resp["revolution"].copy(),
                                             "clearance_mm": resp["clearance"].copy(),
                                             "delta_code": resp["kappa"].copy()}, rate, stop, "BladePassages", org, ""),
                EventChunk(self.outputs[3], dict(per_blade, clearance_mm=rows["clearance"].copy(),
                                                 delta_code=rows["delta_code"].copy()), rate, stop, "BladePassages",
                           org, "mm")]

    def _response(self, index, rev, mean_mm) -> np.ndarray:
        """The kernel at the first passage of each block's first revolution (rows k = 0 …)."""
        if mean_mm is None:
            return np.empty(0, RESPONSE_ROW)
        return response_rows(index, rev, mean_mm, self.table[0], self.kernels, self.settings)
