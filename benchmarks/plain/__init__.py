"""Plain numpy/scipy implementations of the chains' computations, for the benchmark table only.

Each ``REFERENCES[stage class name](stage, seen) -> (samples, seconds)`` does what the stage does
with the vectorised tools an engineer would reach for first (``scipy.signal`` filters, numpy
crossings and interpolation, ``scipy.ndimage`` moving filters, ``find_peaks``, batched least
squares). They are timed, not used: accuracy comes from the stages. Each works offline on the
whole input at once (``_joined``), so it is timed without the stage's chunking or its checks for
gaps in the input; ``tests/test_benchmarks_plain.py`` checks each computes what its stage does.
The stage parameters are read from a copy of the stage (set up outside the timed call).
"""

from __future__ import annotations

from . import clearance, stiffness, torque, tracker

REFERENCES = {"Separate": torque.separate, "PhaseDifference": torque.phase,
              "FrequencyTracker": tracker.tracker, "StiffnessTracker": stiffness.kalman,
              "TwistSmoother": stiffness.twist, "StiffnessTorque": stiffness.torque,
              "PassageDetector": clearance.detector,
              "BladeNumbering": clearance.numbering, "ClearanceEstimator": clearance.estimator,
              "NeighbourCompensation": clearance.compensation}
