"""``exp`` and ``cos`` over arrays for the simulators, the same bits on every CPU.

numpy's float64 ufuncs take the CPU's SIMD paths (AVX-512 SVML where the CPU has it), whose last
bit differs from the C library's: a recording simulated on one host would not be the shipped file
byte for byte on another. These are the C library's functions, one element at a time (numba
lowers ``math.exp`` to libm's ``exp``), as in the simulators' other kernels.
"""

from __future__ import annotations

import math

from .. import _numba_cache  # noqa: F401  (before numba)
from numba import vectorize


@vectorize(["float64(float64)"], cache=True)
def exp(x):
    return math.exp(x)


@vectorize(["float64(float64)"], cache=True)
def cos(x):
    return math.cos(x)
