"""Phase difference of the two carriers: unwrapped ψ, twist δα = (ψ − ψ0)/n, shaft speed.

Each carrier's upward zero crossings (``crossings.py``) mark its teeth. At every tooth j of the
gearbox sensor the turbine sensor's tooth count is interpolated between its bracketing
crossings, giving ψ_j = 2π·(c2(t1_j) − j): continuous, never wrapped. ψ is averaged over the last
whole revolution (n teeth), which cancels the tooth-pitch errors of both wheels exactly for
errors interpolated linearly between teeth; the speed is 2π over the duration of the last
revolution. The 2π ambiguity is resolved once per acquisition, putting ψ within π of ψ0 (seed
000, eq. 16; [1]). With the wheels' tooth tables (``tooth_tables.py``) each single tooth's ψ is
corrected as well (``/torque/twist_tooth``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pipeline import Chunk, Stage
from pipeline.settings import settings_record, state_record
from pipeline.stage import Continuity

from . import flags as F
from .crossings import DETECTOR, amplitude_decay, detect, load, restarted, store
from .grid import float_samples, grid_range, output_period
from .settings import PhaseSettings
from .tooth_tables import TOOTH_ERRORS, align

PENDING = 8            # gearbox crossings waiting for the turbine crossing after them; more:
                       # the turbine sensor is silent
MAX_TOOTH_GAP = 2.0    # no crossing for 2 tooth periods at the least speed: the carrier is lost
SLIP_RAD = math.pi     # ψ jumping by more than half a tooth between teeth: a tooth was lost
RANGE_RAD = math.pi    # |ψ − ψ0| beyond half a tooth pitch is ambiguous (TWIST_RANGE)

#: the kernel's settings (records of type np.record, whose fields read by name in Python as in numba)
PHASE_SETTINGS = np.dtype((np.record, [
    ("teeth", np.int64),         # n
    ("rate_hz", np.float64),     # sample rate of the carriers
    ("psi0", np.float64),        # ψ at zero torque, rad
    ("amp_min", np.float64),     # least carrier amplitude, V
    ("decay", np.float64),       # per-sample decay of the detectors' amplitude
    ("max_gap", np.float64),     # samples without a crossing after which the carrier is lost
    ("speed_min", np.float64),   # least shaft speed for a twist, rad/s
    ("out_period", np.int64),    # input samples per output sample
]))

#: the kernel's state; crossing counts and the ring count restart at each acquisition
PHASE_STATE = np.dtype((np.record, [
    ("gearbox", DETECTOR),               # the gearbox carrier's crossing detector
    ("turbine", DETECTOR),               # the turbine carrier's
    ("count_gearbox", np.int64),         # gearbox crossings: the tooth index j of the last
    ("count_turbine", np.int64),         # turbine crossings
    ("t_turbine_prev", np.float64),      # the turbine crossing before the last, sample index
    ("t_turbine_last", np.float64),      # the last turbine crossing
    ("pending_n", np.int64),             # gearbox crossings waiting for their turbine bracket
    ("pending_t", np.float64, (PENDING,)),   # their times
    ("pending_j", np.int64, (PENDING,)),     # their tooth indices
    ("ring_n", np.int64),                # teeth in the revolution ring
    ("acquired", np.int64),              # 1 once a whole revolution is in
    ("wraps", np.int64),                 # turns of 2π added to ψ, fixed at the acquisition
    ("psi_rev", np.float64),             # ψ averaged over the last revolution, rad
    ("speed", np.float64),               # shaft speed over the last revolution, rad/s
    ("held_flags", np.int64),            # flags held until the next acquisition
    ("last_psi", np.float64),            # the last tooth's ψ_j before the wraps (slip check)
    ("align_gearbox", np.int64),         # rotation of the gearbox tooth table (−1: unknown)
    ("align_turbine", np.int64),         # of the turbine table
    ("psi_tooth", np.float64),           # the last tooth's ψ corrected by the tables, rad
]))

#: the per-tooth rings (length n+1; ``psi`` uses the first n)
TOOTH_RINGS = np.dtype((np.record, [
    ("psi", np.float64),         # ψ_j of the last n teeth, tooth j in slot j mod n
    ("t_gearbox", np.float64),   # gearbox crossing times, crossing i in slot i mod (n+1)
    ("t_turbine", np.float64),   # turbine crossing times, likewise
]))


def phase_settings(settings: PhaseSettings, teeth: int, psi0: float, fs: float,
                   out_rate_hz: float) -> np.void:
    """The kernel's PHASE_SETTINGS record for carriers sampled at ``fs``."""
    speed_min = settings.speed_min_rpm * 2 * math.pi / 60
    tooth_at_min = fs * 2 * math.pi / (teeth * speed_min)  # samples per tooth at the least speed
    return settings_record(PHASE_SETTINGS, teeth=teeth, rate_hz=fs, psi0=psi0,
                           amp_min=settings.carrier_min_v, decay=amplitude_decay(tooth_at_min),
                           max_gap=MAX_TOOTH_GAP * tooth_at_min, speed_min=speed_min,
                           out_period=output_period(fs, out_rate_hz))


