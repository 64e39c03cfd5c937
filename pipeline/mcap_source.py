"""MCAP source: a bench recording read as a stream of chunks, in time order, never whole.

:class:`McapSource` reads a finished file's summary (channels, time span, attachments; when the
writer died before writing one, a linear scan read only as far as asked, which the first
iteration takes over: :class:`pipeline.mcap_summary.Head`) and then its messages in time order,
through the damage-tolerant reader of :mod:`pipeline.mcap_scan`. :class:`pipeline.rechunk.Rechunker` places
each message on the global sample grid, whose index 0 is the recording origin (the earliest
message time), and cuts the processing chunks. :class:`RecordingReader` is what a source tells
about its recording, shared with :class:`pipeline.follow.FollowSource`.
"""

from __future__ import annotations

from collections import Counter
from contextlib import nullcontext
from pathlib import Path
from typing import Callable, Iterable, Iterator

from .chunk import Chunk, EventChunk, NS_PER_S
from .codec import CodecError, decode_samples
from .diagnostics import Coalescer, Diagnostic
from .errors import UserError
from .mcap_records import MAGIC
from .mcap_scan import McapScan, Problem, time_ordered
from .mcap_summary import SummaryInfo, open_recording, read_summary
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK
from .quality import QualityConfig
from .rechunk import ChannelState, Rechunker, message_problem

RIG_ATTACHMENT = "rig.toml"
#: messages are assumed shorter than this when seeking to ``--start``
MAX_MESSAGE_SPAN_NS = 10 * NS_PER_S
#: a channel ending this much (or one message span) before the others is reported
MIN_EARLY_END_NS = NS_PER_S // 20


class RecordingError(UserError, ValueError):
    """The file is not a readable recording, or lacks what was asked of it."""


def _open(path: Path):
    try:
        f = open_recording(path)
    except OSError as e:
        raise RecordingError(f"{path}: cannot open: {e.strerror}") from None
    head = f.read(len(MAGIC))
    if head[:5] != MAGIC[:5]:
        f.close()
        raise RecordingError(f"{path}: not an MCAP file")
    f.seek(0)
    return f


class RecordingReader:
    """What a source tells about the recording it reads: channels, time span, attachments, problems.

    Set as the source learns them: a finished file's from its summary, a growing one's as its
    records arrive. Every problem found while reading becomes a
    :class:`~pipeline.diagnostics.Diagnostic`, kept in :attr:`diagnostics` and passed to
    ``on_problem``.
    """

    def __init__(self, path: str | Path, topics, on_problem: Callable[[Diagnostic], None] | None):
        self.path = Path(path)
        self.topics = None if topics is None else list(topics)
        self.on_problem = on_problem
        self.available: dict[str, str] = {}          # topic -> schema name
        self.origin_ns: int | None = None            # sample index 0: the earliest message time
        self.end_ns: int | None = None
        self.attachments: dict[str, bytes] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.channels: dict[str, ChannelState] = {}  # what was read of each channel
        self.diagnostics: list[Diagnostic] = []
        self.position_ns: int | None = None          # the latest message time read
        self.message_counts: Counter[str] = Counter()  # messages read per topic, any schema

    @property
    def rig_text(self) -> str | None:
        data = self.attachments.get(RIG_ATTACHMENT)
        return None if data is None else data.decode("utf-8", errors="replace")

    @property
    def duration_s(self) -> float:
        if self.origin_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.origin_ns) / NS_PER_S

    def seconds_read(self) -> float:
        """Recording time from the origin to the latest message read."""
        if self.origin_ns is None or self.position_ns is None:
            return 0.0
        return (self.position_ns - self.origin_ns) / NS_PER_S

    def sample_topics(self) -> list[str]:
        return [t for t, s in self.available.items() if s == SAMPLE_CHUNK]

    def _report(self, d: Diagnostic) -> None:
        self.diagnostics.append(d)
        if self.on_problem is not None:
            self.on_problem(d)


