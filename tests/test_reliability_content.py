"""Damaged content is a diagnostic, never a crash, a hang or a silent empty result (issue 19,
items 3, 4, 5 and 11): implausible rates, a ``t0_ns`` before the origin, a damaged chunk index,
recordings of which nothing can be read, chains fed at different rates, topic names carrying
terminal escapes, and a recording of 50 000 channels."""

import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.signal import butter, sosfilt

import pipeline.chains as chains
from _damage import records, sample_chunk, write, write_messages
from test_reliability_cli import Diff
from pipeline.cli import main
from pipeline.diagnostics import Diagnostic
from pipeline.mcap_source import McapSource
from pipeline.testing import TORQUE_RIG, stand_in_chains
from stages.iir import SosFilter

ROOT = Path(__file__).resolve().parents[1]
SOS = butter(2, 0.1, output="sos")
N_MSG, MSG = 20, 500          # messages per channel, samples per message


def tach_messages(rate=1000.0, first_rate=None, topics=("/tach1/raw", "/tach2/raw"), t0=0):
    """Two channels of N_MSG abutting messages; the first one's rate is ``first_rate`` if given
    (an extra message in front of the good ones)."""
    x = np.random.default_rng(1).standard_normal(N_MSG * MSG)
    out = []
    for topic in topics:
        if first_rate is not None:
            out.append((topic, t0, sample_chunk(t0, first_rate, x[:MSG])))
        for k in range(N_MSG):
            t = t0 + round(k * MSG * 1e9 / rate)
            out.append((topic, t, sample_chunk(t, rate, x[k * MSG:(k + 1) * MSG])))
    return sorted(out, key=lambda m: m[1]), x


@pytest.fixture
def stand_in(monkeypatch):
    monkeypatch.setattr(chains, "registered", stand_in_chains(lambda chain, section: [
        SosFilter("/tach1/raw", "/torque/twist", SOS), SosFilter("/tach2/raw", "/torque/speed", SOS)]
        if chain == "torque" else []))


@pytest.mark.parametrize("rate", [1e15, 1e12, 1e-300, 1e-3, 0.0, -5.0, math.nan, math.inf])
def test_an_implausible_rate_is_a_bad_message_at_once(tmp_path, rate):
    msgs, x = tach_messages(first_rate=rate)
    write_messages(tmp_path / "r.mcap", msgs)
    src = McapSource(tmp_path / "r.mcap")
    got = {}
    for c in src:
        got.setdefault(c.signal, []).append(c.samples)
    assert {k: np.concatenate(v).tolist() == x.tolist() for k, v in got.items()} == \
        {"/tach1/raw": True, "/tach2/raw": True}            # the good messages, all of them
    assert sorted({d.kind for d in src.diagnostics}) == ["bad_message"]
    assert all("outside 1 Hz .. 1e+08 Hz" in d.detail for d in src.diagnostics)