@njit(cache=True, error_model="numpy")
def _reset_acquisition(st, bits):
    """Start a new acquisition: counts and rings empty, tables unaligned, ``bits`` held.

    Parameters
    ----------
    st : PHASE_STATE record
        Updated: ``count_*``, ``pending_n``, ``ring_n``, ``acquired``, ``align_*`` and
        ``held_flags`` (ORed with ``bits``).
    bits : int
        Flags of ``flags.py`` to hold until the next acquisition (0: none).
    """
    st.count_gearbox = 0
    st.count_turbine = 0
    st.pending_n = 0
    st.ring_n = 0
    st.acquired = 0
    st.align_gearbox = -1
    st.align_turbine = -1
    st.held_flags |= bits


@njit(cache=True, error_model="numpy")
def restart(st, start):
    """Before the first chunk and after a gap: crossings on both sides do not pair up.

    Parameters
    ----------
    st : PHASE_STATE record
        Updated: a new acquisition (``_reset_acquisition``), and both detectors' ``seen`` (0)
        and ``last_t`` (``start``).
    start : int
        Global index of the chunk's first sample.
    """
    _reset_acquisition(st, 0)
    st.gearbox.seen = 0
    st.turbine.seen = 0
    st.gearbox.last_t = start
    st.turbine.last_t = start


@njit(cache=True, error_model="numpy")
def _tooth(st, cfg, rings, tables, psi_raw, t1, frac):
    """One ψ_j: slip check, revolution ring, average and speed once a revolution is in.

    Parameters
    ----------
    st : PHASE_STATE record
        Updates ``last_psi``, ``ring_n``; once a revolution is in ``acquired``, ``wraps``,
        ``held_flags`` (at the acquisition), ``psi_rev``, ``speed``; with tables ``align_*`` and
        ``psi_tooth``. A slip starts a new acquisition instead.
    cfg : PHASE_SETTINGS record
    rings : TOOTH_RINGS array
        Writes this tooth's ``psi`` and ``t_gearbox``.
    tables : TOOTH_ERRORS array, len n or 0 (none)
        With tables, the tooth's own ψ is corrected too: each crossing's count moves by −e/2π of
        its tooth, the turbine sensor's interpolated at ``frac`` between its bracketing crossings.
    psi_raw : float
        ψ_j before the wraps, rad.
    t1 : float
        The gearbox crossing's time, sample index.
    frac : float
        Its position between the bracketing turbine crossings, 0 … 1.
    """
    teeth = cfg.teeth
    n_ring = st.ring_n
    if n_ring > 0 and abs(psi_raw - st.last_psi) > SLIP_RAD:
        _reset_acquisition(st, 0)  # a tooth was lost on one sensor: re-acquire
        return
    st.last_psi = psi_raw
    rings[n_ring % teeth].psi = psi_raw
    rings[n_ring % (teeth + 1)].t_gearbox = t1
    n_ring += 1
    st.ring_n = n_ring
    if n_ring >= teeth + 1:
        mean = 0.0
        for q in range(teeth):
            mean += rings[q].psi
        mean /= teeth
        if st.acquired == 0:
            st.wraps = int(np.round((cfg.psi0 - mean) / (2.0 * math.pi)))
            st.acquired = 1
            st.held_flags = 0
        st.psi_rev = mean + 2.0 * math.pi * st.wraps
        t_old = rings[n_ring % (teeth + 1)].t_gearbox  # the slot about to be overwritten: j − n
        st.speed = 2.0 * math.pi * cfg.rate_hz / (t1 - t_old)
        n2 = st.count_turbine  # the bracket is turbine crossings n2−2, n2−1
        if len(tables) and n2 >= teeth + 1:
            if st.align_gearbox < 0:
                st.align_gearbox = align(rings["t_gearbox"], n_ring - 1, tables["gearbox"])
                st.align_turbine = align(rings["t_turbine"], n2 - 1, tables["turbine"])
            m1, m2 = st.align_gearbox, st.align_turbine
            e1 = tables[(n_ring - 1 + m1) % teeth].gearbox
            e2 = ((1.0 - frac) * tables[(n2 - 2 + m2) % teeth].turbine
                  + frac * tables[(n2 - 1 + m2) % teeth].turbine)
            st.psi_tooth = psi_raw - e2 + e1 + 2.0 * math.pi * st.wraps


