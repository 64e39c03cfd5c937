"""Bits of the ``flags`` column of the clearance chain's events (blade extremes, ΔC, passages);
0 means the passage's values are trustworthy.

The event chunks carry them in memory (the results file's ``BladePassages`` has no field for
them). The clearance of a passage is NaN whenever BLADE_FIT, GAP_FIT, OUT_OF_RANGE or
NO_CALIBRATION is set, and when it has neither gap code (NO_GAP_BEFORE and NO_GAP_AFTER).
"""

BLADE_FIT = 1        # blade extremum: the parabola failed, the raw sample extreme is used
GAP_FIT = 2          # a gap extremum: the parabola failed, the raw sample extreme is used
NO_GAP_BEFORE = 4    # no gap code before the blade (start, or after a gap in the input)
NO_GAP_AFTER = 8     # no gap code after the blade (a gap in the input followed)
UNNUMBERED = 16      # blade number unknown (before the first once-per-revolution pulse)
OUT_OF_RANGE = 32    # Δq outside the calibration curves: clearance NaN
NO_CALIBRATION = 64  # the rig has no calibration table: clearance NaN

NOT_FITTED = BLADE_FIT | GAP_FIT  # an extreme not fitted: its clearance is NaN