def test_a_replay_whose_first_message_claims_1e15_hz_finishes(tmp_path):
    """The real torque chain; before, its decimation looped for hours on the plan's 1e15 Hz."""
    msgs, _ = tach_messages(rate=100_000.0, first_rate=1e15)
    write_messages(tmp_path / "r.mcap", msgs, rig_text=TORQUE_RIG)
    r = subprocess.run([sys.executable, "-m", "pipeline", "replay", "r.mcap", "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "bad_message: /tach1/raw" in r.stderr and "rate_change" not in r.stderr
    assert McapSource(tmp_path / "r.results.mcap").duration_s == pytest.approx(0.1, abs=0.01)


def test_t0_before_the_origin_is_a_bad_message(tmp_path, stand_in, capsys):
    msgs, _ = tach_messages(t0=1_000_000_000)
    topic, t, _ = msgs[0]
    msgs[0] = (topic, t, sample_chunk(t - 400_000_000, 1000.0, np.ones(MSG)))   # 0.4 s early
    write_messages(tmp_path / "r.mcap", msgs, rig_text=TORQUE_RIG)
    assert main(["replay", str(tmp_path / "r.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "bad_message: /tach1/raw" in err and "before the recording's origin" in err
    with open(tmp_path / "o.mcap", "rb") as f:
        assert make_reader(f).get_summary() is not None        # the results are finished


def shift_chunk_index(data: bytes, by: int) -> bytes:
    out = bytearray(data)
    for p, op, _ in records(data):
        if op == 0x08:                                         # chunk index: its chunk_start_offset
            off = struct.unpack_from("<Q", out, p + 9 + 16)[0]
            struct.pack_into("<Q", out, p + 9 + 16, off + by)
    return bytes(out)


def test_a_damaged_chunk_index_falls_back_to_a_linear_read(tmp_path, stand_in, capsys):
    x = np.random.default_rng(2).standard_normal(8000)
    data = write(tmp_path / "ok.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (1000.0, x)},
                 rig_text=TORQUE_RIG)
    (tmp_path / "bad.mcap").write_bytes(shift_chunk_index(data, 3))
    src = McapSource(tmp_path / "bad.mcap")
    got = np.concatenate([c.samples for c in src if c.signal == "/tach1/raw"])
    assert np.array_equal(got, x)
    (d,) = src.diagnostics
    assert d.kind == "corrupt" and "chunk index is damaged" in d.detail and "read linearly" in d.detail
    assert main(["replay", str(tmp_path / "bad.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 0
    y = np.concatenate([c.samples for c in McapSource(tmp_path / "o.mcap") if c.signal == "/torque/twist"])
    assert np.array_equal(y, sosfilt(SOS, x).astype(y.dtype))


GARBAGE = {
    "a JSON channel": lambda t: b'{"t0_ns": %d, "rate_hz": 1000.0, "samples_f64": [1.0, 2.0]}' % t,
    "garbage protobuf": lambda t: b"\x0a\xff\xff\xff\xff\x0f\x11garbage",
    "rate 0": lambda t: sample_chunk(t, 0.0, np.ones(MSG)),
    "rate NaN": lambda t: sample_chunk(t, math.nan, np.ones(MSG)),
    "rate inf": lambda t: sample_chunk(t, math.inf, np.ones(MSG)),
}


@pytest.mark.parametrize("case", list(GARBAGE))
def test_a_recording_of_which_nothing_can_be_read_is_an_error(tmp_path, stand_in, capsys, case):
    msgs = [(topic, k * 500_000_000, GARBAGE[case](k * 500_000_000))
            for k in range(N_MSG) for topic in ("/tach1/raw", "/tach2/raw")]
    encodings = {"/tach1/raw": "json", "/tach2/raw": "json"} if case == "a JSON channel" else None
    write_messages(tmp_path / "r.mcap", msgs, rig_text=TORQUE_RIG, encodings=encodings)
    assert main(["replay", str(tmp_path / "r.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("rotorscope: error: ") and "no sample of /tach1/raw, /tach2/raw could be read" in err[-1]
    assert any("bad_message: /tach1/raw" in line for line in err[:-1])
    with open(tmp_path / "o.mcap", "rb") as f:    # the results say so too
        kinds = {Diagnostic.from_json(m.data).kind for _, _, m in make_reader(f).iter_messages()}
    assert "bad_message" in kinds


def test_tachometers_at_different_rates_leave_only_the_torque_chain_out(tmp_path, monkeypatch, capsys):
    """As the real torque chain: each tachometer is filtered first, a later stage aligns the two."""
    x = np.random.default_rng(0).standard_normal(4000)
    probe = ('[[clearance.probe]]\nname = "ecs1"\ntopic = "/ecs1/code"\nblades = 8\n'
             'circuit_gain_codes = 50000.0\nld_over_l0 = 0.0187\n')
    write(tmp_path / "r.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (2000.0, np.r_[x, x]),
                                "/ecs1/code": (1000.0, x)}, rig_text=TORQUE_RIG + probe)
    monkeypatch.setattr(chains, "registered", stand_in_chains(lambda chain, section: {
        "torque": [SosFilter("/tach1/raw", "/torque/a", SOS), SosFilter("/tach2/raw", "/torque/b", SOS),
                   Diff("/torque/a", "/torque/b", "/torque/twist")],
        "clearance": [SosFilter("/ecs1/code", "/clearance/ecs1/f", SOS)]}[chain]))
    assert main(["replay", str(tmp_path / "r.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 0
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("rotorscope: rate_mismatch: /tach1/raw, /tach2/raw") and "not run" in line
    src = McapSource(tmp_path / "o.mcap")
    assert set(src.available) == {"/clearance/ecs1/f", "/diagnostics"}
    assert np.array_equal(np.concatenate([c.samples for c in src]), sosfilt(SOS, x))   # all of it


def test_topic_names_cannot_send_terminal_escapes(tmp_path, stand_in, capsys):
    evil = "/x\x1b]0;owned\x07\x1b[2J"
    msgs, _ = tach_messages(topics=("/tach1/raw", "/tach2/raw", evil))
    write_messages(tmp_path / "r.mcap", [m for m in msgs if not (m[0] == evil and m[1] > 0)],
                   rig_text=TORQUE_RIG.replace("/tach2/raw", "/tach9/raw"))
    assert main(["info", str(tmp_path / "r.mcap")]) == 0
    out = capsys.readouterr().out
    assert "\\x1b]0;owned\\x07" in out and "\x1b" not in out and "\x07" not in out
    assert main(["replay", str(tmp_path / "r.mcap"), "--quiet"]) == 2      # lists the channels
    err = capsys.readouterr().err
    assert "\\x1b[2J" in err and "\x1b" not in err


def test_50000_channels_with_rerun_print_a_few_lines_in_bounded_memory(tmp_path):
    from test_reliability_bombs import peak_rss
    msgs, _ = tach_messages(rate=100_000.0)
    one = sample_chunk(0, 1000.0, np.ones(10))
    msgs += [(f"/many/c{j}", 0, one) for j in range(50_000)]
    write_messages(tmp_path / "many.mcap", sorted(msgs, key=lambda m: m[1]), rig_text=TORQUE_RIG)
    code, err, peak = peak_rss(["replay", "many.mcap", "--rerun", "many.rrd", "--quiet"], tmp_path)
    lines = err.strip().splitlines()
    print(f"50 000 channels with --rerun: {len(lines)} stderr lines, peak RSS {peak / 1e6:.0f} MB")
    assert code == 0, err
    assert len(lines) <= 25 and "more not shown" in err and "are not shown" in err
    assert peak < 1e9
    assert os.path.getsize(tmp_path / "many.rrd") > 0
