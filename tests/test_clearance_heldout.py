"""Issue 15's held-out rotors, as a user meets them: a calibration run over a fragment of the
rotor, ``calibrate clearance``, then the chain over the bench recording with that rig, scored
against the simulator's truth (``benchmarks.clearance_rotors.workflow``).

The 24 rotors (``recordings/scenarios/clearance_heldout_rotors.toml``, seeds 6024-6047) include
everything of the issue: the pulse at a random phase or no pulse, blades spread uniformly ±0.2 mm
and off their nominal positions (stagger σ 0.02-0.2 mm), pitches 16-30 mm, sensor fields of three
shapes up to three times the default's width, a rising sensor temperature. The thresholds were
fixed, and committed, before these rotors were first run: the issue's targets, and for the
medians over the rotors about 1.5 times what the chain reached on the 44 tuning rotors 460-479
and 6000-6023 of the same draw (6000-6023 were the first held-out set: a median missed by a hair
after a later change pointed to a fault at the start of a recording, which was found and fixed on
tuning rotor 473, so that set moved to tuning and this one was drawn). Where a rotor's signal cannot give 6 µm per passage (small dips at large
clearance, few samples a dip, noise), the limit is the chain's reading of the same rotor with
equal blades at their nominal positions (its noise floor), with a margin.
"""

import numpy as np
import pytest

from benchmarks.clearance_rotors import heldout, workflow

ROTORS = heldout()
TARGET_RMS_UM = 6.0      # per-passage RMS, the issue's target ...
FLOOR_MARGIN = 1.25      # ... or this times the rotor's noise floor where that is above it
TARGET_MEAN_UM = 2.0     # |mean| per rotor, the issue's target
TARGET_BLADE_UM = 2.0    # std over blades of the per-blade mean error, the issue's target
MEDIAN_RMS_UM = 3.0      # medians over the rotors: 1.5 × the tuning rotors' (RMS 1.9 µm) ...
MEDIAN_MEAN_UM = 0.3     # ... (|mean| 0.2 µm) ...
MEDIAN_BLADE_UM = 0.55   # ... (per-blade 0.35 µm)
MIN_GAIN = 12.0          # median per-blade error uncorrected over compensated (tuning: 18)
PLAIN_FACTOR = 12.0      # the plain method's median RMS at least this many times the chain's (tuning: 18)


@pytest.fixture(scope="module")
def results():
    return {seed: workflow(bench, floor=True) for seed, bench in ROTORS.items()}


def test_the_held_out_set_covers_the_issue():
    s = list(ROTORS.values())
    assert len(s) >= 20
    assert min(r.pitch_mm for r in s) < 17.0 and max(r.pitch_mm for r in s) > 28.0
    assert {r.sensor["field"] for r in s} == {"lorentz", "gauss_lorentz", "sech"}
    assert any(r.opr for r in s) and not all(r.opr for r in s)
    assert all(r.blade_offset_mm == 0.2 and r.offset_distribution == "uniform" and r.a_end > r.a_start for r in s)
    assert max(r.sensor["width_mm"] for r in s) > 2.5   # the default: 0.88 mm


@pytest.mark.parametrize("seed", sorted(ROTORS))
def test_every_passage_after_the_first_revolution_is_matched_numbered_and_valued(results, seed):
    r = results[seed]
    assert (r.matched, r.numbered, r.valued) == (r.after, r.after, r.after), r.calibration
    assert r.corrected.slips == 0 and r.corrected.extra == 0
    assert not [d for d in r.diagnostics if d.kind == "dropped"]


@pytest.mark.parametrize("seed", sorted(ROTORS))
def test_clearance_per_passage_and_per_blade(results, seed):
    r = results[seed]
    c = r.corrected
    limit = max(TARGET_RMS_UM, FLOOR_MARGIN * r.floor.rms_um)
    assert c.rms_um <= limit, (c.rms_um, r.floor.rms_um)
    assert abs(c.mean_um) <= TARGET_MEAN_UM, c.mean_um
    assert c.blade_std_um <= TARGET_BLADE_UM, (c.blade_std_um, r.uncorrected.blade_std_um)


def test_medians_over_the_rotors(results):
    r = list(results.values())
    assert np.median([x.corrected.rms_um for x in r]) <= MEDIAN_RMS_UM
    assert np.median([abs(x.corrected.mean_um) for x in r]) <= MEDIAN_MEAN_UM
    assert np.median([x.corrected.blade_std_um for x in r]) <= MEDIAN_BLADE_UM
    assert np.median([x.uncorrected.blade_std_um / x.corrected.blade_std_um for x in r]) >= MIN_GAIN
    assert np.median([x.plain.rms_um for x in r]) >= PLAIN_FACTOR * np.median([x.corrected.rms_um for x in r])
