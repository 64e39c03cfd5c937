"""Point numba's on-disk cache at a writable folder before numba is imported.

``NUMBA_CACHE_DIR`` set by the user wins; otherwise the cache goes to
``$XDG_CACHE_HOME/rotorscope/numba`` (``~/.cache/rotorscope/numba``), so an installed package
in a read-only site-packages still caches its compiled kernels. Kernels are filed by the content
of their module (:mod:`pipeline._numba_locator`), so a second clone of the same code starts warm;
a user's own ``NUMBA_CACHE_LOCATOR_CLASSES`` wins.

numba's first compile or cache load imports ``numba.np.arraymath``, which imports
``scipy.linalg`` (0.15 s, a sixth of a short replay's start-up) only to learn whether a BLAS
exists for ``np.dot``; no kernel here uses one. When numba imports that module, the question is
answered yes without the import (scipy is a dependency); numba's later checks, where a kernel
does use BLAS, are its own. Nothing of numba is imported here.
"""

import importlib.util
import os
import sys
from pathlib import Path

if "NUMBA_CACHE_DIR" not in os.environ:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(base / "rotorscope" / "numba")
os.environ.setdefault("NUMBA_CACHE_LOCATOR_CLASSES",
                      "pipeline._numba_locator.ContentCacheLocator,UserProvidedCacheLocator,"
                      "InTreeCacheLocator,UserWideCacheLocator")


class _ArraymathWithoutLinalg:
    """A meta-path finder for ``numba.np.arraymath`` alone: its module runs with
    ``numba.np.linalg.ensure_blas`` answering without importing scipy.linalg."""

    NAME = "numba.np.arraymath"

    def find_spec(self, name, path=None, target=None):
        if name != self.NAME:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None and hasattr(spec.loader, "exec_module"):
            spec.loader = _NoBlasImport(spec.loader)
        return spec


class _NoBlasImport:
    def __init__(self, loader):
        self.loader = loader

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        import numba.np.linalg as linalg
        ensure_blas = getattr(linalg, "ensure_blas", None)
        linalg.ensure_blas = lambda: None
        try:
            self.loader.exec_module(module)
        finally:
            if ensure_blas is not None:
                linalg.ensure_blas = ensure_blas


if "numba.np.arraymath" not in sys.modules and not any(
        isinstance(f, _ArraymathWithoutLinalg) for f in sys.meta_path):
    sys.meta_path.insert(0, _ArraymathWithoutLinalg())
