"""Mutation testing of the chains: plant small bugs, see which the truth-based tests catch.

``python -m benchmarks.mutations [--only NAME ...] [--list] [--markdown FILE] [--tests FILE ...]``

Each mutation of ``benchmarks/mutation_list.py`` replaces exact snippets of the chains' sources
(each must occur once, so a refactor that moves it makes the mutation fail loudly instead of
testing nothing). For each, the repository is copied to a scratch folder, the bug planted, and
its chain's truth-based tests (:data:`TORQUE_TESTS`, :data:`CLEARANCE_TESTS`: the chains scored
against the simulators' truth first, then the simulators checked against the seeds and their own
dynamics; not the golden files, tests marked ``golden``, nor the plain references that copy the
chains' arithmetic) run with ``-x``. A mutation is caught when a test fails; the report names the
first. The list and its last result are in docs/mutations.md.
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

#: the tests that score a chain against truth (the simulators' truth, checked itself against the
#: seeds and the integrated dynamics in test_sim_*), per chain: a mutation runs those of its chain
TORQUE_TESTS = ("tests/test_torque_chain.py", "tests/test_torque_realisations.py",
                "tests/test_sim_truth.py", "tests/test_sim_torque.py")
CLEARANCE_TESTS = ("tests/test_clearance_calibration_curve.py", "tests/test_clearance.py",
                   "tests/test_clearance_commands.py",
                   "tests/test_clearance_heldout.py", "tests/test_sim_clearance.py", "tests/test_influence.py")


@dataclass(frozen=True)
class Edit:
    file: str        # path relative to the repository
    old: str         # exact snippet, found once
    new: str


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str                  # the bug, in words
    edits: tuple[Edit, ...]
    tests: tuple[str, ...] = ()

    def with_tests(self, tests: tuple[str, ...]) -> "Mutation":
        return Mutation(self.name, self.what, self.edits, tests)

    def files(self) -> str:
        return ", ".join(dict.fromkeys(f"`{e.file}`" for e in self.edits))


def plant(root: Path, m: Mutation) -> None:
    """Apply the mutation's edits in order; each snippet must occur once when its turn comes."""
    for e in m.edits:
        p = root / e.file
        text = p.read_text(encoding="utf-8")
        n = text.count(e.old)
        if n != 1:
            raise SystemExit(f"mutation {m.name}: the snippet occurs {n} times in {e.file} (expected once)")
        p.write_text(text.replace(e.old, e.new), encoding="utf-8")


def copy_repo(dest: Path, sources_only: bool = False) -> None:
    """The repository without its environment and caches (``sources_only``: its Python only)."""
    skip = [".venv", ".git", "__pycache__", "*.results.mcap", "*.rrd", ".pytest_cache", ".hypothesis"]
    if sources_only:
        skip += ["recordings", "docs", "tests"]
    shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(*skip))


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
                        "-m", "not golden", *tests], cwd=root, env=env, capture_output=True, text=True)
    failed = next((line.split(" ")[1] for line in r.stdout.splitlines()
                   if line.startswith(("FAILED ", "ERROR "))), "")
    return r.returncode != 0, failed, time.perf_counter() - t0


def main(argv=None) -> int:
    from .mutation_list import MUTATIONS  # the list follows the code: kept in its own file
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", help="run only these mutations")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--markdown", type=Path, help="also write the report to this file")
    ap.add_argument("--tests", nargs="+", help="test files to run (default: the mutation's chain's)")
    a = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not a.only or m.name in a.only]
    if a.list:
        for m in chosen:
            print(f"{m.name:34s} {m.files()}: {m.what}")
        return 0
    with tempfile.TemporaryDirectory(prefix="mutations-check-") as d:  # every snippet, before anything runs
        for m in chosen:
            copy_repo(Path(d) / m.name, sources_only=True)
            plant(Path(d) / m.name, m)
    rows = []
    with tempfile.TemporaryDirectory(prefix="mutations-") as d:
        for m in chosen:
            caught, test, secs = run_one(m, Path(d), tuple(a.tests or m.tests))
            rows.append((m, caught, test, secs))
            print(f"{'caught' if caught else 'MISSED':6s} {m.name:34s} {secs:6.0f} s  {test}",
                  flush=True)
    n = sum(r[1] for r in rows)
    lines = ["| mutation | file | the bug | caught by |", "|---|---|---|---|"]
    lines += [f"| `{m.name}` | {m.files()} | {m.what} | {('`' + t + '`') if c else '**missed**'} |"
              for m, c, t, _ in rows]
    text = "\n".join(lines) + f"\n\n{n} of {len(rows)} caught ({100 * n / max(1, len(rows)):.0f} %).\n"
    print("\n" + text)
    if a.markdown:
        a.markdown.write_text(text, encoding="utf-8")
    return 0 if n == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
