"""Suite-wide settings and checks.

- hypothesis runs a fixed, derandomised set of examples (no database, no deadline), so that
  every run of the suite checks the same cases on any machine;
- no command harms its input: every input file a ``rotorscope`` command line names (its
  command's ``paths(args)``) is hashed before and after each command the tests run, in-process
  (``main``) or as a subprocess, and the shipped recordings before and after the session.
"""

import contextlib
import hashlib
import importlib
import io
import os
import subprocess
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("explore", deadline=None)   # HYPOTHESIS_PROFILE=explore: new examples
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))

ROOT = Path(__file__).resolve().parents[1]


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _hashes(paths) -> dict[Path, str]:
    return {p: _digest(p) for p in paths if p.is_file()}


def _inputs(argv: list[str]) -> list[Path]:
    """The input files of a rotorscope command line (``paths(args)`` of its command)."""
    from pipeline import cli
    parse = getattr(cli, "parse", lambda argv: cli.build_parser().parse_args(argv))
    try:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            args = parse([str(a) for a in argv])
            if not hasattr(getattr(args, "_module", None), "paths"):
                return []
            inputs, _ = args._module.paths(args)
    except (Exception, SystemExit):
        return []
    return [Path(p) for p in inputs if p is not None]


def _cli_argv(cmd) -> list[str] | None:
    """The rotorscope arguments of a subprocess command line (``python -m pipeline ...``, the
    ``rotorscope`` script, a test's runner script), or None."""
    from pipeline.cli import COMMANDS
    if not isinstance(cmd, (list, tuple)):
        return None
    tokens = [str(c) for c in cmd]
    names = {importlib.import_module(m).GROUP or importlib.import_module(m).NAME for m in COMMANDS}
    launcher = any(t == "pipeline" or t.endswith(("rotorscope", ".py")) for t in tokens[:3])
    first = next((k for k, t in enumerate(tokens) if k and t in names), None)
    return tokens[first:] if launcher and first is not None else None


class Harmed:
    """Inputs whose bytes a command changed."""

    def __init__(self):
        self.found: list[str] = []

    def check(self, before: dict[Path, str], what: str) -> None:
        for p, h in before.items():
            if p.is_file() and _digest(p) != h:
                self.found.append(f"{what} changed its input {p}")


@pytest.fixture(autouse=True)
def no_input_is_harmed(monkeypatch):
    import pipeline.cli
    harmed = Harmed()
    for name in pipeline.cli.COMMANDS:
        mod = importlib.import_module(name)

        def run(args, _run=mod.run, _mod=mod):
            inputs, _ = _mod.paths(args) if hasattr(_mod, "paths") else ([], [])
            before = _hashes(Path(p) for p in inputs if p is not None)
            try:
                return _run(args)
            finally:
                harmed.check(before, f"rotorscope {_mod.NAME}")
        monkeypatch.setattr(mod, "run", run)

    class Watched(subprocess.Popen):
        def __init__(self, cmd, *a, **kw):
            argv = _cli_argv(cmd)
            self._before = _hashes(_inputs(argv)) if argv else {}
            self._what = " ".join(argv[:2]) if argv else ""
            super().__init__(cmd, *a, **kw)

        def wait(self, timeout=None):
            code = super().wait(timeout)
            if self._before:
                harmed.check(self._before, f"rotorscope {self._what}")
                self._before = {}
            return code

    monkeypatch.setattr(subprocess, "Popen", Watched)
    yield
    assert harmed.found == []


@pytest.fixture(autouse=True, scope="session")
def shipped_recordings_unharmed():
    files = sorted((ROOT / "recordings").rglob("*"))
    before = _hashes(files)
    yield
    assert _hashes(files) == before, "a test changed a shipped recording or its expectations"
