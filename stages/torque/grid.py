"""Index arithmetic of decimated outputs on the global sample grid, and the kernels' input dtype."""

import numpy as np


def grid_range(start: int, stop: int, period: int) -> tuple[int, int]:
    """Output indices (first, stop) of the input samples ``start..stop`` with ``index % period == 0``."""
    return -(-start // period), -(-stop // period)


def float_samples(x: np.ndarray) -> np.ndarray:
    """float32 or float64 samples as they are (the kernels widen each to float64), else float64."""
    return x if x.dtype in (np.float32, np.float64) else x.astype(np.float64)
