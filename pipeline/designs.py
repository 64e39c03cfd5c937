"""Filter designs and other pure scipy results kept on disk, so that a replay need not import scipy.

``scipy.signal`` takes 0.4–0.7 s to import on this machine (its package imports every one of its
submodules), half of a short replay's start-up, for a few filter designs (Butterworth sections, FIR taps). A design is a pure
function of its arguments and of scipy's version: :func:`design` computes each one once with
scipy and keeps it, as its exact array, beside numba's compiled kernels; a later replay
reads the same bits back, and imports ``scipy.signal`` only for a design not seen before.
:func:`kept` does the same for any array scipy makes (the clearance chain's PCHIP).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
from pathlib import Path

import numpy as np

#: the folder, inside numba's cache folder, that holds the designs
FOLDER = "rotorscope-designs"


@functools.cache
def _scipy_version() -> str:
    """scipy's ``version.py`` (found without importing scipy): a new scipy designs anew."""
    spec = importlib.util.find_spec("scipy")
    if spec is None or spec.origin is None:
        return ""
    try:
        return hashlib.sha1((Path(spec.origin).parent / "version.py").read_bytes()).hexdigest()
    except OSError:
        return spec.origin


def design(name: str, *args, **kwargs) -> np.ndarray:
    """``scipy.signal.<name>(*args, **kwargs)`` (``butter``, ``firwin``: a design of numbers), read
    from the disk when it was designed before: bit for bit the same array."""
    def make():
        from scipy import signal
        return getattr(signal, name)(*args, **kwargs)
    return kept(repr((name, args, sorted(kwargs.items()))), make)


def kept(key: str, make) -> np.ndarray:
    """``make()`` (an array that is a pure function of ``key`` and of scipy's version), read from
    the disk when it was made before: bit for bit the same array."""
    digest = hashlib.sha1(repr((key, _scipy_version())).encode()).hexdigest()
    path = Path(os.environ["NUMBA_CACHE_DIR"]) / FOLDER / f"{digest}.npy"
    try:
        return np.load(path)
    except (OSError, ValueError):   # not made yet, or a damaged file: make it again
        pass
    result = np.asarray(make())
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_name(f"{path.stem}.{os.getpid()}.part")
        with open(part, "wb") as out:
            np.save(out, result)
        os.replace(part, path)   # whole or not at all, even with replays running side by side
    except OSError:   # a read-only cache: made again next time
        pass
    return result


__all__ = ["FOLDER", "design", "kept"]
