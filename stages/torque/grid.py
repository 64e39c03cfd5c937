"""The global sample grid of the torque stages: output periods, the vibration decimation, the
output indices of a chunk, and the kernels' input dtype.

An output (or decimated) sample k stands at input index k·period; a chunk of input samples
``start..stop`` holds the outputs ``grid_range(start, stop, period)``, whatever the chunking.
"""

import numpy as np
from numba import njit

from pipeline.errors import UserError


@njit(cache=True, nogil=True)
def grid_range(start, stop, period):
    """Output indices (first, stop) of the input samples ``start..stop``: those with
    ``index % period == 0``, numbered ``index // period``. Callable from kernels and Python."""
    return -(-start // period), -(-stop // period)


def output_period(fs: float, out_rate_hz: float) -> int:
    """Input samples per output sample; the output rate must divide the input rate."""
    p = fs / out_rate_hz
    if not float(p).is_integer() or p < 1:
        raise UserError(f"torque output rate {out_rate_hz} Hz does not divide the sensor rate {fs} Hz "
                        "(set [torque] output_rate_hz)")
    return int(p)


def decimation(fs: float, target_hz: float, out_rate_hz: float) -> int:
    """The largest decimation of ``fs`` to at least ``target_hz`` that divides fs/out_rate.

    Then the vibration grid holds the output grid, so the trackers emit on the common grid.
    """
    period = output_period(fs, out_rate_hz)
    return max((d for d in range(1, period + 1) if period % d == 0 and fs / d >= target_hz), default=1)


def float_samples(x: np.ndarray) -> np.ndarray:
    """float32 or float64 samples as they are (the kernels widen each to float64), else float64."""
    return x if x.dtype in (np.float32, np.float64) else x.astype(np.float64)
