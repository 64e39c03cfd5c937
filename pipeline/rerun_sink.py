"""Rerun sink: every signal of a replay, logged for live visual debugging.

Same protocol as :class:`pipeline.mcap_sink.McapSink` (``write(item)``, ``close()``). Samples are
buffered per entity and sent with ``send_columns`` in batches of about ``batch_s`` of recording
(more often when ``live``), on the duration timeline ``time``: nanoseconds since the recording
origin, computed from the integer sample index (:func:`pipeline.chunk.indices_to_ns`). Entity
paths mirror the topics (``/torque/speed``). Each value column of a ``BladePassages`` topic is a
point series (``/clearance/ecs1/blade_extremes/code_blade``); a topic ``<base>/passages`` with
``blade`` and ``clearance_mm`` columns also gives the clearance of each blade as its own line
(``<base>/clearance/blade_07``, instead of one point series) and a blade × revolution clearance
map (``<base>/clearance_map``, a tensor of the last ``map_revolutions`` revolutions). The source's
diagnostics become a warning log on ``/diagnostics``.

Display budget: a series faster than ``budget`` samples per second of recording is decimated to
the minimum and the maximum of each bucket of ``2·rate/budget`` samples (buckets on the global
sample grid, the open bucket carried as state, so the result does not depend on chunking);
``budget=0`` keeps every sample. A topic whose rows share instants (per-blade block means) is a
table, not a time series: it is never decimated.
"""

from __future__ import annotations

import colorsys
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote, urlparse

import numpy as np

from . import __version__
from . import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from .blueprint import dashboards, to_blueprint
from .chunk import NS_PER_S, Chunk, EventChunk, indices_to_ns
from .errors import UserError
from .rig import Rig

TIMELINE = "time"
DIAGNOSTICS = "/diagnostics"
DEFAULT_BUDGET = 5_000
APPLICATION_ID = "rotorscope"
EVENT_VALUES = ("code_blade", "code_gap", "delta_code", "clearance_mm")

_PALETTE = {
    "speed": (31, 119, 180), "twist": (255, 127, 14), "torque": (214, 39, 40),
    "stiffness": (148, 103, 189), "frequency": (44, 160, 44), "nu": (255, 127, 14),
    "valid": (127, 127, 127), "lock": (23, 190, 207), "env_low": (31, 119, 180),
    "env_mid": (44, 160, 44), "env_high": (214, 39, 40), "carrier": (31, 119, 180),
    "vibration": (214, 39, 40), "phase": (140, 86, 75), "raw": (170, 170, 170),
    "code": (170, 170, 170), "code_blade": (214, 39, 40), "code_gap": (44, 160, 44),
    "baseline": (255, 127, 14), "threshold": (148, 103, 189), "delta_code": (31, 119, 180),
    "clearance_mm": (31, 119, 180), "temperature": (227, 119, 194), "f_min": (90, 90, 90),
    "f_max": (90, 90, 90),
}
_TRUTH = (128, 128, 128, 170)   # translucent grey: the estimate stays visible on top of it
_STEP = {"valid", "lock"}


