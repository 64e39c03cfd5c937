"""Import layering, read from the sources with ``ast`` (imports inside functions included).

- ``stages`` imports neither the simulators (``pipeline.sim``) nor ``benchmarks``: production
  stages never depend on evaluation code or on the bench physics they are scored against;
- ``pipeline`` imports no chain module (``stages.*``): it reaches the chains only through the
  registry, ``pipeline/chains.py``, which imports the packages named in ``CHAIN_PACKAGES``
  by name; the one exception, the simulators (``pipeline/sim/*``), may import the equation homes
  for the forward forms of the equations they integrate.
"""

import ast
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: what the simulators may import from ``stages``: the homes of the equations they integrate
EQUATION_HOMES = {"stages.torque.model", "stages.clearance.circuit",
                  "stages.clearance.response"}  # the joint model's reading kernel κ_k (issue 15)


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """(line, module) of every import in ``path``, relative ones made absolute; ``from X import Y``
    gives both X and X.Y (Y may be a module); ``importlib.import_module("...")`` and
    ``__import__("...")`` with a literal name count too."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    mod = module_name(path, root)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, *([node.module] if node.module else [])])
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value))
    return out


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def breaches(root: Path = ROOT) -> list[str]:
    """Every import under ``root`` that breaks the rules (the module docstring), as lines."""
    found = []
    for path in sorted([*root.glob("stages/**/*.py"), *root.glob("pipeline/**/*.py")]):
        rel = path.relative_to(root).as_posix()
        for line, name in imports(path, root):
            if rel.startswith("stages/"):
                bad = within(name, "pipeline.sim") or within(name, "benchmarks")
            elif rel.startswith("pipeline/sim/"):
                bad = within(name, "stages") and name not in EQUATION_HOMES \
                    and not any(within(name, home) for home in EQUATION_HOMES)
            else:
                bad = within(name, "stages")
            if bad:
                found.append(f"{rel}:{line}: imports {name}")
    return found


def test_layers_the_right_way_round():
    assert breaches() == []


def test_the_check_sees_imports_inside_functions_relative_and_by_name(tmp_path):
    files = {
        "stages/__init__.py": "",
        "stages/x/__init__.py": "",
        "stages/x/report.py": "def f():\n    from pipeline.sim.clearance import simulate\n",
        "stages/x/score.py": "from pipeline import sim\nimport benchmarks.plain\n",
        "pipeline/__init__.py": "",
        "pipeline/replay.py": "import importlib\nimportlib.import_module('stages.torque.chain')\n",
        "pipeline/chains.py": "import importlib\nfor n in ('stages.torque',):\n    importlib.import_module(n)\n",
        "pipeline/sim/__init__.py": "",
        "pipeline/sim/torque.py": "from stages.torque.model import stiffness\n",
        "pipeline/sim/clearance.py": "def f():\n    from stages.clearance import detect\n",
        "pipeline/commands/info.py": "def run():\n    from ...stages.torque import chain\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(textwrap.dedent(text))
    found = breaches(tmp_path)
    assert found == [
        "pipeline/commands/info.py:2: imports stages.torque",
        "pipeline/commands/info.py:2: imports stages.torque.chain",
        "pipeline/replay.py:2: imports stages.torque.chain",
        "pipeline/sim/clearance.py:2: imports stages.clearance",
        "pipeline/sim/clearance.py:2: imports stages.clearance.detect",
        "stages/x/report.py:2: imports pipeline.sim.clearance",
        "stages/x/report.py:2: imports pipeline.sim.clearance.simulate",
        "stages/x/score.py:1: imports pipeline.sim",
        "stages/x/score.py:2: imports benchmarks.plain",
    ], found
