"""What ``rotorscope regress`` shows: the terminal table and the ``--report`` folder.

The report has one PNG per topic that moved, overlaying the expected and actual decimated
traces (and per-blade means for blade passages), and an ``index.md`` linking them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .regress_expect import Move, selected_topics


@dataclass
class Outcome:
    """One recording compared: its expectations, its new summary and what moved."""

    recording: Path
    expected: dict
    actual: dict
    moves: list[Move]

    def topics(self, intermediates: bool) -> list[str]:
        exp = selected_topics(self.expected["topics"], intermediates)
        act = selected_topics(self.actual["topics"], intermediates)
        return list(exp) + [t for t in act if t not in exp]


def _worst(moves: list[Move]) -> Move | None:
    return max(moves, key=lambda m: m.ratio) if moves else None


def table_rows(outcomes: list[Outcome], intermediates: bool) -> list[list[str]]:
    rows = [["recording", "topic", "count", "status", "worst quantity", "expected", "actual",
             "|diff|/allowed"]]
    for o in outcomes:
        topics = o.topics(intermediates)
        if not topics:
            rows.append([o.recording.name, "(no result topics)", "", "ok", "", "", "", ""])
        for t in topics:
            ms = [m for m in o.moves if m.topic == t]
            w = _worst(ms)
            count = o.actual["topics"].get(t, {}).get("count", "-")
            if w is None:
                rows.append([o.recording.name, t, str(count), "ok", "", "", "", ""])
            else:
                ratio = "" if w.allowed is None else f"{w.ratio:.3g}"
                rows.append([o.recording.name, t, str(count), f"MOVED ({len(ms)})", w.quantity,
                             _short(w.expected), _short(w.actual), ratio])
    return rows


def _short(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def format_table(rows: list[list[str]]) -> str:
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _plot_name(rec: Path, topic: str) -> str:
    return rec.name[:-len(".mcap")] + topic.replace("/", "_") + ".png"


def _trace_axes(ax, e: dict, a: dict, top_e: dict, top_a: dict, label: str) -> None:
    import numpy as np
    for top, block, style, name in ((top_e, e, "-", "expected"), (top_a, a, "--", "actual")):
        y = np.asarray(block["trace"], dtype=float)
        t = top["start_s"] + (np.arange(len(y)) + 0.5) * top["duration_s"] / max(1, len(y))
        ax.plot(t, y, style, label=name, lw=1.2)
    ax.set_xlabel("time, s")
    ax.set_ylabel(label)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)


def plot_topic(path: Path, o: Outcome, topic: str) -> bool:
    """Overlay expected and actual traces of ``topic``; False when one side has none."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e, a = o.expected["topics"].get(topic), o.actual["topics"].get(topic)
    if e is None or a is None:
        return False
    panels = []
    if "trace" in e and "trace" in a:
        panels.append(("trace", e, a, f"{topic} [{e.get('unit', '')}]"))
    for col, block in e.items():
        if isinstance(block, dict) and "trace" in block and "trace" in a.get(col, {}):
            panels.append(("trace", block, a[col], f"{col} (bucket means)"))
    if "per_blade" in e and "per_blade" in a:
        panels.append(("blades", e["per_blade"], a["per_blade"], e["per_blade"]["column"]))
    if not panels:
        return False
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 3.2 * len(panels)), squeeze=False)
    for ax, (kind, pe, pa, label) in zip(axes[:, 0], panels):
        if kind == "trace":
            _trace_axes(ax, pe, pa, e, a, label)
        else:
            ax.errorbar(pe["blade"], pe["mean"], yerr=pe["std"], fmt="o", ms=3, label="expected")
            ax.errorbar(pa["blade"], pa["mean"], yerr=pa["std"], fmt="x", ms=4, label="actual")
            ax.set_xlabel("blade")
            ax.set_ylabel(f"{label}: mean ± std")
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)
    w = _worst([m for m in o.moves if m.topic == topic])
    fig.suptitle(f"{o.recording.name}: {topic}" + (f" — worst: {w.quantity}" if w else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def write_report(folder: Path, outcomes: list[Outcome], intermediates: bool) -> Path:
    """PNG plots of the topics that moved and ``index.md`` with the table; returns the index."""
    folder.mkdir(parents=True, exist_ok=True)
    moved = [o for o in outcomes if o.moves]
    lines = ["# rotorscope regress report", "",
             f"{len(outcomes)} recordings, {len(moved)} with quantities outside their tolerance.", ""]
    rows = table_rows(outcomes, intermediates)
    lines += ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows[1:]]
    for o in moved:
        for topic in dict.fromkeys(m.topic for m in o.moves):
            lines += ["", f"## {o.recording.name}: {topic}", ""]
            lines += [f"- {m.describe()}" for m in o.moves if m.topic == topic]
            name = _plot_name(o.recording, topic)
            if plot_topic(folder / name, o, topic):
                lines += ["", f"![{o.recording.name} {topic}]({name})"]
    index = folder / "index.md"
    index.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return index


__all__ = ["Outcome", "format_table", "plot_topic", "table_rows", "write_report"]
