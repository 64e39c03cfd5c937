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
