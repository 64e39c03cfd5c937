"""numba's cache is keyed by the kernels' source, not by the checkout's path: a second clone of
the same code loads its kernels compiled instead of compiling them again."""

import os
import subprocess
import sys
from pathlib import Path

KERNEL = '''
from numba import njit

@njit(cache=True)
def twice(x):
    return 2.0 * x
'''
RUN = ("import sys, pipeline; sys.path.insert(0, sys.argv[1]); import kern; kern.twice(1.5); "
       "s = kern.twice.stats; print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))")
REPO = Path(__file__).resolve().parents[1]
LOCATOR = "pipeline._numba_locator.ContentCacheLocator"


def hits_misses(folder: Path, cache: Path) -> tuple[int, int]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", RUN, str(folder)], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return int(out[0]), int(out[1])


def test_a_second_checkout_of_the_same_kernel_is_warm(tmp_path):
    cache = tmp_path / "cache"
    for name in ("clone1", "clone2", "changed"):
        (tmp_path / name).mkdir()
    (tmp_path / "clone1" / "kern.py").write_text(KERNEL)
    (tmp_path / "clone2" / "kern.py").write_text(KERNEL)
    (tmp_path / "changed" / "kern.py").write_text(KERNEL.replace("2.0", "3.0"))
    assert hits_misses(tmp_path / "clone1", cache) == (0, 1)      # compiled and stored
    assert hits_misses(tmp_path / "clone2", cache) == (1, 0)      # another path, same code: loaded
    assert hits_misses(tmp_path / "changed", cache) == (0, 1)     # other code: compiled again


def test_a_changed_module_recompiles_the_kernels_that_use_it(tmp_path):
    """A kernel inlining a function of another module of the package is compiled again when that
    module changes (numba checks a cached kernel against its own module only)."""
    cache = tmp_path / "cache"
    for name, factor in (("a", "2.0"), ("b", "3.0")):
        pkg = tmp_path / name / "stages"
        pkg.mkdir(parents=True)
        (pkg / "__init__.py").write_text("")
        (pkg / "helper.py").write_text(
            f"from numba import njit\n\n@njit(cache=True)\ndef scale(x):\n    return {factor} * x\n")
        (pkg / "kern.py").write_text(
            "from numba import njit\nfrom stages.helper import scale\n\n"
            "@njit(cache=True)\ndef twice(x):\n    return scale(x)\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(NUMBA_CACHE_DIR=str(cache), NUMBA_CACHE_LOCATOR_CLASSES=LOCATOR)
    run = "from stages.kern import twice; print(twice(1.0))"
    out = [subprocess.run([sys.executable, "-c", run], capture_output=True, text=True, cwd=tmp_path,
                          env=dict(env, PYTHONPATH=f"{tmp_path / n}:{REPO}"))
           for n in ("a", "b")]
    assert [r.stdout.strip() for r in out] == ["2.0", "3.0"], [r.stderr[-500:] for r in out]
