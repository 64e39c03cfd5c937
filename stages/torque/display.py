"""What the torque chain shows in the rerun viewer (the protocol: :mod:`pipeline.display`).

Three tabs. **Torque**: speed; twist; torque with its validity and the lock; the line frequency
and stiffness, the contract's (smoothed) reading beside the causal one — each beside the
simulator's truth when the recording holds one. **Torque trackers**: per route (the gearbox and
turbine sensors' vibration components and the carriers' phase) the three envelopes, ν and the
line frequency against the search range, the line-to-background ratio and the reading's spread,
and the locks. **Torque signals**: each sensor's raw signal (the rig's channels), carrier and
vibration; the phase difference ψ, the per-tooth twist and its vibration band (the phase route's
input), and the phase stage's flags. The search range ``[f_min_hz, f_max_hz]`` of ``[torque.tracker]`` is drawn as two
flat lines over the time the chain's series span.
"""

from __future__ import annotations

from pipeline.display import ChainDisplay, Guide, Tab, tab

from .settings import TrackerSettings

SENSORS = ("gearbox", "turbine")
ROUTES = (*SENSORS, "phase")   # the trackers: each sensor's vibration component, the carriers' phase
ENVELOPES = ("env_low", "env_mid", "env_high")
TRACKER = "/torque/tracker"
SEARCH_RANGE = f"{TRACKER}/search_range"
#: the search limits' colour: a quiet grey, under the estimates
GUIDE_GREY = (90, 90, 90)

COLOURS = {
    "speed": (31, 119, 180), "twist": (255, 127, 14), "torque": (214, 39, 40),
    "stiffness": (148, 103, 189), "frequency": (44, 160, 44), "nu": (255, 127, 14),
    "valid": (127, 127, 127), "lock": (23, 190, 207), "env_low": (31, 119, 180),
    "env_mid": (44, 160, 44), "env_high": (214, 39, 40), "carrier": (31, 119, 180),
    "vibration": (214, 39, 40), "phase": (140, 86, 75), "raw": (170, 170, 170),
    "f_min": GUIDE_GREY, "f_max": GUIDE_GREY, "lbr": (188, 189, 34), "spread": (227, 119, 194),
    "teeth": (255, 127, 14),
}


def tabs(entities: set[str], sections: tuple, known: list[str]) -> list[Tab]:
    """The Torque and Torque signals tabs (the module docstring)."""
    dash = tab("Torque", entities, [
        ("Speed (rad/s)", ["/torque/speed", "/truth/speed"], "series"),
        ("Twist (rad)", ["/torque/twist", "/torque/causal/twist", "/truth/twist"], "series"),
        ("Torque (N·m)", ["/torque/torque", "/torque/causal/torque", "/truth/torque"], "series"),
        ("Validity (bitmask) and tracker lock", ["/torque/valid", "/torque/lock", "/torque/causal/valid"],
         "series"),
        ("Line frequency: smoothed, causal (Hz)",
         ["/torque/frequency", "/torque/causal/frequency", "/truth/frequency"], "series"),
        ("Stiffness: smoothed, causal (N·m/rad)",
         ["/torque/stiffness", "/torque/causal/stiffness", "/truth/stiffness"], "series"),
    ], known)
    trackers = tab("Torque trackers", entities, [
        ("Tracker ν, line frequency vs search range (Hz)",
         [*(f"{TRACKER}/{r}/{k}" for r in ROUTES for k in ("nu", "frequency")), "/truth/frequency",
          f"{SEARCH_RANGE}/**"], "series"),
        ("Line-to-background ratio per route", [f"{TRACKER}/{r}/lbr" for r in ROUTES], "series"),
        ("Reading spread per route (Hz)", [f"{TRACKER}/{r}/spread" for r in ROUTES], "series"),
        ("Tracker envelopes", [f"{TRACKER}/{r}/{e}" for r in ROUTES for e in ENVELOPES], "series"),
        ("Tracker lock", [f"{TRACKER}/{r}/lock" for r in ROUTES], "series"),
    ], known)
    raw = {}
    if sections:
        raw = {"gearbox": sections[0].tach_gearbox, "turbine": sections[0].tach_turbine}
    signals = tab("Torque signals", entities, [
        *((f"{s.capitalize()} sensor: raw, carrier, vibration",
           [*([raw[s]] if s in raw else []), f"/torque/{s}/carrier", f"/torque/{s}/vibration"],
           "series") for s in SENSORS),
        ("Phase difference ψ (rad)", ["/torque/phase"], "series"),
        ("Per-tooth twist and its vibration band (the phase route)",
         ["/torque/phase/teeth", "/torque/phase/vibration"], "series"),
        ("Phase stage flags", ["/torque/phase/flags"], "series"),
    ], known)
    return [t for t in (dash, trackers, signals) if t is not None]


def search_range(sections: tuple) -> list[Guide]:
    """The tracker's search limits, from the rig's ``[torque.tracker]``."""
    if not sections:
        return []
    tr = sections[0].setting(TrackerSettings)
    return [Guide(f"{SEARCH_RANGE}/{name}", f"search {name[2:]}", COLOURS[name], value)
            for name, value in (("f_min", tr.f_min_hz), ("f_max", tr.f_max_hz))]


DISPLAY = ChainDisplay(
    tabs=tabs, colours=COLOURS, steps=frozenset({"valid", "lock"}),
    label_prefixes=(f"{TRACKER}/", "/torque/"), scope="/torque/", guides=search_range)
