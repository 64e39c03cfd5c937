"""Bits of the ``flags`` column of the clearance chain's events (blade extremes, ΔC, passages):
the ``flags`` field (8) of ``BladePassages``, in the results file too. 0: the passage's values are
trustworthy.

A clearance is finite whenever a value can be formed (a fit that failed leaves the raw sample
extreme, flagged); it is NaN only where none can: no calibration (NO_CALIBRATION), Δq outside it
(OUT_OF_RANGE), or neither gap code (NO_GAP_BEFORE and NO_GAP_AFTER).
"""

BLADE_FIT = 1          # blade extremum: the parabola failed, the raw sample extreme is used
GAP_FIT = 2            # a gap extremum: the parabola failed, the raw sample extreme is used
NO_GAP_BEFORE = 4      # no gap code before the blade (start, or after a gap in the input)
NO_GAP_AFTER = 8       # no gap code after the blade (a gap in the input followed)
UNNUMBERED = 16        # blade number unknown (no once-per-revolution pulse yet, or no blade period)
OUT_OF_RANGE = 32      # Δq outside the calibration curves: clearance NaN
NO_CALIBRATION = 64    # the rig has no calibration table: clearance NaN
UNTRUSTED = 128        # untrusted (NaN) samples in a fit's window were left out of it
NOT_COMPENSATED = 256  # the neighbours' influence is not compensated (no response in the rig, or
                       # the passage is unnumbered): the uncorrected reading
NEIGHBOUR_FILLED = 512  # a blade of this revolution was not seen: its last reading stood in

NO_GAP = NO_GAP_BEFORE | NO_GAP_AFTER  # both set: no Δq, clearance NaN

#: every bit with the reason it gives (docs and diagnostics)
REASONS = {BLADE_FIT: "blade fit failed", GAP_FIT: "gap fit failed", NO_GAP_BEFORE: "no gap before",
           NO_GAP_AFTER: "no gap after", UNNUMBERED: "unnumbered", OUT_OF_RANGE: "outside the calibration",
           NO_CALIBRATION: "no calibration", UNTRUSTED: "untrusted samples left out of a fit",
           NOT_COMPENSATED: "neighbours not compensated", NEIGHBOUR_FILLED: "a neighbour not seen"}
