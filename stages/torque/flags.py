"""Bits of ``/torque/valid`` (int32 at the output rate); 0 means every output is trustworthy.

A quantity is NaN whenever a bit it depends on is set: speed on NO_CARRIER, BAD_SAMPLES and
ACQUIRING; twist (and the per-tooth twist, which is also NaN until its tables are aligned)
additionally on SPEED_LOW and TWIST_RANGE; frequency and stiffness on NOT_LOCKED; torque on all
of them.
"""

import numpy as np

NO_CARRIER = 1     # a carrier amplitude below the minimum, or no tooth for too long
SPEED_LOW = 2      # shaft speed below [torque] speed_min_rpm
NOT_LOCKED = 4     # no route's tracker (eq. 18-20) has read the line within hold_s
BAD_SAMPLES = 8    # NaN/Inf in an input since the last acquisition (filters settling)
TWIST_RANGE = 16   # |ψ − ψ0| > π: the twist left the unambiguous range of one tooth pitch
ACQUIRING = 32     # start-up or re-acquisition (after a gap or a lost tooth): < one revolution,
                   # or the smoothed twist's window reaching past one

PHASE_BITS_FOR_SPEED = NO_CARRIER | BAD_SAMPLES | ACQUIRING
PHASE_BITS_FOR_TWIST = PHASE_BITS_FOR_SPEED | SPEED_LOW | TWIST_RANGE


def valid_share(valid) -> float:
    """The share of torque outputs that are valid (``/torque/valid`` == 0), NaN for none: the
    replay summary's line."""
    v = np.asarray(valid)
    return float(np.mean(v == 0)) if len(v) else float("nan")
