"""Rerun sink: every signal of a replay, logged for live visual debugging.

Same protocol as :class:`pipeline.mcap_sink.McapSink` (``write(item)``, ``close()``). Samples are
buffered per entity and sent with ``send_columns`` in batches of about ``batch_s`` of recording
(more often when ``live``), on the duration timeline ``time``: nanoseconds since the recording
origin, computed from the integer sample index (:func:`pipeline.chunk.indices_to_ns`). Entity
paths mirror the topics (``/torque/speed``). The chains' displays (:mod:`pipeline.display`) say
how their series look, which event columns are point series
(``/clearance/ecs1/blade_extremes/code_blade``), which passage topics split into one line per
blade (``/clearance/ecs1/clearance/blade_07``, instead of one point series) and a blade ×
revolution map (a tensor of the last ``map_revolutions`` revolutions), and which guide lines
(a tracker's search range) go beside their series. The source's diagnostics become a warning
log on ``/diagnostics``; the layout is :func:`pipeline.blueprint.dashboards`.

Display budget: a series faster than ``budget`` samples per second of recording is decimated to
the minimum and the maximum of each bucket of ``2·rate/budget`` samples
(:mod:`pipeline.decimation`), and every line then leaves out the samples exactly collinear with
their neighbours (steps: equal to the one before), which draw nothing more
(:func:`pipeline.elision.elide`); ``budget=0`` keeps every sample. A topic whose rows share instants
(per-blade block means) is a table, not a time series: it is never decimated.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import __version__
from .blueprint import dashboards, to_blueprint
from .chains import displays as registered_displays
from .chunk import NS_PER_S, Chunk, EventChunk
from .decimation import Series, grid_ns
from .elision import ELIDE_LINE, ELIDE_NONE, ELIDE_STEPS
from .diagnostics import DIAGNOSTICS_TOPIC
from .display import BladeSplit, Guide
from .errors import UserError
from .replay_options import DEFAULT_BUDGET
from .rerun_columns import NsColumn, ScalarColumns
from .rerun_style import BLADE_PREFIX, LINE_WIDTH, SeriesStyle

if TYPE_CHECKING:
    from .plan import ReplayPlan

TIMELINE = "time"
#: samples are sent in batches of this much recording: each ``send_columns`` costs 20-100 µs
#: beside its rows, so fewer, larger calls (one per series and batch) are cheaper
BATCH_S = 8.0
#: a live viewer is sent what is buffered at least this often (wall time)
LIVE_FLUSH_S = 0.25
#: ... and whenever this many decimated samples are buffered (16 bytes each: bounds the memory)
MAX_PENDING = 1_000_000
#: revolutions a blade × revolution map shows
MAP_REVOLUTIONS = 256
#: a changed map is logged at least this often (ns of recording), whatever the batch
MAP_EVERY_NS = 2 * NS_PER_S
#: the recording stream's calls that may be made in a thread of their own (:meth:`RerunSink.behind`)
SENT_BEHIND = frozenset({"send_columns", "log", "set_time", "reset_time", "send_blueprint",
                         "send_recording_start_time_nanos"})
#: how long closing waits for the viewer or file to take what was sent
CLOSE_TIMEOUT_S = 60.0


@dataclass
class _BladeMap:
    """One value per blade over the last ``width`` revolutions, blade × revolution (NaN: not seen)."""

    entity: str
    blades: int
    width: int
    data: np.ndarray = None
    rev_hi: int | None = None
    t_ns: int = 0
    dirty: bool = False

    def __post_init__(self):
        self.data = np.full((self.blades, self.width), np.nan, np.float32)

    def add(self, t_ns: np.ndarray, blade: np.ndarray, rev: np.ndarray, value: np.ndarray) -> None:
        ok = (blade >= 0) & np.isfinite(value)
        if not ok.any():
            return
        blade, rev, value = blade[ok].astype(np.int64), rev[ok].astype(np.int64), value[ok]
        if blade.max() >= self.blades:  # no rig: the blade count is learned
            grow = np.full((int(blade.max()) + 1 - self.blades, self.width), np.nan, np.float32)
            self.data = np.vstack([self.data, grow])
            self.blades = len(self.data)
        hi = int(rev.max())
        if self.rev_hi is None:
            self.rev_hi = hi
        elif hi > self.rev_hi:
            shift = min(self.width, hi - self.rev_hi)
            self.data[:, :-shift] = self.data[:, shift:].copy()
            self.data[:, -shift:] = np.nan
            self.rev_hi = hi
        col = self.width - 1 - (self.rev_hi - rev)
        keep = col >= 0
        self.data[blade[keep], col[keep]] = value[keep]
        self.t_ns = max(self.t_ns, int(t_ns.max()))
        self.dirty = True


class RerunSink:
    """Log chunks and event chunks to a ``rerun.RecordingStream`` (see the module docstring).

    Parameters
    ----------
    recording : rerun.RecordingStream
        Where to log (:func:`pipeline.rerun_viewer.open_recording`); disconnected at close.
    plan : ReplayPlan, optional
        Gives the rig (a property of the log) and the chains' displays with their rig sections:
        the raw input names and blade counts of the dashboards, the search range. Without it,
        every registered chain's display, with no sections.
    source, command : str, optional
        The recording and the command line, as properties of the log.
    budget : float
        Samples per series per second of recording shown; 0: every sample.
    batch_s : float
        Send in batches of this much recording.
    live : bool
        A viewer watches: send the blueprint as soon as the entities are known (else at close)
        and flush at least every ``live_flush_s`` of wall time.
    map_revolutions : int
        Revolutions a blade × revolution map shows.
    blueprint : bool
        Send the default layout (:func:`pipeline.blueprint.dashboards`).
    max_pending : int
        Flush whenever this many samples are buffered.
    """

    def __init__(self, recording, *, plan: ReplayPlan | None = None, source: str | None = None,
                 command: str | None = None, budget: float = DEFAULT_BUDGET, batch_s: float = BATCH_S,
                 live: bool = False, live_flush_s: float = LIVE_FLUSH_S,
                 map_revolutions: int = MAP_REVOLUTIONS, blueprint: bool = True,
                 max_pending: int = MAX_PENDING):
        if budget < 0:
            raise UserError(f"the rerun display budget must be >= 0, got {budget}")
        import rerun as rr
        self.rr, self.rec = rr, recording
        self.displays = plan.displays if plan is not None else registered_displays()
        self.budget, self.batch_ns = float(budget), int(batch_s * NS_PER_S)
        self.live, self.live_flush_s, self.map_revolutions = live, live_flush_s, map_revolutions
        self.blueprint, self.max_pending = blueprint, max_pending
        self.style = SeriesStyle(self.displays)
        self._scalars = ScalarColumns(rr)
        self._from_displays()
        self.series: dict[str, Series] = {}
        self.maps: dict[str, _BladeMap] = {}
        self._tables: dict[str, bool] = {}
        self._blade_rows: dict[str, tuple] = {}   # per BladeSplit topic: split, counts, chunks
        self.entities: set[str] = set()
        self._tabs = None
        self._origin_ns: int | None = None
        self._head_ns = 0          # latest recording time written, ns since origin
        self._flushed_ns = self._maps_ns = 0
        self._wall = time.monotonic()
        self._pending = 0
        self._closed = False
        self._behind = None
        recording.set_log_time_enabled(False)
        recording.set_log_tick_enabled(False)
        props = {"version": __version__}
        if source:
            props["source"] = str(source)
            recording.send_recording_name(Path(source).name)
        if command:
            props["command"] = command
        if plan is not None:
            props["rig"] = plan.rig.text
        recording.send_property("rotorscope", rr.AnyValues(**props))

    def _from_displays(self) -> None:
        """What the displays say about events and guides, merged."""
        self._event_values = tuple(dict.fromkeys(v for d, _ in self.displays for v in d.event_values))
        self._splits = [(d.blades, d.blades.counts(sections)) for d, sections in self.displays
                        if d.blades is not None]
        self._guides: list[tuple[str, list[Guide]]] = [
            (d.scope, g) for d, sections in self.displays if d.guides is not None
            and (g := d.guides(sections))]

    # -- series bookkeeping -------------------------------------------------------------

    def _series(self, entity: str, rate_hz: float, *, points: bool = False,
                colour=None, decimate: bool = True) -> Series:
        s = self.series.get(entity)
        if s is not None:
            return s
        bucket, shape = 0, ELIDE_NONE
        if decimate and self.budget and rate_hz > self.budget:
            bucket = int(np.ceil(2.0 * rate_hz / self.budget))
        if self.budget and not points:   # lossless: the same line, fewer rows
            shape = ELIDE_STEPS if self.style.is_steps(entity) else ELIDE_LINE
        s = self.series[entity] = Series(entity, rate_hz, bucket, shape)
        self.entities.add(entity)
        self.rec.log(entity, self.style.archetype(self.rr, entity, rate_hz, points=points, colour=colour),
                     static=True)
        return s

    def _add(self, s: Series, idx: np.ndarray, val: np.ndarray) -> None:
        self._pending -= s.count
        s.add_events(idx, val)
        self._pending += s.count

    # -- the sink protocol --------------------------------------------------------------

    def write(self, item: Chunk | EventChunk) -> None:
        if self._origin_ns is None:
            self._origin_ns = item.origin_ns
            if item.origin_ns > 0:
                self.rec.send_recording_start_time_nanos(int(item.origin_ns))
        if isinstance(item, EventChunk):
            self._write_events(item)
        elif len(item):
            s = self._series(item.signal, item.rate_hz)
            self._pending -= s.count
            s.add_run(item.start, item.samples)
            self._pending += s.count
            self._head_ns = max(self._head_ns, int(item.stop * (NS_PER_S / item.rate_hz)))
        self._maybe_flush()

    def _write_events(self, ev: EventChunk) -> None:
        if not len(ev):
            return
        t = (ev.t_ns - ev.origin_ns).astype(np.int64)
        f = ev.fields
        table = self._tables.get(ev.signal)
        if table is None:  # rows sharing an instant (per-blade block means): a table, not a series
            table = self._tables[ev.signal] = bool(np.any(np.diff(t) <= 0))
        split = next(((b, counts) for b, counts in self._splits if ev.signal.endswith(f"/{b.topic}")
                      and "blade" in f and b.column in f), None)
        for name in self._event_values:
            if name in f and not (split and name == split[0].column):
                s = self._series(f"{ev.signal}/{name}", float(NS_PER_S), points=True,
                                 decimate=not table)
                self._add(s, t, np.asarray(f[name], np.float64))
        if split:
            self._per_blade(ev.signal[: -len(split[0].topic) - 1], t, f, *split)
        self._head_ns = max(self._head_ns, int(t.max()))

    def _per_blade(self, base: str, t: np.ndarray, f: dict, split: BladeSplit, counts) -> None:
        """The blade × revolution map of ``split.column`` now; its lines per blade at the next
        flush (:meth:`_split_blades`: one pass over the batch, not one per chunk and blade)."""
        blade = np.asarray(f["blade"], np.int64)
        value = np.asarray(f[split.column], np.float64)
        self._blade_rows.setdefault(base, (split, counts, []))[2].append((t, blade, value))
        self._pending += len(t)
        if "revolution" in f:
            mp = self.maps.get(base)
            if mp is None:
                mp = self.maps[base] = _BladeMap(f"{base}/{split.map}", self._blade_count(base, blade, counts),
                                                 self.map_revolutions)
                self.entities.add(mp.entity)
            mp.add(t, blade, np.asarray(f["revolution"], np.int64), value)

    def _split_blades(self) -> None:
        """The buffered passages of each ``BladeSplit`` topic, one line per blade (in time order)."""
        for base, (split, counts, rows) in self._blade_rows.items():
            if not rows:
                continue
            t, blade, value = (np.concatenate(c) for c in zip(*rows))
            rows.clear()
            self._pending -= len(t)
            blades = self._blade_count(base, blade, counts)
            width = max(2, len(str(blades - 1)))
            order = np.argsort(blade, kind="stable")       # by blade, each in time order
            blade, t, value = blade[order], t[order], value[order]
            cuts = np.flatnonzero(np.diff(blade)) + 1
            for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(blade)]):
                b = int(blade[lo])
                if b < 0:      # not yet numbered
                    continue
                s = self._series(f"{base}/{split.lines}/{BLADE_PREFIX}{b:0{width}d}", float(NS_PER_S),
                                 colour=self.style.blade_colour(base, b, blades))
                self._add(s, t[lo:hi], value[lo:hi])

    def _blade_count(self, base: str, blade: np.ndarray, counts) -> int:
        name = base.rsplit("/", 1)[-1]
        if name in counts:
            return counts[name]
        mp = self.maps.get(base)
        return max(int(blade.max()) + 1 if len(blade) else 1, mp.blades if mp else 1)

    def write_diagnostic(self, d, origin_ns: int | None) -> None:
        """A problem the source found (a gap, damage …) as a warning on ``/diagnostics``."""
        t = max(0, d.t_ns - (origin_ns or 0))
        where = f"{d.topic}: " if d.topic else ""
        self.rec.set_time(TIMELINE, duration=np.timedelta64(t, "ns"))
        self.rec.log(DIAGNOSTICS_TOPIC, self.rr.TextLog(f"{d.kind}: {where}{d.detail}", level="WARN"))
        self.rec.reset_time()
        self.entities.add(DIAGNOSTICS_TOPIC)

    def _maybe_flush(self) -> None:
        if self.maps and self._head_ns - self._maps_ns >= MAP_EVERY_NS:
            self._log_maps()
        if (self._head_ns - self._flushed_ns >= self.batch_ns or self._pending >= self.max_pending
                or (self.live and time.monotonic() - self._wall >= self.live_flush_s)):
            self.flush()

    def flush(self, *, final: bool = False) -> None:
        """Send what is buffered (holding back buckets that may still grow unless ``final``)."""
        self._split_blades()
        spans: list[list[int] | None] = [None] * len(self._guides)
        for s in self.series.values():   # a live viewer sees each line up to now
            idx, val = s.take(final, now=self.live)
            if not len(idx):
                continue
            ns = grid_ns(idx, s.rate_hz)
            self.rec.send_columns(s.entity, indexes=[NsColumn(TIMELINE, ns)], columns=self._scalars(val))
            for k, (scope, _) in enumerate(self._guides):
                if s.entity.startswith(scope):
                    span = spans[k]
                    spans[k] = [int(ns[0]), int(ns[-1])] if span is None else \
                        [min(span[0], int(ns[0])), max(span[1], int(ns[-1]))]
        for (_, guides), span in zip(self._guides, spans):
            if span is not None:
                self._send_guides(guides, *span)
        self._log_maps()
        self._pending = sum(s.count for s in self.series.values())
        self._flushed_ns, self._wall = self._head_ns, time.monotonic()
        if self.live:
            self._send_blueprint()

    def _log_maps(self) -> None:
        """Each blade × revolution map that changed, at the time of its latest passage."""
        for mp in self.maps.values():
            if mp.dirty:
                self.rec.set_time(TIMELINE, duration=np.timedelta64(mp.t_ns, "ns"))
                seen = mp.data[np.isfinite(mp.data)]
                vr = (float(seen.min()), float(seen.max())) if len(seen) else None
                self.rec.log(mp.entity,   # explicit range: the NaNs would spoil it
                             self.rr.Tensor(mp.data.copy(), dim_names=["blade", "revolution"],
                                            value_range=vr))
                self.rec.reset_time()
                mp.dirty = False
        self._maps_ns = self._head_ns

    def _send_guides(self, guides: list[Guide], lo: int, hi: int) -> None:
        """Constant lines (a search range) over the span ``lo..hi`` ns just sent."""
        ns = np.array([lo, hi], np.int64)
        for g in guides:
            if g.entity not in self.entities:
                self.entities.add(g.entity)
                style = self.rr.SeriesLines(names=g.label, colors=[g.colour], widths=[LINE_WIDTH])
                self.rec.log(g.entity, style, static=True)
            self.rec.send_columns(g.entity, indexes=[NsColumn(TIMELINE, ns)],
                                  columns=self._scalars(np.array([g.value, g.value])))

    def _send_blueprint(self) -> None:
        if not self.blueprint or not self.entities:
            return
        tabs = dashboards(self.entities, self.displays)
        if tabs != self._tabs:
            self._tabs = tabs
            self.rec.send_blueprint(to_blueprint(tabs), make_active=True, make_default=True)

    def behind(self, wrap) -> None:
        """Have the recording stream's sends made elsewhere: ``wrap(recording, calls)`` returns
        a stand-in that makes ``calls`` in order in a thread of its own
        (:class:`pipeline.threads.SinkThread`); the other calls wait for them."""
        self._behind = self.rec = wrap(self.rec, SENT_BEHIND)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.flush(final=True)
            self._send_blueprint()
            self.rec.flush(timeout_sec=CLOSE_TIMEOUT_S)
            self.rec.disconnect()
        finally:
            if self._behind is not None:
                self._behind.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


__all__ = ["DEFAULT_BUDGET", "RerunSink", "TIMELINE"]
