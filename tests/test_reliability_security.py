"""Security basics: rig files are data, nothing read is unpickled or evaluated, servers bind to loopback."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE = [p for d in ("pipeline", "stages", "benchmarks") for p in (ROOT / d).rglob("*.py")]
FORBIDDEN = {
    "pickle": re.compile(r"\b(c?pickle|dill|marshal|shelve)\b|allow_pickle\s*=\s*True"),
    "eval/exec": re.compile(r"(?<![\w.])(eval|exec)\s*\("),
    # a default or an assignment of all interfaces (comparisons against them are fine)
    "all-interfaces default": re.compile(r"""(?<![=!<>])=\s*['"](0\.0\.0\.0|::)['"]"""
                                         r"""|\b(host|bind)\s*(:\s*str\s*)?=\s*['"]['"]"""),
    "unsafe YAML": re.compile(r"yaml\.(load|unsafe_load)\s*\((?![^)]*SafeLoader)"),
    "shell command": re.compile(r"shell\s*=\s*True|os\.system\s*\("),
}


def test_code_base_has_no_unsafe_constructs():
    assert len(CODE) > 10
    hits = []
    for path in CODE:
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            for what, pattern in FORBIDDEN.items():
                if pattern.search(code):
                    hits.append(f"{path.relative_to(ROOT)}:{n}: {what}: {line.strip()}")
    assert hits == [], "\n".join(hits)


def test_rig_files_are_parsed_as_data():
    rig = (ROOT / "pipeline" / "rig.py").read_text()
    assert "tomllib.loads" in rig and "import toml\n" not in rig
