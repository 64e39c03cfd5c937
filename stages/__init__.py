"""rotorscope's signal-processing stages: thin classes over pure numba kernels."""

import pipeline._numba_cache  # noqa: F401  (numba's cache dir, before numba is imported)