@njit(cache=True)
def _open_bucket(st_i, st_f, idx, bucket, v):
    st_i[0] = (idx // bucket + 1) * bucket      # first grid index past this bucket
    st_i[1] = -1                                # index of the minimum so far (-1: none)
    st_i[2] = -1                                # index of the maximum so far
    st_i[3] = idx                               # first index of the bucket
    st_i[4] = 1                                 # a bucket is open
    st_f[0] = np.inf
    st_f[1] = -np.inf
    st_f[2] = v


@njit(cache=True)
def _close_bucket(st_i, st_f, out_idx, out_val, k):
    """Emit the open bucket's min and max in time order (all NaN: its first sample)."""
    st_i[4] = 0
    lo, hi = st_i[1], st_i[2]
    if lo < 0:
        out_idx[k], out_val[k] = st_i[3], st_f[2]
        return k + 1
    if lo == hi:
        out_idx[k], out_val[k] = lo, st_f[0]
        return k + 1
    if lo < hi:
        out_idx[k], out_val[k], out_idx[k + 1], out_val[k + 1] = lo, st_f[0], hi, st_f[1]
    else:
        out_idx[k], out_val[k], out_idx[k + 1], out_val[k + 1] = hi, st_f[1], lo, st_f[0]
    return k + 2


@njit(cache=True)
def minmax_regular(x, start, bucket, st_i, st_f, out_idx, out_val):
    """Min/max decimation of samples ``start, start + 1, …`` into buckets ``index // bucket``.

    The open bucket lives in the state arrays ``st_i`` (int64[5]) and ``st_f`` (float64[3]), so
    any cutting of the stream gives the same output. Writes the completed buckets' extremes (in
    time order) to ``out_idx``/``out_val`` and returns how many. NaNs are ignored.
    """
    k = 0
    j = 0
    n = len(x)
    while j < n:
        idx = start + j
        if st_i[4] == 0 or idx >= st_i[0]:
            if st_i[4]:
                k = _close_bucket(st_i, st_f, out_idx, out_val, k)
            _open_bucket(st_i, st_f, idx, bucket, x[j])
        stop = min(n, st_i[0] - start)
        lo_v, hi_v, lo_i, hi_i = st_f[0], st_f[1], st_i[1], st_i[2]
        for jj in range(j, stop):
            v = x[jj]
            if v < lo_v:
                lo_v, lo_i = v, start + jj
            if v > hi_v:
                hi_v, hi_i = v, start + jj
        st_f[0], st_f[1], st_i[1], st_i[2] = lo_v, hi_v, lo_i, hi_i
        j = stop
    return k


@njit(cache=True)
def minmax_events(x, idx, bucket, st_i, st_f, out_idx, out_val):
    """:func:`minmax_regular` for samples at irregular, ascending grid indices ``idx``."""
    k = 0
    for j in range(len(x)):
        if st_i[4] == 0 or idx[j] >= st_i[0]:
            if st_i[4]:
                k = _close_bucket(st_i, st_f, out_idx, out_val, k)
            _open_bucket(st_i, st_f, idx[j], bucket, x[j])
        v = x[j]
        if v < st_f[0]:
            st_f[0], st_i[1] = v, idx[j]
        if v > st_f[1]:
            st_f[1], st_i[2] = v, idx[j]
    return k


def grid_ns(idx: np.ndarray, rate_hz: float) -> np.ndarray:
    """:func:`~pipeline.chunk.indices_to_ns` from origin 0; one multiply when the step is whole ns."""
    if float(rate_hz).is_integer() and NS_PER_S % int(rate_hz) == 0:
        return idx * (NS_PER_S // int(rate_hz))
    return indices_to_ns(0, idx, rate_hz)


@dataclass
class _Series:
    """One logged scalar series: the samples ready to send, and its decimation state."""

    entity: str
    rate_hz: float            # grid of the indices (events: 1 GHz, index = ns since origin)
    bucket: int               # grid steps per min/max bucket; 0 = keep every sample
    idx: list = field(default_factory=list)
    val: list = field(default_factory=list)
    count: int = 0

    def __post_init__(self):
        self.st_i, self.st_f = np.zeros(5, np.int64), np.zeros(3, np.float64)

    def _out(self, buckets: int) -> tuple[np.ndarray, np.ndarray]:
        """Room for the extremes of ``buckets`` closed buckets (two each)."""
        return np.empty(2 * buckets, np.int64), np.empty(2 * buckets, np.float64)

    def _keep(self, idx: np.ndarray, val: np.ndarray) -> None:
        if len(idx):
            self.idx.append(idx)
            self.val.append(val)
            self.count += len(idx)

    def add_run(self, start: int, x: np.ndarray) -> None:
        """Samples ``start, start + 1, …`` of the grid."""
        if not len(x):
            return
        if not self.bucket:
            self._keep(np.arange(start, start + len(x), dtype=np.int64), x.astype(np.float64))
            return
        oi, ov = self._out(len(x) // self.bucket + 2)   # the one open before, and each passed
        k = minmax_regular(x, start, self.bucket, self.st_i, self.st_f, oi, ov)
        self._keep(oi[:k], ov[:k])

    def add_events(self, idx: np.ndarray, x: np.ndarray) -> None:
        """Irregular samples at grid indices ``idx`` (ascending)."""
        if not len(x):
            return
        if not self.bucket:
            self._keep(np.asarray(idx, np.int64), np.asarray(x, np.float64))
            return
        oi, ov = self._out(len(x) + 1)                  # events: each may close a bucket
        k = minmax_events(np.asarray(x, np.float64), np.asarray(idx, np.int64), self.bucket,
                          self.st_i, self.st_f, oi, ov)
        self._keep(oi[:k], ov[:k])

    def take(self, final: bool) -> tuple[np.ndarray, np.ndarray]:
        """(grid indices, float64 values) ready to send; ``final`` closes the open bucket."""
        if final and self.bucket and self.st_i[4]:
            oi, ov = self._out(1)
            k = _close_bucket(self.st_i, self.st_f, oi, ov, 0)
            self._keep(oi[:k], ov[:k])
        if not self.count:
            return np.empty(0, np.int64), np.empty(0)
        idx = self.idx[0] if len(self.idx) == 1 else np.concatenate(self.idx)
        val = self.val[0] if len(self.val) == 1 else np.concatenate(self.val)
        self.idx, self.val, self.count = [], [], 0
        return idx, val


@dataclass
class _ClearanceMap:
    """Clearance of the last ``width`` revolutions, blade × revolution (NaN: not seen)."""

    blades: int
    width: int
    data: np.ndarray = None
    rev_hi: int | None = None
    t_ns: int = 0
    dirty: bool = False

    def __post_init__(self):
        self.data = np.full((self.blades, self.width), np.nan, np.float32)

    def add(self, t_ns: np.ndarray, blade: np.ndarray, rev: np.ndarray, mm: np.ndarray) -> None:
        ok = (blade >= 0) & np.isfinite(mm)
        if not ok.any():
            return
        blade, rev, mm = blade[ok].astype(np.int64), rev[ok].astype(np.int64), mm[ok]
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
        self.data[blade[keep], col[keep]] = mm[keep]
        self.t_ns = max(self.t_ns, int(t_ns.max()))
        self.dirty = True


def _label(entity: str) -> str:
    parts = entity.strip("/").split("/")
    if parts[-1].startswith("blade_"):
        return "blade " + parts[-1][6:]
    if parts[0] in ("torque", "clearance") and len(parts) > 1:
        parts = parts[1:]
    if parts[0] == "tracker" and len(parts) > 1:
        parts = parts[1:]
    return " ".join(parts)


def _colour(entity: str) -> tuple[int, ...]:
    if entity.startswith("/truth/"):
        return _TRUTH
    if "/blade_mean/" in entity:
        return (255, 127, 14)
    last = entity.rsplit("/", 1)[-1]
    if last in _PALETTE:
        return _PALETTE[last]
    h = (sum(map(ord, entity)) * 0.618033988749895) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.65, 0.85)
    return int(255 * r), int(255 * g), int(255 * b)


def _blade_colour(b: int, blades: int) -> tuple[int, int, int]:
    r, g, b_ = colorsys.hsv_to_rgb((b / max(1, blades)) % 1.0, 0.75, 0.9)
    return int(255 * r), int(255 * g), int(255 * b_)


class RerunSink:
    """Log chunks and event chunks to a ``rerun.RecordingStream`` (see the module docstring).

    ``rig`` gives the tracker's search range, the blade counts and the raw input names for the
    blueprint; ``live`` sends the blueprint as soon as the entities are known (else at close)
    and flushes at least every ``live_flush_s`` of wall time.
    """

    def __init__(self, recording, *, rig: Rig | None = None, source: str | None = None,
                 command: str | None = None, budget: float = DEFAULT_BUDGET, batch_s: float = 2.0,
                 live: bool = False, live_flush_s: float = 0.25, map_revolutions: int = 256,
                 blueprint: bool = True, max_pending: int = 4_000_000):
        if budget < 0:
            raise UserError(f"the rerun display budget must be >= 0, got {budget}")
        import rerun as rr
        self.rr, self.rec, self.rig = rr, recording, rig
        self.budget, self.batch_ns = float(budget), int(batch_s * NS_PER_S)
        self.live, self.live_flush_s, self.map_revolutions = live, live_flush_s, map_revolutions
        self.blueprint, self.max_pending = blueprint, max_pending
        self.series: dict[str, _Series] = {}
        self.maps: dict[str, _ClearanceMap] = {}
        self._tables: dict[str, bool] = {}
        self.entities: set[str] = set()
        self._tabs = None
        self._origin_ns: int | None = None
        self._head_ns = 0          # latest recording time written, ns since origin
        self._flushed_ns = 0
        self._wall = time.monotonic()
        self._pending = 0
        self._closed = False
        recording.set_log_time_enabled(False)
        recording.set_log_tick_enabled(False)
        props = {"version": __version__}
        if source:
            props["source"] = str(source)
            recording.send_recording_name(Path(source).name)
        if command:
            props["command"] = command
        if rig is not None:
            props["rig"] = rig.text
        recording.send_property("rotorscope", rr.AnyValues(**props))

    # -- series bookkeeping -------------------------------------------------------------

    def _series(self, entity: str, rate_hz: float, *, points: bool = False,
                colour=None, label: str | None = None, decimate: bool = True) -> _Series:
        s = self.series.get(entity)
        if s is not None:
            return s
        rr = self.rr
        bucket = 0
        if decimate and self.budget and rate_hz > self.budget:
            bucket = int(np.ceil(2.0 * rate_hz / self.budget))
        s = self.series[entity] = _Series(entity, rate_hz, bucket)
        self.entities.add(entity)
        colour = colour or _colour(entity)
        label = label or _label(entity)
        if points:
            style = rr.SeriesPoints(names=label, colors=[colour], marker_sizes=[2.5])
        else:
            last = entity.rsplit("/", 1)[-1]
            kw = {}
            if rate_hz >= 1000.0 and rate_hz != NS_PER_S:
                kw["aggregation_policy"] = "minmax"
            if last in _STEP:
                kw["interpolation_mode"] = "stepafter"
            width = 0.75 if entity.startswith("/truth/") else 1.0
            style = rr.SeriesLines(names=label, colors=[colour], widths=[width], **kw)
        self.rec.log(entity, style, static=True)
        return s

    def _add(self, s: _Series, idx: np.ndarray, val: np.ndarray) -> None:
        s.add_events(idx, val)
        self._pending += len(idx)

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
            s.add_run(item.start, item.samples)
            self._pending += len(item)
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
        per_blade = ev.signal.endswith("/passages") and "blade" in f and "clearance_mm" in f
        for name in EVENT_VALUES:
            if name in f and not (per_blade and name == "clearance_mm"):
                s = self._series(f"{ev.signal}/{name}", float(NS_PER_S), points=True,
                                 decimate=not table)
                self._add(s, t, np.asarray(f[name], np.float64))
        base = ev.signal[: -len("/passages")]
        if per_blade:
            blade = np.asarray(f["blade"], np.int64)
            mm = np.asarray(f["clearance_mm"], np.float64)
            blades = self._blade_count(base, blade)
            width = max(2, len(str(blades - 1)))
            for b in np.unique(blade[blade >= 0]):
                m = blade == b
                s = self._series(f"{base}/clearance/blade_{int(b):0{width}d}", float(NS_PER_S),
                                 colour=_TRUTH if base.startswith("/truth/") else
                                 _blade_colour(int(b), blades))
                self._add(s, t[m], mm[m])
            if "revolution" in f:
                mp = self.maps.get(base)
                if mp is None:
                    mp = self.maps[base] = _ClearanceMap(blades, self.map_revolutions)
                    self.entities.add(f"{base}/clearance_map")
                mp.add(t, blade, np.asarray(f["revolution"], np.int64), mm)
        self._head_ns = max(self._head_ns, int(t.max()))

    def _blade_count(self, base: str, blade: np.ndarray) -> int:
        name = base.rsplit("/", 1)[-1]
        if self.rig is not None:
            for p in self.rig.probes:
                if p.name == name:
                    return p.blades
        mp = self.maps.get(base)
        return max(int(blade.max()) + 1 if len(blade) else 1, mp.blades if mp else 1)

    def write_diagnostic(self, d, origin_ns: int | None) -> None:
        """A problem the source found (a gap, damage …) as a warning on ``/diagnostics``."""
        t = max(0, d.t_ns - (origin_ns or 0))
        where = f"{d.topic}: " if d.topic else ""
        self.rec.set_time(TIMELINE, duration=np.timedelta64(t, "ns"))
        self.rec.log(DIAGNOSTICS, self.rr.TextLog(f"{d.kind}: {where}{d.detail}", level="WARN"))
        self.rec.reset_time()
        self.entities.add(DIAGNOSTICS)

    def _maybe_flush(self) -> None:
        if (self._head_ns - self._flushed_ns >= self.batch_ns or self._pending >= self.max_pending
                or (self.live and time.monotonic() - self._wall >= self.live_flush_s)):
            self.flush()

    def flush(self, *, final: bool = False) -> None:
        """Send what is buffered (holding back buckets that may still grow unless ``final``)."""
        rr = self.rr
        torque_lo = torque_hi = None
        for s in self.series.values():
            idx, val = s.take(final)
            if not len(idx):
                continue
            ns = grid_ns(idx, s.rate_hz)
            self.rec.send_columns(
                s.entity, indexes=[rr.TimeColumn(TIMELINE, duration=ns.view("timedelta64[ns]"))],
                columns=rr.Scalars.columns(scalars=val))
            if s.entity.startswith("/torque/"):
                torque_lo = int(ns[0]) if torque_lo is None else min(torque_lo, int(ns[0]))
                torque_hi = int(ns[-1]) if torque_hi is None else max(torque_hi, int(ns[-1]))
        if torque_lo is not None and self.rig is not None and self.rig.torque is not None:
            self._search_range(torque_lo, torque_hi)
        for base, mp in self.maps.items():
            if mp.dirty:
                self.rec.set_time(TIMELINE, duration=np.timedelta64(mp.t_ns, "ns"))
                seen = mp.data[np.isfinite(mp.data)]
                vr = (float(seen.min()), float(seen.max())) if len(seen) else None
                self.rec.log(f"{base}/clearance_map",   # explicit range: the NaNs would spoil it
                             rr.Tensor(mp.data.copy(), dim_names=["blade", "revolution"],
                                       value_range=vr))
                self.rec.reset_time()
                mp.dirty = False
        self._pending = sum(s.count for s in self.series.values())
        self._flushed_ns, self._wall = self._head_ns, time.monotonic()
        if self.live:
            self._send_blueprint()

    def _search_range(self, lo: int, hi: int) -> None:
        """The tracker's search range as two flat lines over the span just sent."""
        from stages.torque.settings import TrackerSettings  # moves to the chain's display
        tr = self.rig.torque.setting(TrackerSettings)
        ns = np.array([lo, hi], np.int64).view("timedelta64[ns]")
        for name, f in (("f_min", tr.f_min_hz), ("f_max", tr.f_max_hz)):
            entity = f"/torque/tracker/search_range/{name}"
            if entity not in self.entities:
                self.entities.add(entity)
                style = self.rr.SeriesLines(names=f"search {name[2:]}", colors=[_PALETTE[name]],
                                            widths=[1.0])
                self.rec.log(entity, style, static=True)
            self.rec.send_columns(entity, indexes=[self.rr.TimeColumn(TIMELINE, duration=ns)],
                                  columns=self.rr.Scalars.columns(scalars=[f, f]))

    def _send_blueprint(self) -> None:
        if not self.blueprint or not self.entities:
            return
        tabs = dashboards(self.entities, self.rig)
        if tabs != self._tabs:
            self._tabs = tabs
            self.rec.send_blueprint(to_blueprint(tabs), make_active=True, make_default=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.flush(final=True)
        self._send_blueprint()
        self.rec.flush(timeout_sec=60.0)
        self.rec.disconnect()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# -- where the recording goes -----------------------------------------------------------


@dataclass
class RerunTargets:
    """Where to send the log: any combination of a file, a viewer, a server and a spawned viewer."""

    save: Path | None = None
    connect: str | None = None
    serve: bool = False
    bind: str = "127.0.0.1"
    grpc_port: int = 9876
    web_port: int = 9090
    spawn: bool = False

    @property
    def any(self) -> bool:
        return bool(self.save or self.connect or self.serve or self.spawn)

    @property
    def live(self) -> bool:
        return bool(self.connect or self.serve or self.spawn)


def _host_port(url: str) -> tuple[str, int]:
    u = urlparse(url)
    if u.scheme not in ("rerun", "rerun+http", "rerun+https") or u.path.rstrip("/") != "/proxy":
        raise UserError(f"{url}: a rerun viewer URL looks like rerun+http://127.0.0.1:9876/proxy")
    return u.hostname or "127.0.0.1", u.port or (443 if u.scheme == "rerun+https" else 9876)


def _reachable(host: str, port: int, timeout: float = 2.0) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def rerun_cli() -> list[str]:
    """The rerun viewer/server binary that ships with the SDK (not its Python wrapper script,
    which would leave the binary running when stopped)."""
    try:
        import rerun_cli as pkg
        exe = Path(pkg.__file__).with_name("rerun")
        if exe.exists():
            return [str(exe)]
    except ImportError:
        pass
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun_cli"]


class ViewerServer:
    """``rerun --serve-web``: a gRPC server and a web viewer bound to ``bind``, as a child process.

    It outlives the replay, so a browser opened later still gets the whole recording; stop it
    with :meth:`stop` (the command waits for Ctrl-C).
    """

    def __init__(self, bind: str = "127.0.0.1", grpc_port: int = 9876, web_port: int = 9090,
                 memory_limit: str = "2GiB", timeout_s: float = 20.0):
        self.host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
        for port in (grpc_port, web_port):
            if _reachable(self.host, port, 0.5):
                raise UserError(f"port {port} on {bind} is already in use "
                                "(choose --rerun-port / --rerun-web-port)")
        self.grpc_port, self.web_port = grpc_port, web_port
        self.log = tempfile.TemporaryFile(mode="w+")    # the server's log (a pipe would fill up)
        self.proc = subprocess.Popen(
            [*rerun_cli(), "--serve-web", "--bind", bind, "--port", str(grpc_port),
             "--web-viewer-port", str(web_port), "--server-memory-limit", memory_limit],
            stdout=subprocess.DEVNULL, stderr=self.log,
            start_new_session=True)   # a Ctrl-C at the terminal stops the replay, not the server
        deadline = time.monotonic() + timeout_s
        while not (_reachable(self.host, grpc_port, 0.2) and _reachable(self.host, web_port, 0.2)):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                self.log.seek(0)
                last = (self.log.read().strip().splitlines() or ["timeout"])[-1]
                raise UserError(f"rerun --serve-web did not start: {last}")
            time.sleep(0.1)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str:
        return f"http://{self.host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def wait(self) -> None:
        """Block until the server exits or Ctrl-C."""
        try:
            self.proc.wait()
        except KeyboardInterrupt:
            pass

    def stop(self) -> None:
        """End the server (its own process group: nothing of it is left behind)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_recording(targets: RerunTargets, *, recording_id: str | None = None):
    """A ``RecordingStream`` logging to ``targets``, and the :class:`ViewerServer` if one was started."""
    import rerun as rr
    if targets.spawn and not has_display():
        raise UserError("--rerun-spawn needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is set; "
                        "use --rerun FILE.rrd, --rerun-serve or --rerun-connect URL instead")
    if targets.save and not Path(targets.save).parent.is_dir():
        raise UserError(f"{targets.save}: no such folder {Path(targets.save).parent}")
    sinks, server = [], None
    if targets.connect:
        host, port = _host_port(targets.connect)
        if not _reachable(host, port):
            raise UserError(f"no rerun viewer listens at {targets.connect} (start one with `rerun`)")
        sinks.append(rr.GrpcSink(targets.connect))
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    if targets.spawn:
        port = targets.grpc_port + 1 if targets.serve else targets.grpc_port
        rr.spawn(port=port, connect=False, recording=rec)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
    if targets.serve:
        server = ViewerServer(targets.bind, targets.grpc_port, targets.web_port)
        sinks.append(rr.GrpcSink(server.grpc_url))
    if targets.save:
        sinks.append(rr.FileSink(str(targets.save)))
    rec.set_sinks(*sinks)
    return rec, server


# -- the command line ------------------------------------------------------------------

DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"


def add_arguments(p) -> None:
    """The ``--rerun*`` options of ``rotorscope replay``."""
    g = p.add_argument_group("rerun (live visual debugging; any combination)")
    g.add_argument("--rerun", type=Path, metavar="FILE.rrd",
                   help="write a rerun recording with its blueprint")
    g.add_argument("--rerun-connect", nargs="?", const=DEFAULT_URL, metavar="URL",
                   help=f"stream to a running rerun viewer (default {DEFAULT_URL})")
    g.add_argument("--rerun-serve", action="store_true",
                   help="serve the recording over gRPC with a web viewer (kept up until Ctrl-C)")
    g.add_argument("--rerun-bind", default="127.0.0.1", metavar="ADDR",
                   help="with --rerun-serve: address to bind (default 127.0.0.1, this machine only)")
    g.add_argument("--rerun-port", type=int, default=9876, metavar="PORT",
                   help="with --rerun-serve/--rerun-spawn: gRPC port (default 9876)")
    g.add_argument("--rerun-web-port", type=int, default=9090, metavar="PORT",
                   help="with --rerun-serve: web viewer port (default 9090)")
    g.add_argument("--rerun-spawn", action="store_true",
                   help="start a native rerun viewer (needs a display)")
    g.add_argument("--rerun-budget", type=float, default=DEFAULT_BUDGET, metavar="N",
                   help=f"display budget: samples per series per second of recording, min/max "
                        f"decimated beyond it (default {DEFAULT_BUDGET}; 0 = every sample)")


class RerunOutput:
    """What the ``--rerun*`` options ask for: the sinks for ``replay``, and a server to keep up."""

    def __init__(self, args, rig: Rig | None, *, command: str | None = None):
        self.targets = RerunTargets(save=args.rerun, connect=args.rerun_connect, serve=args.rerun_serve,
                                    bind=args.rerun_bind, grpc_port=args.rerun_port,
                                    web_port=args.rerun_web_port, spawn=args.rerun_spawn)
        if args.rerun_budget < 0:
            raise UserError(f"--rerun-budget must be >= 0, got {args.rerun_budget:g}")
        for name in ("rerun_port", "rerun_web_port"):
            if not 0 < getattr(args, name) < 65536:
                raise UserError(f"--{name.replace('_', '-')}: not a port number: {getattr(args, name)}")
        self.sinks, self.server = [], None
        if not self.targets.any:
            return
        rec, self.server = open_recording(self.targets)
        if self.server is not None:
            print(f"rerun web viewer: {self.server.web_url}", file=sys.stderr)
        self.sinks.append(RerunSink(rec, rig=rig, source=str(args.recording), command=command,
                                    budget=args.rerun_budget, live=self.targets.live))

    def finish(self) -> None:
        """With ``--rerun-serve``, keep serving until Ctrl-C."""
        if self.server is not None:
            print(f"rerun: serving at {self.server.web_url} (gRPC {self.server.grpc_url}); "
                  "Ctrl-C to stop", file=sys.stderr)
            self.server.wait()

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()


__all__ = ["DEFAULT_BUDGET", "RerunOutput", "RerunSink", "RerunTargets", "ViewerServer",
           "add_arguments", "grid_ns", "has_display", "minmax_events", "minmax_regular",
           "open_recording", "rerun_cli"]
