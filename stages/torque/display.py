"""What the torque chain shows in the rerun viewer (the protocol: :mod:`pipeline.display`).

Two tabs. **Torque**: speed; twist; torque with its validity and the trackers' lock; the
tracker's three envelopes; ν and the line frequency against the search range; stiffness — each
beside the simulator's truth when the recording holds one. **Torque signals**: each sensor's raw
signal (the rig's channels), carrier and vibration; the phase difference ψ and the phase
stage's flags. The search range ``[f_min_hz, f_max_hz]`` of ``[torque.tracker]`` is drawn as two
flat lines over the time the chain's series span.
"""

from __future__ import annotations

from pipeline.display import ChainDisplay, Guide, Tab, tab

from .settings import TrackerSettings

SENSORS = ("gearbox", "turbine")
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
    "f_min": GUIDE_GREY, "f_max": GUIDE_GREY,
}


def tabs(entities: set[str], sections: tuple, known: list[str]) -> list[Tab]:
    """The Torque and Torque signals tabs (the module docstring)."""
    dash = tab("Torque", entities, [
        ("Speed (rad/s)", ["/torque/speed", "/truth/speed"], "series"),
        ("Twist (rad)", ["/torque/twist", "/truth/twist"], "series"),
        ("Torque (N·m)", ["/torque/torque", "/truth/torque"], "series"),
        ("Validity (bitmask) and tracker lock",
         ["/torque/valid", *(f"{TRACKER}/{s}/lock" for s in SENSORS)], "series"),
        ("Tracker envelopes", [f"{TRACKER}/{s}/{e}" for s in SENSORS for e in ENVELOPES], "series"),
        ("Tracker ν, line frequency vs search range (Hz)",
         [*(f"{TRACKER}/{s}/{k}" for s in SENSORS for k in ("nu", "frequency")), "/torque/frequency",
          "/truth/frequency",
          f"{SEARCH_RANGE}/**"], "series"),
        ("Stiffness (N·m/rad)", ["/torque/stiffness", "/truth/stiffness"], "series"),
    ], known)
    raw = {}
    if sections:
        raw = {"gearbox": sections[0].tach_gearbox, "turbine": sections[0].tach_turbine}
    signals = tab("Torque signals", entities, [
        *((f"{s.capitalize()} sensor: raw, carrier, vibration",
           [*([raw[s]] if s in raw else []), f"/torque/{s}/carrier", f"/torque/{s}/vibration"],
           "series") for s in SENSORS),
        ("Phase difference ψ (rad)", ["/torque/phase"], "series"),
        ("Phase stage flags", ["/torque/phase/flags"], "series"),
    ], known)
    return [t for t in (dash, signals) if t is not None]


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
