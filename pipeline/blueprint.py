"""The default rerun layout: dashboards built from the entities that exist.

:func:`dashboards` is a pure function from the set of logged entity paths (and the rig, which names
the raw inputs) to plain data — tabs of views, each view a list of entity paths — so the layout is
testable without a viewer; :func:`to_blueprint` turns it into a ``rerun.blueprint.Blueprint``.

Tabs: **Torque** (speed; twist; torque with its validity; the tracker's three envelopes; ν against
its search range; stiffness), **Torque signals** (raw tachometers, carriers, vibration, phase ψ),
one **Clearance <probe>** tab per probe (raw code with the detected blade and gap extremes as
points, baseline and threshold; ΔC; clearance per blade, one series per blade, with the block
means as points; the blade × revolution clearance map; sensor temperature a), and
**Diagnostics** (the problems the source found, as a text log) and **Other** for any entity no
dashboard claims, so a renamed intermediate is never hidden. A view
whose entities do not exist is left out, and so is a tab without views (a rig with only torque
shows only the torque tabs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from .rig import Rig

SENSORS = ("gearbox", "turbine")
ENVELOPES = ("env_low", "env_mid", "env_high")


@dataclass(frozen=True)
class View:
    name: str
    entities: tuple[str, ...]     # entity paths; "X/**" means X and everything below it
    kind: str = "series"          # "series" (TimeSeriesView), "tensor" (TensorView), "log" (TextLogView)


@dataclass(frozen=True)
class Tab:
    name: str
    views: tuple[View, ...]


def _present(entities: set[str], wanted: Iterable) -> tuple[str, ...]:
    """The wanted entities that exist; a tuple in ``wanted`` is alternatives (the first present)."""
    out = []
    for w in wanted:
        if isinstance(w, tuple):
            out.extend(next((a for a in (_present(entities, [x]) for x in w) if a), ()))
        elif w.endswith("/**"):
            base = w[:-3]
            if any(e == base or e.startswith(base + "/") for e in entities):
                out.append(w)
        elif w in entities:
            out.append(w)
    return tuple(dict.fromkeys(out))


def _claimed(pattern: str, entity: str) -> bool:
    if pattern.endswith("/**"):
        base = pattern[:-3]
        return entity == base or entity.startswith(base + "/")
    return entity == pattern


def _tab(name: str, entities: set[str], views: list[tuple[str, list, str]],
         known: list[str]) -> Tab | None:
    """The views whose entities exist; every wanted pattern goes to ``known`` (not "Other")."""
    built = []
    for view_name, wanted, kind in views:
        known.extend(x for w in wanted for x in (w if isinstance(w, tuple) else (w,)))
        got = _present(entities, wanted)
        if got:
            built.append(View(view_name, got, kind))
    return Tab(name, tuple(built)) if built else None


def torque_tabs(entities: set[str], rig: Rig | None, known: list[str]) -> list[Tab]:
    tr = "/torque/tracker"
    dash = _tab("Torque", entities, [
        ("Speed (rad/s)", ["/torque/speed", "/truth/speed"], "series"),
        ("Twist (rad)", ["/torque/twist", "/truth/twist"], "series"),
        ("Torque (N·m)", ["/torque/torque", "/truth/torque"], "series"),
        ("Validity (bitmask) and tracker lock",
         ["/torque/valid", *(f"{tr}/{s}/lock" for s in SENSORS)], "series"),
        ("Tracker envelopes", [f"{tr}/{s}/{e}" for s in SENSORS for e in ENVELOPES], "series"),
        ("Tracker ν, line frequency vs search range (Hz)",
         [*(f"{tr}/{s}/{k}" for s in SENSORS for k in ("nu", "frequency")), "/torque/frequency",
          "/truth/frequency",
          f"{tr}/search_range/**"], "series"),
        ("Stiffness (N·m/rad)", ["/torque/stiffness", "/truth/stiffness"], "series"),
    ], known)
    raw = {}
    if rig is not None and rig.torque is not None:
        raw = {"gearbox": rig.torque.tach_gearbox, "turbine": rig.torque.tach_turbine}
    signals = _tab("Torque signals", entities, [
        *((f"{s.capitalize()} sensor: raw, carrier, vibration",
           [*([raw[s]] if s in raw else []), f"/torque/{s}/carrier", f"/torque/{s}/vibration"],
           "series") for s in SENSORS),
        ("Phase difference ψ (rad)", ["/torque/phase"], "series"),
        ("Phase stage flags", ["/torque/phase/flags"], "series"),
    ], known)
    return [t for t in (dash, signals) if t is not None]


def probe_names(entities: set[str], rig: Rig | None) -> list[str]:
    """Probes of the rig, then any other ``/clearance/<p>/...`` seen."""
    names = [p.name for p in rig.probes] if rig is not None else []
    for e in sorted(entities):
        parts = e.split("/")
        if len(parts) > 2 and parts[1] == "clearance" and parts[2] not in names:
            names.append(parts[2])
    return names


def clearance_tab(p: str, entities: set[str], rig: Rig | None, known: list[str]) -> Tab | None:
    c, t = f"/clearance/{p}", f"/truth/{p}"
    probe = [pr for pr in rig.probes if pr.name == p] if rig is not None else []
    raw = [pr.topic for pr in probe]
    opr = [pr.opr_topic for pr in probe if pr.opr_topic]
    return _tab(f"Clearance {p}", entities, [
        ("Raw code with detected blade and gap extremes",
         [*raw, f"{c}/baseline", f"{c}/threshold",
          (f"{c}/blade_extremes/code_blade", f"{c}/passages/code_blade"),
          (f"{c}/gap_extremes/code_gap", f"{c}/passages/code_gap")], "series"),
        ("ΔC (code)", [(f"{c}/delta_code/delta_code", f"{c}/passages/delta_code"), f"{c}/delta_code",
                       f"{c}/blade_mean/delta_code", f"{t}/passages/delta_code"], "series"),
        ("Clearance per blade (mm)", [f"{c}/clearance/**", f"{c}/blade_mean/clearance_mm",
                                      f"{t}/clearance/**"], "series"),
        ("Clearance map: blade × revolution (mm)", [f"{c}/clearance_map"], "tensor"),
        ("Truth clearance map (mm)", [f"{t}/clearance_map"], "tensor"),
        ("Sensor temperature a", [f"{c}/temperature", f"{t}/temperature"], "series"),
        ("Once-per-revolution (V)", opr, "series"),
    ], known)


def dashboards(entities: Iterable[str], rig: Rig | None = None) -> list[Tab]:
    """The tabs for these entity paths (see the module docstring)."""
    entities, claimed = set(entities), []
    tabs = torque_tabs(entities, rig, claimed)
    for p in probe_names(entities, rig):
        tab = clearance_tab(p, entities, rig, claimed)
        if tab is not None:
            tabs.append(tab)
    if "/diagnostics" in entities:
        tabs.append(Tab("Diagnostics", (View("Problems found in the recording", ("/diagnostics",), "log"),)))
        claimed.append("/diagnostics")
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


__all__ = ["Tab", "View", "dashboards", "to_blueprint"]
