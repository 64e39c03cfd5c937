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
from .grid import decimation, float_samples, grid_range, output_period
from .separate import BAND_HIGH_PER_F_MAX, BAND_LOW_PER_F_MIN, VIBRATION_HP_ORDER, VIBRATION_LP_ORDER, band_sos
from .settings import PhaseSettings
from .phase_steps import PENDING, RANGE_RAD, gearbox_crossing, reset_acquisition, restart, turbine_crossing
from .teeth import TEETH_SETTINGS, TEETH_STATE, emit
from .tooth_iq import ring_length
from .tooth_iq import store as store_samples
from .tooth_tables import TOOTH_ERRORS

MAX_TOOTH_GAP = 2.0    # no crossing for 2 tooth periods at the least speed: the carrier is lost
GRID_DELAY_TEETH = 4.0  # the per-tooth twist's grid lags by 4 tooth periods at the least speed
RATE_SETTLE_TAUS = 2    # the twist rate's band-pass is trusted 2 time constants of its high-pass after a reset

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
    *TEETH_SETTINGS,             # the per-tooth twist's grid (teeth.py)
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
    ("psi_slot", np.int64),              # ring_n mod n: the slot of the next tooth's ψ
    ("psi_sum", np.float64),             # ψ_j summed over the ring (the last n teeth), rad
    ("time_slot", np.int64),             # ring_n mod (n+1): the slot of its gearbox crossing time
    ("turbine_slot", np.int64),          # count_turbine mod (n+1): of the next turbine crossing time
    ("acquired", np.int64),              # 1 once a whole revolution is in
    ("wraps", np.int64),                 # turns of 2π added to ψ, fixed at the acquisition
    ("psi_rev", np.float64),             # ψ averaged over the last revolution, rad
    ("speed", np.float64),               # shaft speed over the last revolution, rad/s
    ("held_flags", np.int64),            # flags held until the next acquisition
    ("last_psi", np.float64),            # the last tooth's ψ_j before the wraps (slip check)
    ("align_gearbox", np.int64),         # rotation of the gearbox tooth table (−1: unknown)
    ("align_turbine", np.int64),         # of the turbine table
    ("psi_tooth", np.float64),           # the last tooth's ψ corrected by the tables, rad
    ("prev_psi", np.float64),            # ψ_j of the tooth before the last, before the wraps
    ("last_t1", np.float64),             # the last gearbox tooth's crossing, sample index
    ("prev_t1", np.float64),             # the one before
    ("twist_teeth", np.float64),         # the last tooth's twist, pattern removed, rad (NaN: none)
    ("rise_gearbox", np.complex128),     # the last segment's rising window half, gearbox (tooth_iq.py)
    ("rise_turbine", np.complex128),     # and turbine
    ("teeth", TEETH_STATE),              # the per-tooth twist's grid (teeth.py)
    ("grid_from", np.int64),             # input index of the last restart: the grid starts there
]))

#: the per-tooth rings (length n+1; ``psi`` uses the first n)
TOOTH_RINGS = np.dtype((np.record, [
    ("psi", np.float64),         # ψ_j of the last n teeth, tooth j in slot j mod n
    ("t_gearbox", np.float64),   # gearbox crossing times, crossing i in slot i mod (n+1)
    ("t_turbine", np.float64),   # turbine crossing times, likewise
    ("fine", np.float64),        # fine ψ of the tooth windows (tooth_iq.py), window w in slot w mod (n+1)
    ("pattern", np.float64),     # the learnt tooth-pitch pattern, slot q < n (teeth.py)
    ("pattern_n", np.int64),     # revolutions averaged into each slot
]))


