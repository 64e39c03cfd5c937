"""How a series looks in the rerun viewer: its colour, label and line style.

:class:`SeriesStyle` merges what the chains' displays (:mod:`pipeline.display`) say about their
series — colours by the last path component or by a group anywhere in the path, labels without
the chains' topic prefixes, step lines — and falls back on a colour hashed from the path, so
that any entity gets a stable colour. The simulator's truth is translucent grey under the
estimates; one line per blade takes its hue from the blade's number.
"""

from __future__ import annotations

import colorsys

from .chunk import NS_PER_S
from .display import Displays

#: series at least this fast are drawn with the viewer's min/max aggregation when zoomed out
MINMAX_AGGREGATION_HZ = 1000.0
#: the simulator's truth: translucent grey, so the estimate stays visible on top of it
TRUTH = (128, 128, 128, 170)
TRUTH_PREFIX = "/truth/"
LINE_WIDTH, TRUTH_WIDTH, POINT_SIZE = 1.0, 0.75, 2.5
#: hues of series no display colours: steps of the golden ratio spread them round the circle
HUE_STEP = 0.618033988749895
#: saturation and value of those colours, and of the per-blade lines (hue: the blade's number)
HASHED_SV, BLADE_SV = (0.65, 0.85), (0.75, 0.9)
BLADE_PREFIX = "blade_"


def _hue(h: float, saturation: float, value: float) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, saturation, value)
    return int(255 * r), int(255 * g), int(255 * b)


class SeriesStyle:
    """The look of each series, from the displays (where two disagree, the chain registered first wins)."""

    def __init__(self, displays: Displays):
        ds = [d for d, _ in displays]
        self.colours: dict[str, tuple[int, ...]] = {}
        self.group_colours: dict[str, tuple[int, ...]] = {}
        for d in ds:
            for k, v in d.colours.items():
                self.colours.setdefault(k, v)
            for k, v in d.group_colours.items():
                self.group_colours.setdefault(f"/{k}/", v)
        self.steps = frozenset().union(*(d.steps for d in ds))
        self.prefixes = sorted({p for d in ds for p in d.label_prefixes}, key=len, reverse=True)

    def colour(self, entity: str) -> tuple[int, ...]:
        if entity.startswith(TRUTH_PREFIX):
            return TRUTH
        for group, colour in self.group_colours.items():
            if group in entity:
                return colour
        last = entity.rsplit("/", 1)[-1]
        if last in self.colours:
            return self.colours[last]
        return _hue(sum(map(ord, entity)) * HUE_STEP, *HASHED_SV)

    def blade_colour(self, base: str, blade: int, blades: int) -> tuple[int, ...]:
        """The line of one blade of the passages under ``base``."""
        return TRUTH if base.startswith(TRUTH_PREFIX) else _hue(blade / max(1, blades), *BLADE_SV)

    def label(self, entity: str) -> str:
        last = entity.rsplit("/", 1)[-1]
        if last.startswith(BLADE_PREFIX):
            return "blade " + last[len(BLADE_PREFIX):]
        for p in self.prefixes:
            if entity.startswith(p) and len(entity) > len(p):
                entity = entity[len(p):]
                break
        return " ".join(entity.strip("/").split("/"))

    def is_steps(self, entity: str) -> bool:
        """``entity`` is drawn as steps (``stepafter``), not as a line."""
        return entity.rsplit("/", 1)[-1] in self.steps

    def archetype(self, rr, entity: str, rate_hz: float, *, points: bool, colour=None):
        """The static ``SeriesPoints``/``SeriesLines`` that styles ``entity`` (``colour``: its own)."""
        colour = colour or self.colour(entity)
        label = self.label(entity)
        if points:
            return rr.SeriesPoints(names=label, colors=[colour], marker_sizes=[POINT_SIZE])
        kw = {}
        if rate_hz >= MINMAX_AGGREGATION_HZ and rate_hz != NS_PER_S:
            kw["aggregation_policy"] = "minmax"
        if self.is_steps(entity):
            kw["interpolation_mode"] = "stepafter"
        width = TRUTH_WIDTH if entity.startswith(TRUTH_PREFIX) else LINE_WIDTH
        return rr.SeriesLines(names=label, colors=[colour], widths=[width], **kw)


__all__ = ["LINE_WIDTH", "SeriesStyle", "TRUTH"]
