"""Read a results (or any contract) MCAP whole into arrays — for scripts, tests and notebooks.

``load(path)`` gives one :class:`Signal` per SampleChunk topic (all samples concatenated, gaps
recorded) and one column dictionary per BladePassages topic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .chunk import Chunk, EventChunk, indices_to_ns


@dataclass
class Signal:
    topic: str
    rate_hz: float
    unit: str
    origin_ns: int
    start: int                     # sample index of the first sample
    samples: np.ndarray
    gaps: list[tuple[int, int]] = field(default_factory=list)  # (index, missing samples)

    @property
    def t_ns(self) -> np.ndarray:
        """Time of every sample (gaps excluded), ns on the recording clock."""
        idx = np.arange(len(self.samples), dtype=np.int64) + self.start
        for at, missing in self.gaps:
            idx[idx >= at] += missing
        return indices_to_ns(self.origin_ns, idx, self.rate_hz)

    @property
    def t_s(self) -> np.ndarray:
        return (self.t_ns - self.origin_ns) / 1e9


def load(path: str | Path, topics=None) -> tuple[dict[str, Signal], dict[str, dict[str, np.ndarray]]]:
    """All signals and event tables of ``path`` (optionally only ``topics``)."""
    from .mcap_source import McapSource

    src = McapSource(path, topics=topics)
    parts: dict[str, list[Chunk]] = {}
    events: dict[str, list[EventChunk]] = {}
    for item in src:
        if isinstance(item, EventChunk):
            events.setdefault(item.signal, []).append(item)
        else:
            parts.setdefault(item.signal, []).append(item)
    signals = {}
    for topic, cs in parts.items():
        st = src.channels[topic]
        signals[topic] = Signal(topic, cs[0].rate_hz, cs[0].unit, cs[0].origin_ns, cs[0].start,
                                np.concatenate([c.samples for c in cs]), list(st.gaps))
    tables = {t: {k: np.concatenate([e.fields[k] for e in es]) for k in es[0].fields if k != "index"}
              for t, es in events.items()}
    return signals, tables
