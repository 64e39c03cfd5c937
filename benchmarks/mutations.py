"""Mutation testing of the chains: plant small bugs, see which the truth-based tests catch.

``python -m benchmarks.mutations [--only NAME ...] [--list] [--markdown FILE] [--keep]``

Each mutation of ``benchmarks/mutation_list.py`` replaces one exact snippet of one source file (the snippet must
occur once, so a refactor that moves it makes the mutation fail loudly instead of testing
nothing). For each, the repository is copied to a scratch folder, the bug planted, and the
truth-based tests (:data:`TRUTH_TESTS`: the chains scored against the simulators' truth, and the
simulators checked against the seeds and their own dynamics; not the golden regress files, nor
the plain references that copy the chains' arithmetic) run with ``-x``. A mutation is caught when
a test fails. The report lists every mutation, whether it was caught and by which test; the list
and its last result are in docs/mutations.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: the tests that score against truth (chains vs simulators, simulators vs seeds and dynamics)
TRUTH_TESTS = ("tests/test_torque_chain.py", "tests/test_torque_realisations.py",
               "tests/test_sim_truth.py", "tests/test_sim_torque.py", "tests/test_clearance.py",
               "tests/test_sim_clearance.py", "tests/test_influence.py")


@dataclass(frozen=True)
class Mutation:
    name: str
    file: str        # path relative to the repository
    old: str         # exact snippet, found once
    new: str
    what: str        # the bug, in words


def plant(root: Path, m: Mutation) -> None:
    p = root / m.file
    text = p.read_text(encoding="utf-8")
    n = text.count(m.old)
    if n != 1:
        raise SystemExit(f"mutation {m.name}: the snippet occurs {n} times in {m.file} (expected once)")
    p.write_text(text.replace(m.old, m.new), encoding="utf-8")


def copy_repo(dest: Path) -> None:
    ignore = shutil.ignore_patterns(".venv", ".git", "__pycache__", "*.results.mcap", "*.rrd",
                                    ".pytest_cache", ".hypothesis")
    shutil.copytree(REPO, dest, ignore=ignore)


def run_one(m: Mutation, scratch: Path, tests: tuple[str, ...]) -> tuple[bool, str, float]:
    """(caught, the first failing test or '', seconds)."""
    root = scratch / "repo"
    if root.exists():
        shutil.rmtree(root)
    copy_repo(root)
    plant(root, m)
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_CACHE_DIR=str(scratch / "numba"),
               PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                        *tests], cwd=root, env=env, capture_output=True, text=True)
    failed = next((line.split(" ")[1] for line in r.stdout.splitlines()
                   if line.startswith(("FAILED ", "ERROR "))), "")
    return r.returncode != 0, failed, time.perf_counter() - t0


def main(argv=None) -> int:
    from .mutation_list import MUTATIONS  # the list follows the code: kept in its own file
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", help="run only these mutations")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--markdown", type=Path, help="also write the report to this file")
    ap.add_argument("--tests", nargs="+", default=list(TRUTH_TESTS), help="test files to run")
    a = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not a.only or m.name in a.only]
    if a.list:
        for m in chosen:
            print(f"{m.name:28s} {m.file}: {m.what}")
        return 0
    for m in chosen:  # every snippet must still be in the code before anything runs
        if (REPO / m.file).read_text(encoding="utf-8").count(m.old) != 1:
            raise SystemExit(f"mutation {m.name}: its snippet is not found once in {m.file}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="mutations-") as d:
        for m in chosen:
            caught, test, secs = run_one(m, Path(d), tuple(a.tests))
            rows.append((m, caught, test, secs))
            print(f"{'caught' if caught else 'MISSED':6s} {m.name:28s} {secs:6.0f} s  {test}",
                  flush=True)
    n = sum(r[1] for r in rows)
    lines = ["| mutation | file | the bug | caught by |", "|---|---|---|---|"]
    lines += [f"| `{m.name}` | `{m.file}` | {m.what} | {('`' + t + '`') if c else '**missed**'} |"
              for m, c, t, _ in rows]
    text = "\n".join(lines) + f"\n\n{n} of {len(rows)} caught ({100 * n / max(1, len(rows)):.0f} %).\n"
    print("\n" + text)
    if a.markdown:
        a.markdown.write_text(text, encoding="utf-8")
    return 0 if n == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
