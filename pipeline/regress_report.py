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


def _overlay(ax, ax_diff, x, e: dict, a: dict, key: str, tol: dict, xlabel: str, ylabel: str,
             points: bool) -> None:
    """Expected and actual ``key`` over ``x``, and below them actual - expected in its band."""
    import numpy as np

    ye, ya = np.asarray(e[key], dtype=float), np.asarray(a[key], dtype=float)
    style = {"marker": "o", "ls": "none", "ms": 4} if points else {"lw": 1.2}
    ax.plot(x, ye, label="expected", **style)
    ax.plot(x, ya, label="actual", **{**style, "marker": "x"} if points else {"ls": "--", "lw": 1.2})
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=8)
    allowed = float(tol["abs"]) + float(tol["rel"]) * np.abs(ye)
    ax_diff.fill_between(x, -allowed, allowed, color="0.85", step="mid", label="tolerance")
    ax_diff.plot(x, ya - ye, "r" + ("x" if points else "-"), lw=1, label="actual - expected")
    ax_diff.set_ylabel("difference")
    ax_diff.set_xlabel(xlabel)
    ax_diff.legend(loc="best", fontsize=8)
    for a_ in (ax, ax_diff):
        a_.grid(alpha=0.3)


def _panels(e: dict, a: dict, topic: str) -> list[tuple]:
    """(x, expected table, actual table, key, tolerance, x label, y label, points) to draw."""
    import numpy as np

    def times(n):
        return e["start_s"] + (np.arange(n) + 0.5) * e["duration_s"] / max(1, n)

    if "trace" in e and "trace" in a and len(e["trace"]) == len(a["trace"]):
        return [(times(len(e["trace"])), e, a, "trace", e["tolerance"], "time, s",
                 f"{topic} [{e.get('unit', '')}]", False)]
    panels = []
    for col, block in e.items():
        other = a.get(col)
        if isinstance(block, dict) and "trace" in block and isinstance(other, dict) \
                and len(block["trace"]) == len(other.get("trace", ())):
            panels.append((times(len(block["trace"])), block, other, "trace", block["tolerance"],
                           "time, s", f"{col} (bucket means)", False))
    pe, pa = e.get("per_blade"), a.get("per_blade")
    if pe and pa and pe["blade"] == pa["blade"]:
        panels.append((np.asarray(pe["blade"]), pe, pa, "mean", pe["tolerance"], "blade",
                       f"{pe['column']}: mean per blade", True))
    return panels


def plot_topic(path: Path, o: Outcome, topic: str) -> bool:
    """Overlay expected and actual traces of ``topic``; False when there is nothing to draw."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e, a = o.expected["topics"].get(topic), o.actual["topics"].get(topic)
    panels = [] if e is None or a is None else _panels(e, a, topic)
    if not panels:
        return False
    fig, axes = plt.subplots(2 * len(panels), 1, figsize=(9, 4.4 * len(panels)), squeeze=False,
                             gridspec_kw={"height_ratios": [2, 1] * len(panels)})
    for k, (x, pe, pa, key, tol, xlabel, ylabel, points) in enumerate(panels):
        _overlay(axes[2 * k, 0], axes[2 * k + 1, 0], x, pe, pa, key, tol, xlabel, ylabel, points)
    w = _worst([m for m in o.moves if m.topic == topic])
    fig.suptitle(f"{o.recording.name}: {topic}" + (f" — worst: {w.quantity}" if w else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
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