class McapSource(RecordingReader):
    """A finished recording's chunks, in time order: iterate it (again and again).

    Damage never raises once the file is open: each problem becomes a
    :class:`~pipeline.diagnostics.Diagnostic`, passed to ``on_problem`` and kept in
    :attr:`diagnostics`, and the trusted rest is delivered.

    Parameters
    ----------
    path : str or Path
        The MCAP file; its summary is read at once (:class:`RecordingError` if it is not one).
    topics : iterable of str, optional
        The channels to read (each must exist, as SampleChunk or BladePassages); None: all.
    start_s, end_s : float, optional
        The time range to read, in seconds from the recording origin.
    chunk_ms : float, optional
        Processing chunks of this length on the global grid; None: as the messages come.
    on_gap : callable, optional
        Called ``(topic, index, missing_samples)`` for each gap found.
    on_problem : callable, optional
        Called with each :class:`~pipeline.diagnostics.Diagnostic`.
    quality : bool or iterable of str
        The sample checks of :mod:`pipeline.quality` on every channel (True) or on these: those
        channels are delivered as floats with NaN for untrusted samples.
    quality_config : QualityConfig
        How long a run must be to be flat or clipped.
    summary : SummaryInfo, optional
        The file's summary as another source of it read it (:attr:`info`), not read again; a
        summary-less file's records that source read are taken over by the first iteration.
    """

    def __init__(self, path: str | Path, topics=None, *, start_s: float | None = None,
                 end_s: float | None = None, chunk_ms: float | None = None,
                 on_gap: Callable[[str, int, int], None] | None = None,
                 on_problem: Callable[[Diagnostic], None] | None = None,
                 quality: bool | Iterable[str] = False, quality_config: QualityConfig = QualityConfig(),
                 summary: SummaryInfo | None = None):
        super().__init__(path, topics, on_problem)
        self.start_s, self.end_s, self.chunk_ms, self.on_gap = start_s, end_s, chunk_ms, on_gap
        self.quality, self.quality_config = quality, quality_config
        if summary is None:
            with _open(self.path) as f:
                summary = read_summary(f)
        self.info = summary
        self._summarised()
        self._check_topics()

    def _summarised(self) -> None:
        """The summary's channels, time span, attachments and metadata (:mod:`pipeline.mcap_summary`)."""
        info = self.info
        self.summary, self.index_problem = info.summary, info.index_problem
        self.available, self.origin_ns, self.end_ns = info.available, info.origin_ns, info.end_ns
        self.attachments, self.metadata = info.attachments, info.metadata

    @property
    def end_known(self) -> bool:
        """Whether :attr:`end_ns` is the data's end: a summary-less file's is known once it was
        read to its end (iterate the source)."""
        return self.info.end_known

    def find(self, topics: Iterable[str] = (), attachment: str | None = None) -> None:
        """A summary-less file read on until ``topics`` are in :attr:`available` and
        ``attachment`` in :attr:`attachments`, or to its end (a finished file's summary has them)."""
        head, want = self.info.head, set(topics)
        if head is not None:
            head.until(lambda: want <= self.available.keys()
                       and (attachment is None or attachment in self.attachments))
            self._summarised()

    @property
    def rig_text(self) -> str | None:
        self.find(attachment=RIG_ATTACHMENT)
        return super().rig_text

    def _check_topics(self) -> None:
        if self.topics is None:
            return
        self.find(self.topics)
        missing = [t for t in self.topics if t not in self.available]
        if missing:
            have = ", ".join(sorted(self.available)) or "none"
            raise RecordingError(f"{self.path}: no channel {', '.join(missing)} (it has: {have})")
        wrong = [t for t in self.topics if self.available[t] not in (SAMPLE_CHUNK, BLADE_PASSAGES)]
        if wrong:
            raise RecordingError(
                f"{self.path}: channel {wrong[0]} has schema {self.available[wrong[0]]!r}, "
                f"expected {SAMPLE_CHUNK} or {BLADE_PASSAGES}")

    def _indexed(self, scan: McapScan, first_ns: int | None = None, hi_ns: int | None = None):
        """The message groups of the summary's chunks overlapping ``first_ns..hi_ns``."""
        s = self.summary
        scan.schemas.update({k: v.name for k, v in s.schemas.items()})
        scan.channels.update({k: (c.topic, c.schema_id) for k, c in s.channels.items()})
        return scan.indexed(c for c in s.chunk_indexes
                            if (first_ns is None or c.message_end_time >= first_ns)
                            and (hi_ns is None or c.message_start_time < hi_ns))

    # -- problems ------------------------------------------------------------------------
    def _scan_problem(self, p: Problem) -> None:
        t = p.t_ns
        if p.kind in ("truncated", "unfinished"):
            t = self.end_ns if t is None else t
        if t is None:
            t = (self.position_ns if self.position_ns is not None else self.origin_ns) or 0
        self._coalesce.add(p.kind, "", t, p.duration_ns, 0, lambda n, m, d, p=p: p.detail
                           if n == 1 else f"{n} damaged records over {d:.3f} s, the last: {p.detail}")

    def _reordered(self, g, latest_ns: int, late: bool) -> None:
        if late:
            what = ("starts before data already read out (displaced beyond the reordering window, "
                    "or the chunk index lies about its times): its messages come out of time order")
        else:
            what = (f"ends {(latest_ns - g.end_ns) / NS_PER_S:.6f} s before data stored ahead of it "
                    "begin: merged back into time order")
        self._coalesce.note("reordered", "", g.start_ns, f"the chunk at byte {g.offset} {what}",
                            g.end_ns - g.start_ns)

    def _duplicate(self, g, original) -> None:
        self._coalesce.note("overlap", "", g.start_ns, f"the chunk at byte {g.offset} repeats the "
                            f"chunk at byte {original.offset}: skipped", g.end_ns - g.start_ns)

    # -- iteration ------------------------------------------------------------------------
    def __iter__(self) -> Iterator[Chunk | EventChunk]:
        topics = self.topics if self.topics is not None else [
            t for t, s in self.available.items() if s in (SAMPLE_CHUNK, BLADE_PASSAGES)]
        self.channels, self.diagnostics, self.message_counts = {}, [], Counter()
        self._coalesce = Coalescer(self._report)
        if self.origin_ns is None:
            with _open(self.path) as f:
                for _ in McapScan(f, report=self._scan_problem).linear():
                    pass
            self._coalesce.flush()
            self._report(Diagnostic("no_data", "", 0, "no message could be read"))
            return
        if self.index_problem:
            self._report(Diagnostic("corrupt", "", self.origin_ns, self.index_problem))
        origin = self.origin_ns
        lo_ns = None if self.start_s is None else origin + round(self.start_s * NS_PER_S)
        hi_ns = None if self.end_s is None else origin + round(self.end_s * NS_PER_S)
        first_ns = origin if lo_ns is None else max(origin, lo_ns - MAX_MESSAGE_SPAN_NS)
        grid = Rechunker(origin, self._coalesce, chunk_ms=self.chunk_ms, quality=self.quality,
                         quality_config=self.quality_config, lo_ns=lo_ns, hi_ns=hi_ns,
                         on_gap=self.on_gap)
        self.channels = grid.channels
        self.position_ns = origin
        wanted = set(topics)
        head = self.info.head
        with _open(self.path) if head is None else nullcontext() as f:
            if head is None:
                scan = McapScan(f, report=self._scan_problem)
                groups = self._indexed(scan, first_ns, hi_ns)
            else:   # the records planning read, then on: one pass over the file
                scan, groups = head.take(self._scan_problem)
            unknown: set[int] = set()
            for m in time_ordered(groups, on_reorder=self._reordered, on_duplicate=self._duplicate,
                                  ordered=head is None):
                if m.log_time < first_ns or (hi_ns is not None and m.log_time >= hi_ns):
                    continue
                ch = scan.channels.get(m.channel_id)
                if ch is None:
                    if m.channel_id not in unknown:
                        unknown.add(m.channel_id)
                        self._coalesce.note("bad_message", "", m.log_time, f"messages of channel id "
                                            f"{m.channel_id}, whose definition was lost: skipped")
                    continue
                topic = ch[0]
                self.message_counts[topic] += 1
                if topic not in wanted:
                    continue
                if m.log_time > self.position_ns + self._coalesce.merge_ns:
                    self._coalesce.expire(m.log_time - MAX_MESSAGE_SPAN_NS)
                self.position_ns = max(self.position_ns, m.log_time)
                name = scan.schemas.get(ch[1], "")
                if name == SAMPLE_CHUNK:
                    yield from grid.samples(topic, m.data, m.log_time)
                elif name == BLADE_PASSAGES:
                    ev = grid.events(topic, m.data, m.log_time)
                    if ev is not None:
                        yield ev
        yield from grid.flush()
        self._summarised()   # a summary-less file's end, now read to it
        self._ends(topics, grid)
        self._coalesce.flush()

    def _ends(self, topics, grid: Rechunker) -> None:
        """Channels that end before the others (or have no data at all)."""
        ends = {t: grid.end_ns(st) for t, st in self.channels.items() if st.messages}
        for t in topics:
            if t not in ends:
                self._report(Diagnostic("no_data", t, self.origin_ns or 0,
                                        "no message in the range read"))
        sample_ends = {t: e for t, e in ends.items() if self.channels[t].schema == SAMPLE_CHUNK}
        if not sample_ends:
            return
        last = max(sample_ends.values())
        slack = max(MIN_EARLY_END_NS, max(st.max_span_ns for st in self.channels.values()))
        for t, e in sample_ends.items():
            if last - e > slack:
                self._report(Diagnostic("ended_early", t, e, f"data stop {(last - e) / NS_PER_S:.6f}"
                                        " s before the other channels' end", last - e))

    def rates(self, topics: Iterable[str]) -> dict[str, float]:
        """The rate of each SampleChunk topic, from its first readable message (the first one
        the source keeps: :func:`pipeline.rechunk.message_problem`); a summary-less file's from
        the records it has read, read on as far as needed."""
        topics = list(topics)
        self.find(topics)
        want = {t for t in topics if self.available.get(t) == SAMPLE_CHUNK}
        out: dict[str, float] = {}
        if not want or self.origin_ns is None:
            return out
        head = self.info.head
        if head is not None:
            self._first_rates(head.scan, head.groups(), want, out)
            self._summarised()   # (the origin from the records read)
            if len(out) == len(want) or head.kept is not None:
                return out
        with _open(self.path) as f:   # more read than a head keeps: read again
            scan = McapScan(f)
            indexed = head is None
            self._first_rates(scan, self._indexed(scan) if indexed else scan.linear(), want, out,
                              indexed)
        return out

    def _first_rates(self, scan: McapScan, groups, want: set[str], out: dict[str, float],
                     ordered: bool = False) -> None:
        for m in time_ordered(groups, ordered=ordered):
            topic = scan.channels.get(m.channel_id, ("", 0))[0]
            if topic in want and topic not in out:
                try:
                    t0, rate, _, _ = decode_samples(m.data)
                except CodecError:
                    continue
                if message_problem(t0, rate, m.log_time, self.origin_ns) is None:
                    out[topic] = rate
                if len(out) == len(want):
                    return

    def progress(self) -> float:
        """Fraction of the selected time range read so far."""
        if self.origin_ns is None or self.end_ns is None:
            return 1.0
        lo = self.origin_ns + round((self.start_s or 0) * NS_PER_S)
        hi = self.end_ns if self.end_s is None else min(self.end_ns, self.origin_ns + round(self.end_s * NS_PER_S))
        if hi <= lo:
            return 1.0
        at = lo if self.position_ns is None else self.position_ns
        return min(1.0, max(0.0, (at - lo) / (hi - lo)))


__all__ = ["McapSource", "RIG_ATTACHMENT", "RecordingError", "RecordingReader"]
