"""numba's cache keyed by what the code is, not where it is (``NUMBA_CACHE_LOCATOR_CLASSES``).

numba's own locator files each module's compiled kernels under a hash of the module's folder
path, so every clone or reinstall of the same version compiles everything again. This one files
them under a hash of the source instead (the module's and its package's): a second checkout of
the same code finds its kernels compiled. numba still checks each entry against the module's
content hash, and a changed module, or a changed helper of its package, gets a folder of its own.
"""

from __future__ import annotations

import hashlib
import os

from numba.core import config
from numba.core.caching import UserProvidedCacheLocator


class ContentCacheLocator(UserProvidedCacheLocator):
    """``UserProvidedCacheLocator`` with the cache folder named after the source's content: the
    module's and its package's other modules' (a kernel compiles in the ``@njit`` helpers it
    calls from them, and numba checks only the module's own source)."""

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        digest = hashlib.sha1()
        folder = os.path.dirname(os.path.abspath(py_file))
        for name in [os.path.basename(py_file)] + sorted(n for n in os.listdir(folder) if n.endswith(".py")):
            with open(os.path.join(folder, name), "rb") as f:
                digest.update(f.read())
        return f"{os.path.splitext(os.path.basename(py_file))[0]}_{digest.hexdigest()}"

    @classmethod
    def from_function(cls, py_func, py_file):
        if not config.CACHE_DIR:
            return None
        return super().from_function(py_func, py_file)
