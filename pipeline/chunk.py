"""Chunks: what flows between stages.

A :class:`Chunk` is a run of uniformly sampled values of one signal. Its position is the
absolute integer sample index ``start`` on the signal's sample grid, whose index 0 sits at
``origin_ns`` on the recording clock; a stage never accumulates float time. An
:class:`EventChunk` carries irregular results (one row per event, struct of arrays) whose
``index`` column places each event on a sample grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NS_PER_S = 1_000_000_000


def index_to_ns(origin_ns: int, index: int, rate_hz: float) -> int:
    """Recording-clock time (ns) of sample ``index``, rounded to the nearest ns."""
    if float(rate_hz).is_integer():
        r = int(rate_hz)
        q, m = divmod(int(index), r)
        return origin_ns + q * NS_PER_S + (2 * m * NS_PER_S + r) // (2 * r)
    return origin_ns + round(int(index) * NS_PER_S / rate_hz)


def indices_to_ns(origin_ns: int, index: np.ndarray, rate_hz: float) -> np.ndarray:
    """Vectorised :func:`index_to_ns` for an int64 array (no overflow for long recordings)."""
    index = np.asarray(index, dtype=np.int64)
    if float(rate_hz).is_integer():
        r = np.int64(int(rate_hz))
        q, m = np.divmod(index, r)
        return origin_ns + q * NS_PER_S + (2 * m * NS_PER_S + r) // (2 * r)
    return origin_ns + np.round(index.astype(np.float64) * (NS_PER_S / rate_hz)).astype(np.int64)


def ns_to_index(origin_ns: int, t_ns: int, rate_hz: float) -> int:
    """Nearest sample index of recording time ``t_ns`` on a grid with origin ``origin_ns``."""
    d = int(t_ns) - int(origin_ns)
    if float(rate_hz).is_integer():
        r = int(rate_hz)
        return (2 * d * r + NS_PER_S) // (2 * NS_PER_S)
    return round(d * rate_hz / NS_PER_S)


@dataclass(frozen=True, eq=False)
class Chunk:
    """A run of ``len(samples)`` samples of ``signal`` starting at sample ``start``."""

    signal: str
    start: int
    rate_hz: float
    samples: np.ndarray
    unit: str = ""
    origin_ns: int = 0

    def __post_init__(self):
        if self.samples.ndim != 1:
            raise ValueError(f"{self.signal}: samples must be one-dimensional")
        if not self.rate_hz > 0:
            raise ValueError(f"{self.signal}: rate must be positive, got {self.rate_hz}")

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def stop(self) -> int:
        """Index one past the last sample."""
        return self.start + len(self.samples)

    @property
    def t0_ns(self) -> int:
        return index_to_ns(self.origin_ns, self.start, self.rate_hz)

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.rate_hz

    def slice(self, lo: int, hi: int) -> "Chunk":
        """The part of this chunk between absolute indices ``lo`` and ``hi`` (clipped)."""
        lo = max(lo, self.start)
        hi = max(lo, min(hi, self.stop))
        return self.derive(self.samples[lo - self.start : hi - self.start], start=lo)

    def derive(self, samples: np.ndarray, *, signal: str | None = None, start: int | None = None,
               rate_hz: float | None = None, unit: str | None = None) -> "Chunk":
        """A chunk on the same clock with some attributes replaced."""
        return Chunk(
            signal=self.signal if signal is None else signal,
            start=self.start if start is None else start,
            rate_hz=self.rate_hz if rate_hz is None else rate_hz,
            samples=samples,
            unit=self.unit if unit is None else unit,
            origin_ns=self.origin_ns,
        )


@dataclass(frozen=True, eq=False)
class EventChunk:
    """Irregular events of ``signal``: equal-length columns, one row per event.

    ``fields["index"]`` (int64) places each event on the sample grid of ``rate_hz``; the other
    columns are named after the fields of the message ``kind`` (e.g. ``BladePassages``).
    ``stop`` is the watermark: every event before this sample index has been emitted.
    """

    signal: str
    fields: dict[str, np.ndarray]
    rate_hz: float
    stop: int
    kind: str = "BladePassages"
    origin_ns: int = 0
    unit: str = ""

    def __post_init__(self):
        lengths = {k: len(v) for k, v in self.fields.items()}
        if "index" not in self.fields:
            raise ValueError(f"{self.signal}: an event chunk needs an 'index' column")
        if len(set(lengths.values())) > 1:
            raise ValueError(f"{self.signal}: event columns differ in length: {lengths}")

    def __len__(self) -> int:
        return len(self.fields["index"])

    @property
    def t_ns(self) -> np.ndarray:
        return indices_to_ns(self.origin_ns, self.fields["index"], self.rate_hz)


def concat(chunks: list[Chunk]) -> Chunk:
    """Join abutting chunks of one signal (raises if they do not abut)."""
    if not chunks:
        raise ValueError("nothing to concatenate")
    first = chunks[0]
    pos = first.start
    for c in chunks:
        if c.start != pos:
            raise ValueError(f"{first.signal}: chunk at {c.start} does not abut {pos}")
        pos = c.stop
    return first.derive(np.concatenate([c.samples for c in chunks]))


__all__ = ["Chunk", "EventChunk", "NS_PER_S", "concat", "index_to_ns",
           "indices_to_ns", "ns_to_index"]
