"""The README's Python example runs as written (on a stand-in recording with the same topic)."""

import os
import re
from pathlib import Path

import numpy as np

from pipeline.results import load
from pipeline.testing import write_recording

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs(tmp_path):
    text = README.read_text()
    block = re.search(r"### From Python\n\n((?:    .*\n|\n)+)", text).group(1)
    code = "\n".join(line[4:] for line in block.splitlines())
    rec = tmp_path / "stand_in.mcap"
    write_recording(rec, {"/tach1/raw": (100_000.0, np.sin(np.arange(50_000) * 0.3).astype(np.float32), "V")})
    code = re.sub(r'"recordings/\w+\.mcap"', repr(str(rec)), code)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    signals, _ = load(tmp_path / "mine.mcap")
    assert len(signals["/my/tach1_low"].samples) == 50_000
