"""numba's cache keyed by what the code is, not where it is (``NUMBA_CACHE_LOCATOR_CLASSES``).

numba's own locator files each module's compiled kernels under a hash of the module's folder
path, so every clone or reinstall of the same version compiles everything again. This one files
them under a hash of the module's source instead: a second checkout of the same code finds its
kernels compiled. numba still checks each entry against the source's content hash, and a changed
module gets a folder of its own.
"""

from __future__ import annotations

import hashlib
import os

from numba.core import config
from numba.core.caching import UserProvidedCacheLocator


class ContentCacheLocator(UserProvidedCacheLocator):
    """``UserProvidedCacheLocator`` with the cache folder named after the source's content."""

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        with open(py_file, "rb") as f:
            digest = hashlib.sha1(f.read()).hexdigest()
        return f"{os.path.splitext(os.path.basename(py_file))[0]}_{digest}"

    @classmethod
    def from_function(cls, py_func, py_file):
        if not config.CACHE_DIR:
            return None
        return super().from_function(py_func, py_file)
