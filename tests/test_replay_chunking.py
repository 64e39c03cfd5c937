"""Issue 2's acceptance: replays with --chunk-ms 1, 37 and 1000 are bit-identical on every topic,
and the results files byte for byte."""

from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.results import load

ROOT = Path(__file__).resolve().parents[1]
RECORDINGS = sorted(p for p in (ROOT / "recordings").glob("*.mcap") if not p.name.endswith(".results.mcap"))


def test_there_are_shipped_recordings():
    assert RECORDINGS, "recordings/ holds no bench recording"


@pytest.mark.parametrize("recording", RECORDINGS, ids=lambda p: p.stem)
def test_chunking_does_not_change_results(recording, tmp_path):
    results = {}
    for ms in ("1", "37", "1000"):
        out = tmp_path / f"r{ms}.mcap"
        assert main(["replay", str(recording), "--out", str(out), "--chunk-ms", ms, "--quiet", "--end", "1.0"]) == 0
        results[ms] = load(out)
    sig1, ev1 = results["1"]
    assert sig1, "the replay produced no signal"
    for ms in ("37", "1000"):
        sig, ev = results[ms]
        assert sig.keys() == sig1.keys() and ev.keys() == ev1.keys()
        for topic, s in sig1.items():
            o = sig[topic]
            assert (o.start, o.rate_hz, o.unit) == (s.start, s.rate_hz, s.unit), topic
            assert o.samples.dtype == s.samples.dtype and np.array_equal(o.samples, s.samples, equal_nan=True), \
                f"{topic} differs between --chunk-ms 1 and {ms}"
        for topic, cols in ev1.items():
            for k, v in cols.items():
                assert np.array_equal(ev[topic][k], v, equal_nan=True), f"{topic}.{k} differs at {ms} ms"


@pytest.mark.parametrize("recording", RECORDINGS, ids=lambda p: p.stem)
def test_chunking_does_not_change_a_byte_of_the_results_file(recording, tmp_path):
    """The whole file, not only its contents: the same messages in the same MCAP chunks. In
    process, as the command line travels in the file and would name the chunk."""
    from pipeline.replay import replay

    files = {}
    for ms in (7, 250, 1000, 3000):
        replay(recording, out=tmp_path / f"r{ms}.mcap", chunk_ms=ms, threads=1, quiet=True)
        files[ms] = (tmp_path / f"r{ms}.mcap").read_bytes()
    for ms in (250, 1000, 3000):
        assert files[ms] == files[7], f"--chunk-ms {ms} and 7 give different files"


def test_the_default_chunk_is_the_shortest_of_the_chains_own_and_short_when_watched():
    from pipeline.chains import registered
    from pipeline.plan import plan_replay
    from pipeline.replay import DEFAULT_CHUNK_MS, default_chunk_ms

    own = {spec.name: spec.chunk_ms for spec in registered()}
    torque, clearance = (plan_replay(ROOT / "recordings" / f"{n}_demo.mcap") for n in ("torque", "clearance"))
    assert default_chunk_ms(torque) == own["torque"] > DEFAULT_CHUNK_MS   # 2 × 100 kHz: a long chunk
    assert default_chunk_ms(clearance) == own["clearance"] == DEFAULT_CHUNK_MS   # 1 MHz: a short one
    assert default_chunk_ms(torque, watched=True) == DEFAULT_CHUNK_MS
    both = torque.__class__(**{**torque.__dict__, "chains": torque.chains + clearance.chains})
    assert default_chunk_ms(both) == min(own.values())


def test_replay_help_says_each_chains_own_chunk(capsys):
    from pipeline.chains import registered

    try:
        main(["replay", "--help"])
    except SystemExit:
        pass
    text = " ".join(capsys.readouterr().out.split())
    for spec in registered():
        assert f"{spec.chunk_ms:g} for {spec.name}" in text, spec.name
