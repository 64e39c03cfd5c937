"""A recording written by other software that follows the contract replays like our own.

The torque demo's sensors (f32) and the clearance demo's code (i32) are written again with the
protobuf runtime in 1000-sample messages with the rig attached; the replay of that file must give
the same results, bit for bit, as the replay of the original over the same span.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.mcap_source import McapSource
from pipeline.results import load
from pipeline.testing import write_recording

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("demo,topics,dtype,end", [
    ("torque_demo", ("/tach1/raw", "/tach2/raw"), np.float32, 0.6),
    ("clearance_demo", ("/ecs1/code", "/opr/raw"), None, 0.2),
])
def test_other_software_recording_replays_like_ours(demo, topics, dtype, end, tmp_path):
    original = ROOT / "recordings" / f"{demo}.mcap"
    src = McapSource(original)
    signals, _ = load(original, topics=list(topics))
    channels = {}
    for t in topics:
        s = signals[t]
        n = int(round(end * s.rate_hz))
        x = s.samples[:n] if dtype is None else s.samples[:n].astype(dtype)
        channels[t] = (s.rate_hz, x, s.unit)
    assert channels[topics[0]][1].dtype in (np.float32, np.int32)
    other = tmp_path / "other.mcap"
    write_recording(other, channels, rig_text=src.rig_text, message_len=1000, t0_ns=src.origin_ns)
    info = subprocess.run([sys.executable, "-m", "pipeline", "info", str(other)], capture_output=True,
                          text=True, check=True).stdout
    assert all(t in info for t in topics) and "rig" in info
    for path, out in ((original, tmp_path / "a.mcap"), (other, tmp_path / "b.mcap")):
        assert main(["replay", str(path), "--out", str(out), "--end", str(end), "--quiet"]) == 0
    (sa, ea), (sb, eb) = load(tmp_path / "a.mcap"), load(tmp_path / "b.mcap")
    assert sa.keys() == sb.keys() and ea.keys() == eb.keys() and (sa or ea)
    for t in sa:
        assert np.array_equal(sa[t].samples, sb[t].samples, equal_nan=True), t
    for t in ea:
        for k in ea[t]:
            assert np.array_equal(ea[t][k], eb[t][k], equal_nan=True), f"{t}.{k}"
