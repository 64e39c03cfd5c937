"""numba's cache keyed by what the code is, not where it is (``NUMBA_CACHE_LOCATOR_CLASSES``).

numba's own locator files each module's compiled kernels under a hash of the module's folder
path, so every clone or reinstall of the same version compiles everything again. This one files
them under a hash of the sources instead: a second checkout of the same code finds its kernels
compiled. The hash covers every module of rotorscope's packages (``pipeline``, ``stages``), not
only the kernel's own: numba checks a cached kernel only against its own module, so a kernel that
inlines another module's function would otherwise run stale code after that module changed.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from numba.core import config
from numba.core.caching import UserProvidedCacheLocator

#: the packages whose modules' kernels call one another (hashed together)
PROJECT_PACKAGES = ("pipeline", "stages")


@functools.lru_cache(maxsize=None)
def _tree_digest(root: Path) -> str:
    h = hashlib.sha1()
    for pkg in PROJECT_PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def source_digest(py_file: str) -> str:
    """A hash of ``py_file`` and, for a module of rotorscope's packages, of all their modules."""
    p = Path(py_file).resolve()
    root = p.parent
    while (root / "__init__.py").exists():
        root = root.parent
    if any((root / pkg / "__init__.py").exists() and p.is_relative_to(root / pkg)
           for pkg in PROJECT_PACKAGES):
        return hashlib.sha1(f"{p.relative_to(root)}:{_tree_digest(root)}".encode()).hexdigest()
    return hashlib.sha1(p.read_bytes()).hexdigest()


class ContentCacheLocator(UserProvidedCacheLocator):
    """``UserProvidedCacheLocator`` with the cache folder named after the sources' content."""

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        return f"{os.path.splitext(os.path.basename(py_file))[0]}_{source_digest(py_file)}"

    @classmethod
    def from_function(cls, py_func, py_file):
        if not config.CACHE_DIR:
            return None
        return super().from_function(py_func, py_file)