@njit(cache=True, error_model="numpy")
def _gearbox_crossing(st, t):
    """A gearbox tooth at time ``t`` (sample index) waits for the turbine crossing after it.

    Updates ``count_gearbox`` and ``pending_*`` of the PHASE_STATE record ``st``; when PENDING
    teeth already wait (the turbine sensor is silent) a new acquisition flagged NO_CARRIER.
    """
    st.count_gearbox += 1
    p = st.pending_n
    if p < PENDING:
        st.pending_t[p] = t
        st.pending_j[p] = st.count_gearbox
        st.pending_n = p + 1
    else:
        _reset_acquisition(st, F.NO_CARRIER)  # turbine sensor silent


@njit(cache=True, error_model="numpy")
def _turbine_crossing(st, cfg, rings, tables, t):
    """A turbine tooth at time ``t`` (sample index): each pending gearbox tooth it brackets with
    the turbine tooth before gives a ψ_j (``_tooth``); later ones keep waiting, earlier ones
    (no bracket) are dropped.

    Updates ``t_turbine_*``, ``count_turbine`` and ``pending_*`` of the PHASE_STATE record ``st``
    and the ring ``rings.t_turbine``, and what ``_tooth`` updates (``cfg``, ``tables`` as there).
    """
    st.t_turbine_prev = st.t_turbine_last
    st.t_turbine_last = t
    rings[st.count_turbine % (cfg.teeth + 1)].t_turbine = t
    st.count_turbine += 1
    if st.count_turbine >= 2:
        pend_t, pend_j = st.pending_t, st.pending_j
        keep = 0
        for q in range(st.pending_n):
            t1 = pend_t[q]
            if t1 >= st.t_turbine_last:
                pend_t[keep] = t1
                pend_j[keep] = pend_j[q]
                keep += 1
            elif t1 >= st.t_turbine_prev:
                frac = (t1 - st.t_turbine_prev) / (st.t_turbine_last - st.t_turbine_prev)
                psi_raw = 2.0 * math.pi * (st.count_turbine - 1.0 + frac - pend_j[q])
                _tooth(st, cfg, rings, tables, psi_raw, t1, frac)
        st.pending_n = keep


@njit(cache=True, error_model="numpy")
def phase_kernel(x1, x2, start, settings, state, rings, tables):
    """ψ, speed, twist and flags of aligned carriers on the output grid (eq. 16-17).

    Parameters
    ----------
    x1, x2 : ndarray of float32 or float64
        The gearbox and turbine carriers, the first samples at global index ``start``. NaN/Inf
        in either starts a new acquisition (BAD_SAMPLES).
    start : int
    settings : ndarray of one PHASE_SETTINGS record
    state : ndarray of one PHASE_STATE record
        Updated in place (every field).
    rings : TOOTH_RINGS array, len n+1
        Updated in place.
    tables : TOOTH_ERRORS array, len n or 0
        The wheels' tooth tables, or none.

    Returns
    -------
    psi, speed, twist, twist_tooth : ndarray of float64
        On the output grid (``index % out_period == 0``): the revolution mean ψ (rad, NaN until
        acquired), the speed (rad/s), δα = (ψ − ψ0)/n (rad) and the last tooth's twist corrected
        by the tables (rad; NaN without tables or until they are aligned), each NaN where its
        flags say so (``flags.py``).
    flags : ndarray of int32
        The phase stage's bits of ``/torque/valid``.
    """
    cfg, st = settings[0], state[0]
    teeth, psi0, amp_min, decay = cfg.teeth, cfg.psi0, cfg.amp_min, cfg.decay
    max_gap, speed_min, out_period = cfg.max_gap, cfg.speed_min, cfg.out_period
    first, stop = grid_range(start, start + len(x1), out_period)
    n_out = stop - first
    o_psi = np.empty(n_out)
    o_speed = np.empty(n_out)
    o_twist = np.empty(n_out)
    o_tooth = np.empty(n_out)
    o_flags = np.empty(n_out, dtype=np.int32)
    gear, turb = load(st.gearbox), load(st.turbine)  # the detectors in locals for the loop
    for k in range(len(x1)):
        i = start + k
        a = x1[k]
        b = x2[k]
        if not (np.isfinite(a) and np.isfinite(b)):
            _reset_acquisition(st, F.BAD_SAMPLES)
            gear = restarted(gear, 0, gear.last_t)
            turb = restarted(turb, 0, turb.last_t)
        else:
            t_gear, gear = detect(a, i, gear, amp_min, decay)
            t_turb, turb = detect(b, i, turb, amp_min, decay)
            if t_gear == t_gear:  # a crossing (NaN: none)
                _gearbox_crossing(st, t_gear)
            if t_turb == t_turb:
                _turbine_crossing(st, cfg, rings, tables, t_turb)
            carrier_ok = gear.amp >= amp_min and turb.amp >= amp_min
            if not carrier_ok or i - gear.last_t > max_gap or i - turb.last_t > max_gap:
                _reset_acquisition(st, F.NO_CARRIER)
                gear = restarted(gear, gear.seen, float(i))
                turb = restarted(turb, turb.seen, float(i))
        if i % out_period == 0:
            f = st.held_flags
            if st.acquired == 0:
                f |= F.ACQUIRING
            elif st.speed < speed_min:
                f |= F.SPEED_LOW
            if st.acquired != 0 and abs(st.psi_rev - psi0) > RANGE_RAD:
                f |= F.TWIST_RANGE
            if gear.amp < amp_min or turb.amp < amp_min:
                f |= F.NO_CARRIER
            m = i // out_period - first
            o_flags[m] = f
            o_psi[m] = st.psi_rev if st.acquired != 0 else np.nan
            o_speed[m] = np.nan if f & F.PHASE_BITS_FOR_SPEED else st.speed
            o_twist[m] = np.nan if f & F.PHASE_BITS_FOR_TWIST else (st.psi_rev - psi0) / teeth
            bad_tooth = (f & F.PHASE_BITS_FOR_TWIST or len(tables) == 0 or st.align_gearbox < 0
                         or abs(st.psi_tooth - psi0) > RANGE_RAD)
            o_tooth[m] = np.nan if bad_tooth else (st.psi_tooth - psi0) / teeth
    store(st.gearbox, gear)
    store(st.turbine, turb)
    return o_psi, o_speed, o_twist, o_tooth, o_flags


