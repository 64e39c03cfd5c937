"""Stage: blade numbers, revolutions and the code difference ΔC = C̄_II - C_I (seed 001 eq. 9),
over the kernels of :mod:`.numbering_kernel`."""

from __future__ import annotations

import math

import numpy as np

from pipeline import EventChunk, Stage
from pipeline.chunk import index_to_ns
from pipeline.diagnostics import Diagnostic
from pipeline.rig import ProbeRig
from pipeline.settings import settings_record, state_record

from . import flags as F
from .numbering_kernel import NUMBER_SETTINGS, NUMBER_STATE, WARMUP, learn_kernel, number_kernel
from .settings import NumberingSettings

HOLD_REVOLUTIONS = 8     # passages held while the pulse phase is learnt: at most this many revolutions'
PHASE_TOLERANCE = 0.1    # pitches: a rig's opr_blade0_pitches further than this from the data's is reported
#: the detector's columns the numbering reads and passes on
COLUMNS = ("index", "frac", "code_blade", "gap_mean", "gap_before", "gap_after", "flags", "opr_ref",
           "opr_period", "opr_period0", "opr_count")


def number_settings(probe: ProbeRig) -> np.ndarray:
    """The kernels' settings (one NUMBER_SETTINGS record) of ``probe``."""
    s = probe.setting(NumberingSettings)
    return settings_record(NUMBER_SETTINGS, blades=probe.blades, use_opr=probe.opr_topic is not None,
                           blade0=np.nan if s.opr_blade0_pitches is None else s.opr_blade0_pitches,
                           rotation=s.blade_rotation).base


def new_state() -> np.ndarray:
    """The numbering's state before any passage (one NUMBER_STATE record)."""
    nan = np.nan
    return state_record(NUMBER_STATE, first=nan, last_pos=nan, blade=-1, revolution=-1, phase=nan,
                        first_edge=nan, first_period=nan).base


class BladeNumbering(Stage):
    """``/clearance/<p>/blade_extremes`` -> ``/clearance/<p>/delta_code``.

    Numbers the passages (from the once-per-revolution pulse if the rig has one, its phase to
    the blades learnt from the data; else from the first blade seen), drops doubled and spurious
    detections (counting them: columns ``doubled`` and ``spurious`` at the next passage), and
    forms C̄_II (the mean of the gap codes on both sides of the blade, which follows a drifting
    baseline without lag) and ΔC. Passages are held back until the blade period (without the
    pulse) or the pulse phase is known, then numbered, those before the first pulse too. A rig's
    ``opr_blade0_pitches`` far from the data's phase gives one ``rig_mismatch`` diagnostic.
    """

    def __init__(self, probe: ProbeRig):
        p = f"/clearance/{probe.name}"
        self.inputs, self.outputs = (f"{p}/blade_extremes",), (f"{p}/delta_code",)
        self.settings = number_settings(probe)
        self.state = new_state()
        self.held: dict[str, np.ndarray] = {"index": np.empty(0, np.int64)}
        self.ready = False
        self.detections = 0     # every detection read, for the summary
        self.last: EventChunk | None = None

    def process(self, ev: EventChunk) -> list:
        f = ev.fields
        self.detections += len(ev)
        self.last = ev
        held = self.held
        self.held = {k: f[k] for k in COLUMNS} if not len(held["index"]) else \
            {k: np.concatenate((held[k], f[k])) for k in COLUMNS}
        out: list = []
        if not self.ready:
            out += self._learn({k: f[k] for k in COLUMNS}, ev)
        if not self.ready:
            return out + self._release(ev, self._overflow())
        return out + self._release(ev, len(self.held["index"]))

    def finish(self) -> list:
        """The passages still held (the phase or the blade period never became known) go on
        unnumbered."""
        if not len(self.held["index"]):
            return []
        return self._release(self.last, len(self.held["index"]))

    def _learn(self, f: dict, ev: EventChunk) -> list:
        """Learn the pulse phase (or wait for WARMUP passages without the pulse)."""
        prm = self.settings[0]
        if not prm.use_opr:
            self.ready = len(self.held["index"]) >= WARMUP
            return []
        pos = f["index"].astype(np.float64) + f["frac"]
        k = learn_kernel(pos, f["opr_ref"], f["opr_period"], f["opr_period0"], self.settings, self.state)
        if k < 0:
            return []
        self.ready = True
        st = self.state[0]
        if math.isnan(prm.blade0):
            return []
        miss = abs((st.phase - prm.blade0 + 0.5) % 1.0 - 0.5)
        if miss <= PHASE_TOLERANCE:
            return []
        t = index_to_ns(ev.origin_ns, int(f["index"][k - 1]), ev.rate_hz)
        return [Diagnostic("rig_mismatch", self.outputs[0], t,
                           f"opr_blade0_pitches = {prm.blade0:g}, but the blades pass {st.phase:.3f} pitch "
                           f"after the pulse ({miss:.2f} pitch off): blade 0 is the blade nearest "
                           f"{prm.blade0:g} pitch after it")]

    def _overflow(self) -> int:
        """While the phase is unknown: the held passages beyond HOLD_REVOLUTIONS revolutions'
        go on unnumbered (a pulse channel that stays silent must not hold everything)."""
        return max(0, len(self.held["index"]) - HOLD_REVOLUTIONS * int(self.settings[0].blades))

    def _release(self, ev: EventChunk, n: int) -> list:
        """Number (once the stage is ready) and emit the first ``n`` held passages; the rest
        stay held (the watermark stops at the first of them)."""
        h = {k: v[:n] for k, v in self.held.items()}
        self.held = {k: v[n:] for k, v in self.held.items()}
        index = h["index"]
        m = len(index)
        if self.ready:
            blade, rev, keep, doubled, spurious = number_kernel(
                index + h["frac"], h["opr_ref"], h["opr_period"], h["opr_period0"], h["opr_count"],
                self.settings, self.state)
        else:
            blade, rev = np.full(m, -1, np.int32), np.full(m, -1, np.int64)
            keep, doubled, spurious = np.ones(m, bool), np.zeros(m, np.int64), np.zeros(m, np.int64)
        flags = h["flags"] | np.where(blade < 0, F.UNNUMBERED, 0)
        # in the file: t_ns, blade, revolution, delta_code, flags; the rest travels on in memory
        cols = {"index": index, "frac": h["frac"], "blade": blade, "revolution": rev,
                "delta_code": h["gap_mean"] - h["code_blade"], "c_blade": h["code_blade"],
                "c_gap": h["gap_mean"], "gap_before": h["gap_before"], "gap_after": h["gap_after"],
                "flags": flags, "doubled": doubled, "spurious": spurious}
        stop = int(self.held["index"][0]) if len(self.held["index"]) else ev.stop
        if not keep.all():
            cols = {k: v[keep] for k, v in cols.items()}
        return [EventChunk(self.outputs[0], cols, ev.rate_hz, stop, "BladePassages", ev.origin_ns, "code")]
