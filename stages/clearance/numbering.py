"""Stage: blade numbers, revolutions and the code difference ΔC = C̄_II - C_I (seed 001 eq. 9)."""

from __future__ import annotations

import math

import numpy as np

from pipeline import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from pipeline import EventChunk, Stage
from pipeline.rig import ProbeRig
from pipeline.settings import settings_record, state_record

from . import flags as F
from .settings import NumberingSettings

WARMUP = 4              # passages whose three intervals give the first blade period (their median)
PITCH_TOLERANCE = 0.25  # a passage further than this (pitches) off the blade positions is spurious
RESTART_AFTER = 3       # this many spurious steps in a row mean the period itself was wrong

#: settings of :func:`number_kernel` (from the rig and :class:`.settings.NumberingSettings`)
NUMBER_SETTINGS = np.dtype([
    ("blades", np.int64),      # N, blades on the rotor
    ("use_opr", np.int64),     # 1: number from the once-per-revolution pulse (else from timing)
    ("blade0", np.float64),    # blade 0 passes this many pitches after the pulse
], align=True)

#: state of :func:`number_kernel`
NUMBER_STATE = np.dtype([
    ("seen", np.int64),                     # passages seen, up to WARMUP
    ("first", np.float64, (WARMUP,)),       # positions of the first WARMUP passages
    ("last_pos", np.float64),               # position of the last passage kept
    ("period", np.float64),                 # T_blade, samples (0: not measured yet)
    ("blade", np.int64),                    # blade and revolution of the last numbered passage
    ("revolution", np.int64),               # (-1: none yet)
    ("off_pitch", np.int64),                # spurious steps lately, in halves: +2 each, -1 per good step
], align=True)


def number_settings(probe: ProbeRig) -> np.void:
    """The kernel's settings record of ``probe``."""
    return settings_record(NUMBER_SETTINGS, blades=probe.blades, use_opr=probe.opr_topic is not None,
                           blade0=probe.setting(NumberingSettings).opr_blade0_pitches)


def new_state() -> np.void:
    """The numbering's state before any passage."""
    return state_record(NUMBER_STATE, first=np.nan, last_pos=np.nan, blade=-1, revolution=-1)