class PhaseDifference(Stage):
    """(gearbox carrier, turbine carrier) -> ψ, speed, twist and phase flags at the output rate.

    With the tooth tables of ``settings`` (each wheel's per-tooth phase errors, from
    ``calibrate torque``) it also emits the twist of the last tooth alone, corrected by the
    tables, which resolves the twist within a revolution; each table is aligned to its wheel
    once per acquisition by correlating it with the wheel's pattern over the last revolution.
    """

    def __init__(self, carrier_gearbox: str, carrier_turbine: str, settings: PhaseSettings, *,
                 teeth: int, psi0: float, output_rate_hz: float, psi: str = "/torque/phase",
                 speed: str = "/torque/speed", twist: str = "/torque/twist",
                 phase_flags: str = "/torque/phase/flags", twist_tooth: str = "/torque/twist_tooth"):
        self.inputs = (carrier_gearbox, carrier_turbine)
        self.outputs = (psi, speed, twist, phase_flags)
        self.settings, self.teeth, self.psi0, self.out_rate = settings, teeth, psi0, output_rate_hz
        self.tables = np.zeros(0, TOOTH_ERRORS)
        if settings.tooth_errors_gearbox_rad is not None:
            given = (settings.tooth_errors_gearbox_rad, settings.tooth_errors_turbine_rad)
            if any(t is None or len(t) != teeth for t in given):
                raise ValueError(f"tooth tables need {teeth} entries each")
            self.tables = np.zeros(teeth, TOOTH_ERRORS)
            self.tables["gearbox"], self.tables["turbine"] = given
            self.outputs += (twist_tooth,)
        # the kernel's settings and state as the one-element arrays of their records: numba types an array argument fast, a record slowly
        self.state = state_record(PHASE_STATE, align_gearbox=-1, align_turbine=-1).base
        self.rings = np.zeros(teeth + 1, TOOTH_RINGS)
        self.rate = None
        self.continuity = Continuity()

    def process(self, c1: Chunk, c2: Chunk) -> list[Chunk]:
        if self.rate is None:
            self.rate = c1.rate_hz
            self.cfg = phase_settings(self.settings, self.teeth, self.psi0, self.rate, self.out_rate).base
            self.period = int(self.cfg[0].out_period)
        first_chunk = self.continuity.first(c1)
        if self.continuity.gap(c1) or first_chunk:
            restart(self.state[0], c1.start)
        psi, speed, twist, tooth, fl = phase_kernel(
            float_samples(c1.samples), float_samples(c2.samples), c1.start, self.cfg, self.state,
            self.rings, self.tables)
        first, _ = grid_range(c1.start, c1.stop, self.period)
        r = self.rate / self.period
        out = [c1.derive(psi, signal=self.outputs[0], start=first, rate_hz=r, unit="rad"),
               c1.derive(speed, signal=self.outputs[1], start=first, rate_hz=r, unit="rad/s"),
               c1.derive(twist, signal=self.outputs[2], start=first, rate_hz=r, unit="rad"),
               c1.derive(fl, signal=self.outputs[3], start=first, rate_hz=r, unit="")]
        if len(self.tables):
            out.append(c1.derive(tooth, signal=self.outputs[4], start=first, rate_hz=r, unit="rad"))
        return out