def phase_settings(settings: PhaseSettings, teeth: int, psi0: float, fs: float,
                   out_rate_hz: float, search_hz: tuple[float, float], grid_hz: float) -> np.void:
    """The kernel's PHASE_SETTINGS record for carriers sampled at ``fs``; the per-tooth twist on
    the grid of at least ``grid_hz`` (the vibration grid), its rate band-passed like the
    vibration component of the search range ``search_hz``."""
    speed_min = settings.speed_min_rpm * 2 * math.pi / 60
    tooth_at_min = fs * 2 * math.pi / (teeth * speed_min)  # samples per tooth at the least speed
    grid = decimation(fs, grid_hz, out_rate_hz)
    band = (BAND_LOW_PER_F_MIN * search_hz[0], BAND_HIGH_PER_F_MAX * search_hz[1])
    sos = np.concatenate([band_sos(VIBRATION_LP_ORDER, band[1], "lowpass", fs / grid),
                          band_sos(VIBRATION_HP_ORDER, band[0], "highpass", fs / grid)])
    return settings_record(PHASE_SETTINGS, teeth=teeth, rate_hz=fs, psi0=psi0,
                           amp_min=settings.carrier_min_v, decay=amplitude_decay(tooth_at_min),
                           max_gap=MAX_TOOTH_GAP * tooth_at_min, speed_min=speed_min,
                           out_period=output_period(fs, out_rate_hz), grid=grid,
                           grid_delay=int(math.ceil(GRID_DELAY_TEETH * tooth_at_min)),
                           rate_sos=sos,
                           rate_settle=int(math.ceil(RATE_SETTLE_TAUS * fs / grid / (2 * math.pi * band[0]))),
                           pattern_weight=1.0 / settings.pattern_revolutions)


@njit(cache=True, nogil=True)
def grid_span(lo, hi, delay, grid, grid_from):
    """Grid indices (first, stop) emitted while the input runs over ``lo..hi``: those at input
    indices ``delay`` earlier, from the last restart (``grid_from``) on. Callable from Python."""
    return grid_range(max(lo - delay, grid_from), max(hi - delay, grid_from), grid)


@njit(cache=True, nogil=True, error_model="numpy")
def phase_kernel(x1, x2, start, settings, state, rings, tables, samples):
    """ψ, speed, twist and flags of aligned carriers on the output grid (eq. 16-17), and the
    per-tooth twist on the vibration grid.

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
    samples : ndarray of float64, shape (R, 2)
        The carriers' recent samples (``tooth_iq.py``); updated.

    Returns
    -------
    psi, speed, twist, twist_tooth : ndarray of float64
        On the output grid (``index % out_period == 0``): the revolution mean ψ (rad, NaN until
        acquired), the speed (rad/s), the twist δα = (ψ − ψ0)/n of the last tooth with the
        learnt pattern removed (the revolution mean's until the pattern is learnt; rad) and the
        last tooth's twist corrected by the tables (rad; NaN without tables or until they are
        aligned), each NaN where its flags say so (``flags.py``).
    flags : ndarray of int32
        The phase stage's bits of ``/torque/valid``.
    teeth, teeth_rate : ndarray of float64
        The per-tooth twist (rad) and its band-passed rate (rad/s) on the grid
        ``index % grid == 0``, ``grid_delay`` input samples late (``teeth.py``).
    """
    cfg, st = settings[0], state[0]
    teeth, psi0, amp_min, decay = cfg.teeth, cfg.psi0, cfg.amp_min, cfg.decay
    max_gap, speed_min, out_period = cfg.max_gap, cfg.speed_min, cfg.out_period
    grid, delay = cfg.grid, cfg.grid_delay
    first, stop = grid_range(start, start + len(x1), out_period)
    g_first, g_stop = grid_span(start, start + len(x1), delay, grid, st.grid_from)
    n_out = stop - first
    o_psi = np.empty(n_out)
    o_speed = np.empty(n_out)
    o_twist = np.empty(n_out)
    o_tooth = np.empty(n_out)
    o_flags = np.empty(n_out, dtype=np.int32)
    o_teeth = np.empty(g_stop - g_first)
    o_rate = np.empty(g_stop - g_first)
    gear, turb = load(st.gearbox), load(st.turbine)  # the detectors in locals for the loop
    next_out, next_grid = first * out_period, g_first * grid + delay  # the next grid samples due
    m_out = m_grid = 0                                                  # and their output slots
    for k in range(len(x1)):
        i = start + k
        a = x1[k]
        b = x2[k]
        store_samples(samples, i, a, b)
        if not (np.isfinite(a) and np.isfinite(b)):
            reset_acquisition(st, F.BAD_SAMPLES)
            gear = restarted(gear, 0, gear.last_t)
            turb = restarted(turb, 0, turb.last_t)
        else:
            t_gear, gear = detect(a, i, gear, amp_min, decay)
            t_turb, turb = detect(b, i, turb, amp_min, decay)
            if t_gear == t_gear:  # a crossing (NaN: none)
                gearbox_crossing(st, t_gear)
            if t_turb == t_turb:
                turbine_crossing(st, cfg, rings, tables, samples, t_turb, i)
            carrier_ok = gear.amp >= amp_min and turb.amp >= amp_min
            if not carrier_ok or i - gear.last_t > max_gap or i - turb.last_t > max_gap:
                reset_acquisition(st, F.NO_CARRIER)
                gear = restarted(gear, gear.seen, float(i))
                turb = restarted(turb, turb.seen, float(i))
        if i == next_grid:  # the grid sample ``delay`` samples back
            o_teeth[m_grid], o_rate[m_grid] = emit(st.teeth, cfg, i - delay)
            next_grid, m_grid = next_grid + grid, m_grid + 1
        if i == next_out:
            next_out += out_period
            f = st.held_flags
            if st.acquired == 0:
                f |= F.ACQUIRING
            elif st.speed < speed_min:
                f |= F.SPEED_LOW
            if st.acquired != 0 and abs(st.psi_rev - psi0) > RANGE_RAD:
                f |= F.TWIST_RANGE
            if gear.amp < amp_min or turb.amp < amp_min:
                f |= F.NO_CARRIER
            m, m_out = m_out, m_out + 1
            o_flags[m] = f
            o_psi[m] = st.psi_rev if st.acquired != 0 else np.nan
            o_speed[m] = np.nan if f & F.PHASE_BITS_FOR_SPEED else st.speed
            o_twist[m] = np.nan if f & F.PHASE_BITS_FOR_TWIST else st.twist_teeth
            bad_tooth = (f & F.PHASE_BITS_FOR_TWIST or len(tables) == 0 or st.align_gearbox < 0
                         or abs(st.psi_tooth - psi0) > RANGE_RAD)
            o_tooth[m] = np.nan if bad_tooth else (st.psi_tooth - psi0) / teeth
    store(st.gearbox, gear)
    store(st.turbine, turb)
    return o_psi, o_speed, o_twist, o_tooth, o_flags, o_teeth, o_rate