@njit(cache=True, nogil=True)
def number_kernel(pos, opr_ref, opr_period, opr_count, prm, st):
    """Blade number and revolution of each passage, and whether to keep it.

    With the once-per-revolution pulse: blade = round((t − t_opr)/T_rev·N − blade0) (a missed
    or doubled detection cannot shift the others). Without it: the first blade seen is blade 0
    and each passage advances by round(Δt/T_blade), so a missed passage or a gap in the input
    skips the right number of blades. T_blade starts as the median of the first three intervals
    (the first WARMUP − 1 passages stay unnumbered) and is then averaged over about a
    revolution.

    Parameters
    ----------
    pos : ndarray of float64
        Fitted passage positions, samples of the global grid, increasing.
    opr_ref, opr_period, opr_count : ndarray of float64
        The last once-per-revolution edge before each passage, the revolution period then and
        the edge's revolution count from 1 (NaN: none); read only if ``prm["use_opr"]``.
    prm : NUMBER_SETTINGS record
    st : NUMBER_STATE record
        Updated: every field.

    Returns
    -------
    blade : ndarray of int32
        Blade number (−1: unnumbered).
    revolution : ndarray of int64
        Revolution (−1: unnumbered).
    keep : ndarray of bool
        False for a doubled or spurious detection (one more than PITCH_TOLERANCE off the blade
        positions, or a repeat of the previous blade).
    """
    blades = prm["blades"]
    n = len(pos)
    blade = np.full(n, -1, dtype=np.int32)
    rev = np.full(n, -1, dtype=np.int64)
    keep = np.ones(n, dtype=np.bool_)
    for e in range(n):
        p = pos[e]
        seen = st["seen"]
        k = 0
        if seen < WARMUP:
            st["first"][seen] = p
            st["seen"] = seen + 1
            if seen + 1 == WARMUP:
                first = st["first"]
                d1, d2, d3 = first[1] - first[0], first[2] - first[1], first[3] - first[2]
                st["period"] = max(min(d1, d2), min(max(d1, d2), d3))  # the median
                for d in (d1, d2, d3):
                    k += int(math.floor(d / st["period"] + 0.5))
                st["last_pos"] = p
            elif not prm["use_opr"]:
                continue
        else:
            dt = p - st["last_pos"]
            ratio = dt / st["period"]
            k = int(math.floor(ratio + 0.5))
            if abs(ratio - k) > PITCH_TOLERANCE:
                # far from a whole number of pitches: a spurious detection (dropped), unless such
                # steps keep coming: then the period itself was wrong (it started on a missed or
                # doubled passage)
                st["off_pitch"] += 2
                if st["off_pitch"] < 2 * RESTART_AFTER:
                    keep[e] = False
                    continue
                st["period"], st["off_pitch"], k = dt, 0, 1
            else:
                st["off_pitch"] = max(0, st["off_pitch"] - 1)
            if k == 0:
                keep[e] = False
                continue
            if k == 1:
                st["period"] += (dt - st["period"]) / blades
            st["last_pos"] = p
        if prm["use_opr"]:
            t_rev = opr_period[e]
            if t_rev != t_rev and st["period"] > 0:
                t_rev = st["period"] * blades
            if opr_ref[e] != opr_ref[e] or t_rev != t_rev:
                continue
            ph = (p - opr_ref[e]) / t_rev * blades - prm["blade0"]
            kk = int(math.floor(ph + 0.5))
            if abs(ph - kk) > PITCH_TOLERANCE:  # between two blade positions: a spurious detection
                keep[e] = False
                continue
            r = int(opr_count[e]) - 1 + kk // blades
            b = kk % blades
            if r == st["revolution"] and b == st["blade"]:
                keep[e] = False
                continue
            blade[e], rev[e] = b, r
            st["blade"], st["revolution"] = b, r
        else:
            b = st["blade"] + k if seen >= WARMUP else k
            st["revolution"] = (st["revolution"] if seen >= WARMUP else 0) + b // blades
            st["blade"] = b % blades
            blade[e], rev[e] = st["blade"], st["revolution"]
    return blade, rev, keep


class BladeNumbering(Stage):
    """``/clearance/<p>/blade_extremes`` -> ``/clearance/<p>/delta_code``.

    Numbers the passages (from the once-per-revolution pulse if the rig has one, else from the
    first blade seen), drops doubled detections, and forms C̄_II (the mean of the gap codes on
    both sides of the blade, which follows a drifting baseline without lag) and ΔC.
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs, self.outputs = (f"{p}/blade_extremes",), (f"{p}/delta_code",)
        self.settings = number_settings(probe)
        self.state = new_state()

    def process(self, ev: EventChunk) -> list:
        f = ev.fields
        pos = f["index"].astype(np.float64) + f["frac"]
        blade, rev, keep = number_kernel(pos, f["opr_ref"], f["opr_period"], f["opr_count"],
                                         self.settings, self.state)
        flags = f["flags"] | np.where(blade < 0, F.UNNUMBERED, 0)
        # in the file: t_ns, blade, revolution, delta_code; the codes travel on in memory only
        cols = {"index": f["index"], "blade": blade, "revolution": rev,
                "delta_code": f["gap_mean"] - f["code_blade"], "c_blade": f["code_blade"],
                "c_gap": f["gap_mean"], "gap_before": f["gap_before"], "gap_after": f["gap_after"],
                "flags": flags}
        return [EventChunk(self.outputs[0], {k: v[keep] for k, v in cols.items()}, ev.rate_hz, ev.stop,
                           "BladePassages", ev.origin_ns, "code")]
