"""What a chain shows in the rerun viewer: its dashboards, colours, guide lines and per-blade splits.

A chain declares a :class:`ChainDisplay` as its ``ChainSpec.display``. The rerun sink
(:mod:`pipeline.rerun_sink`) and the default layout (:mod:`pipeline.blueprint`) learn everything
chain-specific from it, so that a new chain brings its own picture without an edit of
``pipeline/``:

- ``tabs(entities, sections, known)``: the chain's dashboards for the entities logged so far and
  the chain's rig sections (none when the rig is not known): a list of :class:`Tab` of
  :class:`View` s, built with :func:`tab`, which leaves out the views whose entities do not
  exist and adds every entity pattern it was given to ``known`` (what no tab claims goes to
  "Other", so a renamed intermediate is never hidden);
- ``colours`` of series by the last component of their entity path (``speed``), and
  ``group_colours`` by a component anywhere in it (every series under ``…/blade_mean/…``);
- ``steps``: series drawn as steps (flags, lock states), by their last component;
- ``label_prefixes``: topic prefixes left out of series labels (``/torque/speed`` is "speed");
- ``event_values``: the columns of event topics drawn as point series;
- ``guides(sections)``: constant lines (:class:`Guide`) drawn over the time span of the
  series under ``scope`` (a tracker's search range);
- ``blades``: a :class:`BladeSplit`, how the chain's passage topics split into one line per blade
  and a blade × revolution map.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class View:
    name: str
    entities: tuple[str, ...]     # entity paths; "X/**" means X and everything below it
    kind: str = "series"          # "series" (TimeSeriesView), "tensor" (TensorView), "log" (TextLogView)


@dataclass(frozen=True)
class Tab:
    name: str
    views: tuple[View, ...]


def present(entities: set[str], wanted: Iterable) -> tuple[str, ...]:
    """The wanted entities that exist; a tuple in ``wanted`` is alternatives (the first present)."""
    out = []
    for w in wanted:
        if isinstance(w, tuple):
            out.extend(next((a for a in (present(entities, [x]) for x in w) if a), ()))
        elif w.endswith("/**"):
            base = w[:-3]
            if any(e == base or e.startswith(base + "/") for e in entities):
                out.append(w)
        elif w in entities:
            out.append(w)
    return tuple(dict.fromkeys(out))


def tab(name: str, entities: set[str], views: list[tuple[str, list, str]],
        known: list[str]) -> Tab | None:
    """The views ``(name, wanted entities, kind)`` whose entities exist, as a tab (None if none
    does); every wanted pattern goes to ``known`` (not "Other")."""
    built = []
    for view_name, wanted, kind in views:
        known.extend(x for w in wanted for x in (w if isinstance(w, tuple) else (w,)))
        got = present(entities, wanted)
        if got:
            built.append(View(view_name, got, kind))
    return Tab(name, tuple(built)) if built else None


@dataclass(frozen=True)
class Guide:
    """A constant line over the time span of a chain's series (a tracker's search limit)."""

    entity: str
    label: str
    colour: RGB
    value: float


@dataclass(frozen=True)
class BladeSplit:
    """How an event topic ``<base>/<topic>`` with a ``blade`` column is drawn per blade.

    Its ``column`` becomes one line per blade, ``<base>/<lines>/blade_07``, instead of one
    point series; with a ``revolution`` column also a blade × revolution map of the last
    revolutions, ``<base>/<map>``. ``counts(sections)`` gives the blade count of each probe by
    name (the last component of ``base``); a probe the rig does not name learns it from the data.
    """

    topic: str
    column: str
    lines: str
    map: str
    counts: Callable[[tuple], Mapping[str, int]]


@dataclass(frozen=True)
class ChainDisplay:
    """One chain's part of the viewer (see the module docstring)."""

    tabs: Callable[[set[str], tuple, list[str]], list[Tab]]
    colours: Mapping[str, RGB] = field(default_factory=dict)
    group_colours: Mapping[str, RGB] = field(default_factory=dict)
    steps: frozenset[str] = frozenset()
    label_prefixes: tuple[str, ...] = ()
    event_values: tuple[str, ...] = ()
    scope: str = ""
    guides: Callable[[tuple], list[Guide]] | None = None
    blades: BladeSplit | None = None


#: every registered chain's display with its rig sections (none: the rig is not known)
Displays = tuple[tuple[ChainDisplay, tuple[Any, ...]], ...]

__all__ = ["BladeSplit", "ChainDisplay", "Displays", "Guide", "RGB", "Tab", "View", "present", "tab"]
