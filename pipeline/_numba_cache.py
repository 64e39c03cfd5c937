"""Point numba's on-disk cache at a writable folder before numba is imported.

``NUMBA_CACHE_DIR`` set by the user wins; otherwise the cache goes to
``$XDG_CACHE_HOME/rotorscope/numba`` (``~/.cache/rotorscope/numba``), so an installed package
in a read-only site-packages still caches its compiled kernels. Kernels are filed by the content
of their module (:mod:`pipeline._numba_locator`), so a second clone of the same code starts warm;
a user's own ``NUMBA_CACHE_LOCATOR_CLASSES`` wins.
"""

import os
from pathlib import Path

if "NUMBA_CACHE_DIR" not in os.environ:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(base / "rotorscope" / "numba")
os.environ.setdefault("NUMBA_CACHE_LOCATOR_CLASSES",
                      "pipeline._numba_locator.ContentCacheLocator,UserProvidedCacheLocator,"
                      "InTreeCacheLocator,UserWideCacheLocator")