@njit(cache=True, nogil=True, error_model="numpy")
def flush_grid(settings, state, stop):
    """The grid samples held back before input index ``stop`` (the end of the input, or a gap):
    twist and rate at grid indices from ``stop − grid_delay`` on."""
    cfg, st = settings[0], state[0]
    g_first, g_stop = grid_span(stop, stop + cfg.grid_delay, cfg.grid_delay, cfg.grid, st.grid_from)
    teeth, rate = np.empty(g_stop - g_first), np.empty(g_stop - g_first)
    for g in range(g_first, g_stop):
        teeth[g - g_first], rate[g - g_first] = emit(st.teeth, cfg, g * cfg.grid)
    return teeth, rate


class PhaseDifference(Stage):
    """(gearbox carrier, turbine carrier) -> ψ, speed, twist and phase flags at the output rate,
    and the per-tooth twist with its band-passed rate (the phase route's vibration component)
    on the vibration grid, ``grid_delay`` input samples late.

    With the tooth tables of ``settings`` (each wheel's per-tooth phase errors, from
    ``calibrate torque``) it also emits the twist of the last tooth alone, corrected by the
    tables; each table is aligned to its wheel once per acquisition by correlating it with the
    wheel's pattern over the last revolution.
    """

    def __init__(self, carrier_gearbox: str, carrier_turbine: str, settings: PhaseSettings, *,
                 teeth: int, psi0: float, output_rate_hz: float, search_hz: tuple[float, float],
                 grid_hz: float, psi: str = "/torque/phase", speed: str = "/torque/speed",
                 twist: str = "/torque/twist", phase_flags: str = "/torque/phase/flags",
                 twist_teeth: str = "/torque/phase/teeth", vibration: str = "/torque/phase/vibration",
                 twist_tooth: str = "/torque/twist_tooth"):
        self.inputs = (carrier_gearbox, carrier_turbine)
        self.outputs = (psi, speed, twist, phase_flags, twist_teeth, vibration)
        self.settings, self.teeth, self.psi0, self.out_rate = settings, teeth, psi0, output_rate_hz
        self.search_hz, self.grid_hz = search_hz, grid_hz
        self.tables = np.zeros(0, TOOTH_ERRORS)
        if settings.tooth_errors_gearbox_rad is not None:
            given = (settings.tooth_errors_gearbox_rad, settings.tooth_errors_turbine_rad)
            if any(t is None or len(t) != teeth for t in given):
                raise ValueError(f"tooth tables need {teeth} entries each")
            self.tables = np.zeros(teeth, TOOTH_ERRORS)
            self.tables["gearbox"], self.tables["turbine"] = given
            self.outputs += (twist_tooth,)
        # the kernel's settings and state as the one-element arrays of their records: numba types an array argument fast, a record slowly
        self.state = state_record(PHASE_STATE, align_gearbox=-1, align_turbine=-1, twist_teeth=np.nan).base
        self.state[0].teeth.last = np.nan
        self.rings = np.zeros(teeth + 1, TOOTH_RINGS)
        self.rate = None
        self.continuity = Continuity()

    def _setup(self, fs: float) -> None:
        self.rate = fs
        self.cfg = phase_settings(self.settings, self.teeth, self.psi0, fs, self.out_rate,
                                  self.search_hz, self.grid_hz).base
        self.period, self.grid = int(self.cfg[0].out_period), int(self.cfg[0].grid)
        self.delay = int(self.cfg[0].grid_delay)
        tooth_at_min = self.cfg[0].max_gap / MAX_TOOTH_GAP
        self.samples = np.zeros((ring_length(tooth_at_min), 2))

    def process(self, c1: Chunk, c2: Chunk) -> list[Chunk]:
        if self.rate is None:
            self._setup(c1.rate_hz)
        out = []
        first_chunk = self.continuity.first(c1)
        stop = self.continuity.next_start
        if self.continuity.gap(c1) or first_chunk:
            if stop is not None:
                out += self._flush(c1, stop)   # the grid held back before the gap
            restart(self.state[0], c1.start)
        psi, speed, twist, tooth, fl, teeth, rate = phase_kernel(
            float_samples(c1.samples), float_samples(c2.samples), c1.start, self.cfg, self.state,
            self.rings, self.tables, self.samples)
        first, _ = grid_range(c1.start, c1.stop, self.period)
        g_first, _ = grid_span(c1.start, c1.stop, self.delay, self.grid, self.state[0].grid_from)
        r, gr = self.rate / self.period, self.rate / self.grid
        out += [c1.derive(psi, signal=self.outputs[0], start=first, rate_hz=r, unit="rad"),
               c1.derive(speed, signal=self.outputs[1], start=first, rate_hz=r, unit="rad/s"),
               c1.derive(twist, signal=self.outputs[2], start=first, rate_hz=r, unit="rad"),
               c1.derive(fl, signal=self.outputs[3], start=first, rate_hz=r, unit=""),
               c1.derive(teeth, signal=self.outputs[4], start=g_first, rate_hz=gr, unit="rad"),
               c1.derive(rate, signal=self.outputs[5], start=g_first, rate_hz=gr, unit="rad/s")]
        if len(self.tables):
            out.append(c1.derive(tooth, signal=self.outputs[6], start=first, rate_hz=r, unit="rad"))
        if len(c1):
            self.like = c1
        return out

    def _flush(self, like: Chunk, stop: int) -> list[Chunk]:
        teeth, rate = flush_grid(self.cfg, self.state, stop)
        g_first, _ = grid_span(stop, stop + self.delay, self.delay, self.grid, self.state[0].grid_from)
        gr = self.rate / self.grid
        return [like.derive(teeth, signal=self.outputs[4], start=g_first, rate_hz=gr, unit="rad"),
                like.derive(rate, signal=self.outputs[5], start=g_first, rate_hz=gr, unit="rad/s")]

    def finish(self) -> list[Chunk]:
        stop = self.continuity.next_start
        return [] if stop is None else self._flush(self.like, stop)
