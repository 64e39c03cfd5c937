"""The default rerun layout: dashboards built from the entities that exist.

:func:`dashboards` is a pure function from the set of logged entity paths (and each chain's
display with its rig sections, which name the raw inputs and the probes) to plain data — tabs of
views, each view a list of entity paths — so the layout is testable without a viewer;
:func:`to_blueprint` turns it into a ``rerun.blueprint.Blueprint``.

The tabs: each chain's own, in the order the chains are registered (their displays,
:mod:`pipeline.display`: the torque chain's in ``stages/torque/display.py``, the clearance
chain's in ``stages/clearance/display.py``), then **Diagnostics** (the problems the source
found, as a text log) and **Other** for any entity no dashboard claims, so a renamed
intermediate is never hidden. A view whose entities do not exist is left out, and so is a tab
without views (a rig with only torque shows only the torque tabs).
"""

from __future__ import annotations

from typing import Iterable

from .diagnostics import DIAGNOSTICS_TOPIC as DIAGNOSTICS
from .display import Displays, Tab, View


def _claimed(pattern: str, entity: str) -> bool:
    if pattern.endswith("/**"):
        base = pattern[:-3]
        return entity == base or entity.startswith(base + "/")
    return entity == pattern


def dashboards(entities: Iterable[str], displays: Displays) -> list[Tab]:
    """The tabs for these entity paths (see the module docstring)."""
    entities, claimed = set(entities), []
    tabs = [t for display, sections in displays for t in display.tabs(entities, sections, claimed)]
    if DIAGNOSTICS in entities:
        tabs.append(Tab("Diagnostics", (View("Problems found in the recording", (DIAGNOSTICS,), "log"),)))
        claimed.append(DIAGNOSTICS)
    rest = sorted(e for e in entities
                  if not e.startswith("/__") and not any(_claimed(p, e) for p in claimed))
    groups: dict[str, list[str]] = {}
    for e in rest:
        groups.setdefault("/".join(e.split("/")[:3]), []).append(e)
    if groups:
        tabs.append(Tab("Other", tuple(View(g, tuple(es)) for g, es in groups.items())))
    return tabs


def to_blueprint(tabs: list[Tab]):
    """A ``rerun.blueprint.Blueprint``: one tab per dashboard, its views in a two-column grid."""
    import rerun.blueprint as rrb

    containers = []
    for tab in tabs:
        views = []
        for v in tab.views:
            contents = [f"+ {e}" for e in v.entities]
            if v.kind == "log":
                views.append(rrb.TextLogView(origin=v.entities[0], name=v.name))
            elif v.kind == "tensor":
                views.append(rrb.TensorView(origin=v.entities[0], name=v.name,
                                            scalar_mapping=rrb.TensorScalarMapping(colormap="turbo")))
            else:
                views.append(rrb.TimeSeriesView(origin="/", contents=contents, name=v.name,
                                                plot_legend=rrb.PlotLegend(visible=True)))
        containers.append(rrb.Grid(*views, grid_columns=2 if len(views) > 1 else 1, name=tab.name))
    if not containers:
        return rrb.Blueprint(collapse_panels=True)
    return rrb.Blueprint(rrb.Tabs(*containers, active_tab=0), collapse_panels=True)


__all__ = ["dashboards", "to_blueprint"]
