"""Families of torque benches: one scenario per seed, its values drawn within given ranges.

A family is a scenario TOML (``recordings/scenarios/torque_family_*.toml``) whose fixed keys are
:class:`~pipeline.sim.torque.TorqueScenario` fields and whose ``[draw]`` table gives ranges:
``key = [lo, hi]`` (uniform; integers if both ends are integers, both included) or
``key = {choice = [...]}``, or a list of those (one draw per item). Besides scenario fields, ``[draw]`` (or the fixed keys) may hold the
derived keys of :data:`DERIVED`, which set several fields at once. ``realise(family, seed)``
gives the scenario of one realisation: the same family and seed, the same scenario, whose
simulation noise also comes from ``seed`` (through an independent generator).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from pipeline.errors import UserError
from stages.torque.model import inertia_factor, stiffness  # the forward form (eq. 22)

#: the derived keys and what they set
DERIVED = {
    "twist_deg": "mean twist at the design torque, degrees: sets design_torque_nm and torque_nm",
    "torque_step": "relative change of the turbine torque, ramped over torque_step_s",
    "torque_step_s": "[start, end] of that ramp, s",
    "stiffness_drift": "relative change of the stiffness, linear over the whole run (the shaft warming)",
    "start_offset": "|f_init_hz / natural_frequency_hz − 1|; its sign is drawn",
    "search_low": "f_min_hz / natural_frequency_hz",
    "search_high": "f_max_hz / natural_frequency_hz",
}
DRAW_STREAM = 14          # the draws' generator is (seed, 14): independent of the simulation's
TOOTH_HZ = (3000.0, 15000.0)   # carrier range of DESIGN.md; also at most TOOTH_PER_FS of the rate
TOOTH_PER_FS = 0.2             # at least five samples per tooth period
MAX_REDRAWS = 1000


def is_family(raw: dict) -> bool:
    """Whether a scenario TOML describes a family (it has a ``[draw]`` table)."""
    return isinstance(raw.get("draw"), dict)


def _draw(rng: np.random.Generator, key: str, spec):
    if isinstance(spec, dict) and set(spec) == {"choice"} and spec["choice"]:
        return spec["choice"][int(rng.integers(len(spec["choice"])))]
    if isinstance(spec, list) and spec and all(isinstance(x, (list, dict)) for x in spec):
        return [_draw(rng, f"{key}[{k}]", x) for k, x in enumerate(spec)]  # one draw per item
    if isinstance(spec, list) and len(spec) == 2:
        lo, hi = spec
        if isinstance(lo, int) and isinstance(hi, int):
            return int(rng.integers(lo, hi + 1))
        return float(rng.uniform(lo, hi))
    raise UserError(f"draw.{key}: expected [lo, hi] or {{choice = [...]}}, got {spec!r}")


def realise(family: dict, seed: int, feasible: Callable[[dict], bool] = lambda s: True) -> dict:
    """The scenario dict of realisation ``seed`` of ``family`` (a parsed family TOML): the first
    draw that is ``feasible`` (the simulator rejects, e.g., a damping below the loads' own)."""
    rng = np.random.default_rng([seed, DRAW_STREAM])
    for _ in range(MAX_REDRAWS):
        s = _realisation(family, seed, rng)
        if feasible(s):
            return s
    raise UserError(f"no feasible realisation of the family for seed {seed}")


def _realisation(family: dict, seed: int, rng: np.random.Generator) -> dict:
    s = {k: v for k, v in family.items() if k != "draw"}
    draws = family["draw"]
    for key in sorted(draws):  # a fixed order: the same draws whatever the file's order
        s[key] = _draw(rng, key, draws[key])
    fs = s.get("sample_rate_hz", 100_000.0)
    if "speed_rpm" in draws:  # redraw until the tooth frequency is a carrier of DESIGN.md
        hi = min(TOOTH_HZ[1], TOOTH_PER_FS * fs)
        for _ in range(MAX_REDRAWS):
            if TOOTH_HZ[0] <= s["teeth"] * s["speed_rpm"] / 60 <= hi:
                break
            s["speed_rpm"] = _draw(rng, "speed_rpm", draws["speed_rpm"])
        else:
            raise UserError("draw.speed_rpm: no speed within the carrier range for these teeth")
    f = s["natural_frequency_hz"]
    duration = s.get("duration_s", 3.0)
    if "twist_deg" in s:
        k_j = inertia_factor(s["inertia_turbine"], s["inertia_propellers"], s["gear_ratios"])
        m = stiffness(f, k_j) * math.radians(s.pop("twist_deg"))
        step, (t0, t1) = s.pop("torque_step", 0.0), s.pop("torque_step_s", (0.0, 0.0))
        s["design_torque_nm"] = m
        s["torque_nm"] = [[0.0, m], [t0, m], [t1, m * (1.0 + step)]] if step else [[0.0, m]]
    if "stiffness_drift" in s:
        s["stiffness_factor"] = [[0.0, 1.0], [duration, 1.0 + s.pop("stiffness_drift")]]
    if "start_offset" in s:
        sign = 1.0 if rng.integers(2) else -1.0
        s["f_init_hz"] = f * (1.0 + sign * s.pop("start_offset"))
    for key, name in (("search_low", "f_min_hz"), ("search_high", "f_max_hz")):
        if key in s:
            s[name] = f * s.pop(key)
    s["seed"] = seed
    return s
