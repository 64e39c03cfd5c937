"""The torque chain over held-out realisation families (issue 14), scored against the truth.

A family (recordings/scenarios/torque_family_{emf,phase,low}.toml) draws one bench per seed
within DESIGN.md's magnitudes: the vibration as an additive EMF besides the carriers' phase
(emf), in the carriers' phase and amplitude only (phase), and a low, lightly damped mode like
bench B (low). A noise-driven line's error in one run is itself random, so the limits are on
medians over 40 realisations of each, on seeds used nowhere while tuning (5000-5039, 5100-5139,
5200-5239; recordings/scenarios/README.md).

The limits were fixed from the tuning seeds' medians (3000-3059, 3100-3159, 3200-3259;
``python -m benchmarks.torque_families``) and committed before these seeds were first run: each
at most 1.5 times the tuning median and never looser than issue 14's target, except where the
tuning set shows the target beyond reach, said beside the limit. A lean near zero is noise, so
its limit is the target alone.
"""

import numpy as np
import pytest

from benchmarks.torque_families import COLUMNS, FAMILIES, SEEDS, family_rows

TARGETS = dict(frequency=0.006, lean=0.002, stiffness=0.012, torque=0.012, twist=0.0005,
               valid=0.98, acquisition=0.02, ratio=0.7)
#: per family, the limits (fractions) and the tuning medians they came from
LIMITS = {
    "emf": dict(frequency=0.00315, stiffness=0.0063, torque=0.0063, twist=0.0005,  # tuning 0.210, 0.420, 0.422, 0.046 %
                acquisition=0.0099, ratio=0.7),                                    # 0.663 %, 0.61
    "phase": dict(frequency=0.0038, stiffness=0.0076, torque=0.0078, twist=0.0005,  # 0.254, 0.508, 0.517, 0.048 %
                  acquisition=0.0142, ratio=0.7),                                   # 0.948 %, 0.57
    # the twist's target is beyond this family's per-tooth noise: the Wiener filter given the
    # true spectra reads 0.052 % (docs/torque.md); and the causal reading here is good enough
    # that the smoothed one (0.300 %) is 0.72 of it
    "low": dict(frequency=0.0045, stiffness=0.009, torque=0.009, twist=0.00065,    # 0.300, 0.602, 0.605, 0.058 %
                acquisition=0.0129, ratio=0.8),                                    # 0.86 %, 0.72
}


@pytest.fixture(scope="module", params=FAMILIES)
def family(request):
    name = request.param
    rows = family_rows(name, SEEDS[name][1])
    col = {c: rows[:, k] for k, c in enumerate(COLUMNS)}
    return name, col


def median_error(x):
    """The median over realisations, one that never read counting as failing."""
    return float(np.median(np.nan_to_num(x, nan=np.inf)))


def test_limits_are_within_the_targets():
    for name, lim in LIMITS.items():
        for k, v in lim.items():
            assert v <= TARGETS[k] or (name, k) in {("low", "twist"), ("low", "ratio")}, (name, k)


def test_frequency_stiffness_torque_and_twist(family):
    name, col = family
    for k in ("frequency", "stiffness", "torque", "twist"):
        assert median_error(col[k]) < LIMITS[name][k], (name, k, median_error(col[k]))


def test_no_lean(family):
    name, col = family
    assert abs(np.nanmedian(col["lean"])) < TARGETS["lean"], (name, np.nanmedian(col["lean"]))


def test_valid_after_half_a_second(family):
    name, col = family
    assert np.median(col["valid"]) >= TARGETS["valid"], name


def test_found_from_ten_percent_off_by_0_3_s(family):
    """The causal reading (what --follow shows) at 0.3 s, from a ±10 % start."""
    name, col = family
    assert median_error(col["f_at_0.3s"]) < LIMITS[name]["acquisition"], (name, median_error(col["f_at_0.3s"]))


def test_smoothed_reading_beats_the_causal_one(family):
    name, col = family
    ratio = median_error(col["frequency"]) / median_error(col["frequency_causal"])
    assert ratio <= LIMITS[name]["ratio"], (name, ratio)
