"""What the clearance chain shows in the rerun viewer (the protocol: :mod:`pipeline.display`).

One **Clearance <probe>** tab per probe of the rig, and per probe seen only in the data: the
raw code with the detected blade and gap extremes as points, baseline and threshold; ΔC; the
clearance of each blade as its own line (``/clearance/<probe>/clearance/blade_07``) with the
block means as points; the uncorrected clearance, the neighbour correction per blade and block,
the neighbour response κ_k; the blade × revolution clearance map of the
last revolutions; the sensor temperature ``a``; the once-per-revolution channel — each beside the
simulator's truth when the recording holds one.
"""

from __future__ import annotations

from pipeline.display import BladeSplit, ChainDisplay, Tab, tab

COLOURS = {
    "code": (170, 170, 170), "raw": (170, 170, 170), "code_blade": (214, 39, 40),
    "code_gap": (44, 160, 44), "baseline": (255, 127, 14), "threshold": (148, 103, 189),
    "delta_code": (31, 119, 180), "clearance_mm": (31, 119, 180), "temperature": (227, 119, 194),
}
#: the per-blade block means, orange over the per-blade lines
BLADE_MEAN = (255, 127, 14)
#: the BladePassages columns drawn as point series
EVENT_VALUES = ("code_blade", "code_gap", "delta_code", "clearance_mm")


def probe_names(entities: set[str], sections: tuple) -> list[str]:
    """Probes of the rig, then any other ``/clearance/<p>/...`` seen."""
    names = [p.name for p in sections]
    for e in sorted(entities):
        parts = e.split("/")
        if len(parts) > 2 and parts[1] == "clearance" and parts[2] not in names:
            names.append(parts[2])
    return names


def probe_tab(p: str, entities: set[str], sections: tuple, known: list[str]) -> Tab | None:
    """The tab of probe ``p`` (the module docstring)."""
    c, t = f"/clearance/{p}", f"/truth/{p}"
    probe = [pr for pr in sections if pr.name == p]
    raw = [pr.topic for pr in probe]
    opr = [pr.opr_topic for pr in probe if pr.opr_topic]
    return tab(f"Clearance {p}", entities, [
        ("Raw code with detected blade and gap extremes",
         [*raw, f"{c}/baseline", f"{c}/threshold",
          (f"{c}/blade_extremes/code_blade", f"{c}/passages/code_blade"),
          (f"{c}/gap_extremes/code_gap", f"{c}/passages/code_gap")], "series"),
        ("ΔC (code)", [(f"{c}/delta_code/delta_code", f"{c}/passages/delta_code"), f"{c}/delta_code",
                       f"{c}/blade_mean/delta_code", f"{t}/passages/delta_code"], "series"),
        ("Clearance per blade (mm)", [f"{c}/clearance/**", f"{c}/blade_mean/clearance_mm",
                                      f"{t}/clearance/**"], "series"),
        ("Uncorrected clearance, before the neighbours' compensation (mm)",
         [f"{c}/uncorrected/clearance_mm", f"{t}/clearance/**"], "series"),
        ("Neighbour correction per blade and block: compensated − uncorrected (mm)",
         [f"{c}/correction/clearance_mm"], "series"),
        ("Neighbour response κ_k per block (code)", [f"{c}/response/delta_code"], "series"),
        ("Clearance map: blade × revolution (mm)", [f"{c}/clearance_map"], "tensor"),
        ("Truth clearance map (mm)", [f"{t}/clearance_map"], "tensor"),
        ("Sensor temperature a", [f"{c}/temperature", f"{t}/temperature"], "series"),
        ("Once-per-revolution (V)", opr, "series"),
    ], known)


def tabs(entities: set[str], sections: tuple, known: list[str]) -> list[Tab]:
    return [t for p in probe_names(entities, sections)
            if (t := probe_tab(p, entities, sections, known)) is not None]


DISPLAY = ChainDisplay(
    tabs=tabs, colours=COLOURS, group_colours={"blade_mean": BLADE_MEAN},
    label_prefixes=("/clearance/",), event_values=EVENT_VALUES,
    blades=BladeSplit(topic="passages", column="clearance_mm", lines="clearance", map="clearance_map",
                      counts=lambda sections: {p.name: p.blades for p in sections}))
