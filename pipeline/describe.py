"""What ``rotorscope info`` tells about a recording: channels with rates, durations and gaps,
attachments, metadata, the rig and the problems found, as one dictionary (``info --json``)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from .chunk import NS_PER_S
from .mcap_source import McapSource, RecordingError
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK


def describe(path: str | Path) -> dict:
    """Everything ``rotorscope info`` prints about the recording at ``path``."""
    src = McapSource(path)
    if src.origin_ns is None:
        raise RecordingError(f"{src.path}: no message could be read")
    for _ in src:
        pass
    chans = []
    for topic, schema in src.available.items():
        st = src.channels.get(topic)
        row = {"topic": topic, "schema": schema, "messages": src.message_counts[topic], "samples": 0}
        if st is not None:
            row.update(samples=st.samples, rate_hz=st.rate_hz, unit=st.unit, dtype=st.dtype,
                       gaps=st.gaps, overlaps=st.overlaps)
            if schema == SAMPLE_CHUNK and st.first_index is not None:
                row["start_s"] = st.first_index / st.rate_hz
                row["duration_s"] = (st.next_index - st.first_index) / st.rate_hz
            elif schema == BLADE_PASSAGES and st.first_ns is not None:
                row["start_s"] = (st.first_ns - src.origin_ns) / NS_PER_S
                row["duration_s"] = (st.last_ns - st.first_ns) / NS_PER_S
        chans.append(row)
    return {"path": str(src.path), "origin_ns": src.origin_ns, "duration_s": src.duration_s,
            "channels": chans, "attachments": {k: len(v) for k, v in src.attachments.items()},
            "metadata": src.metadata, "rig_text": src.rig_text,
            "indexed": src.summary is not None, "index_problem": src.index_problem,
            "diagnostics": [{**asdict(d), "time_s": d.time_s(src.origin_ns or 0)}
                            for d in src.diagnostics]}


__all__ = ["describe"]
