"""Bad input ends with one clear line and exit status 2; faults leave a readable results file."""

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from scipy.signal import butter, sosfilt

from _damage import write
from pipeline.mcap_source import McapSource
from pipeline.testing import TORQUE_RIG

ROOT = Path(__file__).resolve().parents[1]
RIG = TORQUE_RIG
PROBE = """[[clearance.probe]]
name = "ecs1"
topic = "/tach1/raw"
blades = 60
circuit_gain_codes = 50000.0
ld_over_l0 = 0.0187
[clearance.probe.calibration]
clearance_mm = [0.3, 0.5, 0.7, 0.9]
code_blade = [100.0, 200.0, 150.0, 400.0]
code_gap = [1000.0, 1000.0, 1000.0, 1000.0]
"""


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pipeline", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd or ROOT, timeout=120)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    d = tmp_path_factory.mktemp("good")
    x = np.random.default_rng(0).standard_normal(4000)
    write(d / "rec.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (1000.0, x)}, rig_text=RIG)
    return d


def other_schema(d):
    with open(d / "x.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("std_msgs/String", "ros1msg", b"string data")
        for topic in ("/tach1/raw", "/tach2/raw"):
            cid = w.register_channel(topic, "ros1", sid)
            w.add_message(cid, 0, b"\x00\x00\x00\x00", 0)
        w.add_attachment(0, 0, "rig.toml", "application/toml", RIG.encode())
        w.finish()


CASES = {
    "not an MCAP": (lambda d: (d / "x.mcap").write_text("hello"), [], "not an MCAP file"),
    "empty file": (lambda d: (d / "x.mcap").write_bytes(b""), [], "not an MCAP file"),
    "magic then garbage": (lambda d: (d / "x.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 40),
                           [], "no message could be read"),
    "wrong schema": (other_schema, [], "has schema 'std_msgs/String', expected rotorscope.SampleChunk"),
    "rig key missing": (None, ["--rig", RIG.replace("teeth = 40\n", "")], "torque.teeth: missing"),
    "rig key ill-typed": (None, ["--rig", RIG.replace("teeth = 40", 'teeth = "forty"')],
                          "torque.teeth: expected an integer ≥ 2, ≤ 1000, got 'forty'"),
    "rig not TOML": (None, ["--rig", "[torque\nteeth = "], "not valid TOML"),
    "topic the recording lacks": (None, ["--rig", RIG.replace("/tach2/raw", "/tach9/raw")],
                                  "no channel /tach9/raw (torque.tach_turbine)"),
    "calibration not monotone": (None, ["--rig", PROBE],
                                 "code_gap - code_blade is not monotone in clearance_mm"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_one_line_exit_2(tmp_path, good, case):
    make, extra, message = CASES[case]
    rec = good / "rec.mcap"
    if make is not None:
        make(tmp_path)
        rec = tmp_path / "x.mcap"
    if extra:
        (tmp_path / "rig.toml").write_text(extra[1])
        extra = ["--rig", tmp_path / "rig.toml"]
    r = cli("replay", rec, *extra, "--out", tmp_path / "res.mcap")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rotorscope: error: ") and message in lines[0], r.stderr
    if make is not None and case != "wrong schema":
        r = cli("info", rec)
        assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1


def test_info_on_a_truncated_recording_lists_what_is_there(tmp_path, good):
    data = (good / "rec.mcap").read_bytes()
    (tmp_path / "t.mcap").write_bytes(data[:len(data) // 2])
    r = cli("info", tmp_path / "t.mcap")
    assert r.returncode == 0 and "no summary" in r.stdout and "/tach1/raw" in r.stdout


class Diff:
    """A two-input stand-in stage (the aligner needs equal rates)."""

    def __init__(self, a, b, out):
        from pipeline import Stage
        self.__class__ = type("Diff", (Stage,), {"process": lambda s, x, y: [x.derive(
            x.samples - y.samples, signal=out)]})
        self.inputs, self.outputs = (a, b), (out,)


def test_chain_with_rate_mismatched_inputs_is_left_out(tmp_path, monkeypatch, capsys):
    import pipeline.chains as chains
    from pipeline.cli import main
    from pipeline.testing import stand_in_chains
    from stages.iir import SosFilter
    x = np.random.default_rng(0).standard_normal(4000)
    probe = '[[clearance.probe]]\nname = "ecs1"\ntopic = "/ecs1/code"\nblades = 8\n' \
            'circuit_gain_codes = 50000.0\nld_over_l0 = 0.0187\n'
    write(tmp_path / "r.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (2000.0, np.r_[x, x]),
                                "/ecs1/code": (1000.0, x)}, rig_text=RIG + probe)
    sos = butter(2, 0.1, output="sos")
    monkeypatch.setattr(chains, "registered", stand_in_chains(lambda chain, section: {
        "torque": [Diff("/tach1/raw", "/tach2/raw", "/torque/d"), SosFilter("/torque/d", "/torque/twist", sos)],
        "clearance": [SosFilter("/ecs1/code", "/clearance/ecs1/f", sos)]}[chain]))
    assert main(["replay", str(tmp_path / "r.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["rotorscope: rate_mismatch: /tach1/raw, /tach2/raw at 0.000000 s: inputs of one "
                   "chain disagree in rate (/tach1/raw at 1000 Hz, /tach2/raw at 2000 Hz): the chain "
                   "is not run (2 outputs missing, e.g. /torque/d)"]
    src = McapSource(tmp_path / "o.mcap")
    assert set(src.available) == {"/clearance/ecs1/f", "/diagnostics"}
    y = np.concatenate([c.samples for c in src])
    assert np.array_equal(y, sosfilt(sos, x))
    with open(tmp_path / "o.mcap", "rb") as f:
        (_, ch, m), = make_reader(f).iter_messages(topics=["/diagnostics"])
    assert ch.message_encoding == "json" and b'"kind": "rate_mismatch"' in m.data
    monkeypatch.setattr(chains, "registered", stand_in_chains(
        lambda chain, section: [Diff("/tach1/raw", "/tach2/raw", "/d")] if chain == "torque" else []))
    assert main(["replay", str(tmp_path / "r.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 2
    assert "nothing to replay" in capsys.readouterr().err


RUNNER = """
import sys, time
import numpy as np
from scipy.signal import butter
import pipeline.chains as C
from pipeline.testing import stand_in_chains
from stages.iir import SosFilter

class Slow(SosFilter):
    def process(self, chunk):
        time.sleep(0.01)
        out = super().process(chunk)
        with open(sys.argv[1], "a") as f:
            f.write(f"{chunk.stop / chunk.rate_hz}\\n")
        return out

sos = butter(2, 0.1, output="sos")
C.registered = stand_in_chains(lambda chain, section: [Slow("/tach1/raw", "/f1", sos),
                                                        SosFilter("/tach2/raw", "/f2", sos)])
from pipeline.cli import main
sys.exit(main(sys.argv[2:]))
"""


def start_slow_replay(tmp_path):
    x = np.random.default_rng(5).standard_normal(60_000)
    write(tmp_path / "long.mcap", {"/tach1/raw": (2000.0, x), "/tach2/raw": (2000.0, x)},
          rig_text=RIG, message_len=1000, chunk_size=1 << 20)
    (tmp_path / "runner.py").write_text(textwrap.dedent(RUNNER))
    progress = tmp_path / "progress.txt"
    p = subprocess.Popen([sys.executable, str(tmp_path / "runner.py"), str(progress), "replay",
                          str(tmp_path / "long.mcap"), "--out", str(tmp_path / "res.mcap"), "--quiet"],
                         cwd=ROOT, stderr=subprocess.PIPE, text=True)
    return p, progress, x


def processed_s(progress):
    try:
        lines = progress.read_text().split()
    except FileNotFoundError:
        return 0.0
    return float(lines[-1]) if lines else 0.0


def wait_for(progress, p, t_s):
    deadline = time.monotonic() + 90
    while processed_s(progress) < t_s:
        assert p.poll() is None and time.monotonic() < deadline, "replay ended too early"
        time.sleep(0.05)


def test_sigkill_leaves_results_readable_up_to_the_last_second(tmp_path):
    p, progress, x = start_slow_replay(tmp_path)
    wait_for(progress, p, 12.85)   # just before a whole second: the worst case
    p.send_signal(signal.SIGKILL)
    p.wait(30)
    done = processed_s(progress)
    src = McapSource(tmp_path / "res.mcap")
    assert src.summary is None
    got = {}
    for c in src:
        got.setdefault(c.signal, []).append(c)
    f1 = np.concatenate([c.samples for c in got["/f1"]])
    on_disk = len(f1) / 2000.0
    print(f"SIGKILL at {done:.2f} s processed: {on_disk:.2f} s of /f1 on disk")
    assert done - 2.0 <= on_disk <= done
    assert np.array_equal(f1, sosfilt(butter(2, 0.1, output="sos"), x)[:len(f1)])
    assert {d.kind for d in src.diagnostics} <= {"unfinished", "truncated"}


@pytest.mark.parametrize("sig, word", [(signal.SIGINT, "interrupted"), (signal.SIGTERM, "terminated")])
def test_sigint_or_sigterm_finishes_the_file_and_says_up_to_when(tmp_path, sig, word):
    p, progress, x = start_slow_replay(tmp_path)
    wait_for(progress, p, 6.0)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"rotorscope: {word}: ")
    complete = float(line.split("complete up to ")[1].split(" s")[0])
    with open(tmp_path / "res.mcap", "rb") as f:
        assert make_reader(f).get_summary() is not None      # finished cleanly
    src = McapSource(tmp_path / "res.mcap")
    got = {}
    for c in src:
        got.setdefault(c.signal, []).append(c.samples)
    f1, f2 = np.concatenate(got["/f1"]), np.concatenate(got["/f2"])
    assert 5.5 <= complete <= min(len(f1), len(f2)) / 2000.0 and src.diagnostics == []
    assert np.array_equal(f1, sosfilt(butter(2, 0.1, output="sos"), x)[:len(f1)])


SCENARIO = """seed = 11
duration_s = 6.0
sample_rate_hz = 50000.0
truth_rate_hz = 1000.0
teeth = 40
speed_rpm = 10000.0
natural_frequency_hz = 120.0
damping_ratio = 0.01
design_torque_nm = 10000.0
torque_nm = [[0.0, 10000.0]]
mount_phase_rad = 0.5
f_min_hz = 60.0
f_max_hz = 200.0
f_init_hz = 130.0
"""


@pytest.mark.skipif(not (ROOT / "stages" / "torque" / "chain.py").exists(), reason="no torque chain")
def test_sigkill_of_a_real_torque_replay(tmp_path):
    (tmp_path / "s.toml").write_text(SCENARIO)
    rec = tmp_path / "sim.mcap"
    assert cli("simulate", "torque", "--scenario", tmp_path / "s.toml", "--out", rec).returncode == 0
    assert cli("replay", rec, "--out", tmp_path / "full.mcap", "--quiet").returncode == 0
    log = tmp_path / "stderr.txt"
    with open(log, "w") as err:
        p = subprocess.Popen([sys.executable, "-m", "pipeline", "replay", str(rec), "--realtime",
                              "--reading", "smoothed",   # as the full replay (--realtime: causal)
                              "--out", str(tmp_path / "res.mcap")], cwd=ROOT, stderr=err)
        deadline = time.monotonic() + 60
        done = 0.0
        while done < 3.3:
            assert p.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
            lines = [ln for ln in log.read_text().splitlines() if "% " in ln]
            done = float(lines[-1].split("%")[1].split("/")[0]) if lines else 0.0
        p.send_signal(signal.SIGKILL)
        p.wait(30)

    def load(path):
        src = McapSource(path)
        got = {}
        for c in src:
            got.setdefault(c.signal, []).append(c.samples)
        return src, {k: np.concatenate(v) for k, v in got.items()}

    src, part = load(tmp_path / "res.mcap")
    _, full = load(tmp_path / "full.mcap")
    # the smoothed torque reading lags its causal one by [torque.stiffness] lag_s: killed, its
    # topics end that much earlier ("ended_early")
    assert {d.kind for d in src.diagnostics} <= {"unfinished", "truncated", "ended_early"}
    twist = part["/torque/twist"]
    on_disk = len(twist) / src.channels["/torque/twist"].rate_hz
    print(f"real torque replay killed at >= {done:.2f} s processed: {on_disk:.2f} s of /torque/twist on disk")
    assert done - 2.0 <= on_disk
    for topic, x in part.items():
        assert np.array_equal(x, full[topic][:len(x)], equal_nan=True), topic


def test_each_problem_is_one_stderr_line_and_one_diagnostics_message(tmp_path, monkeypatch, capsys):
    import pipeline.chains as chains
    from pipeline.cli import main
    from pipeline.diagnostics import Diagnostic
    from pipeline.testing import stand_in_chains
    from stages.iir import SosFilter
    rng = np.random.default_rng(4)
    x = rng.standard_normal(20_000)
    x[3000:3010] = np.inf
    x[8000:8400] = 0.0                      # a dead input for 40 ms
    data = write(tmp_path / "ok.mcap", {"/tach1/raw": (1000.0, x), "/tach2/raw": (1000.0, x)},
                 rig_text=RIG)
    from _damage import chunks, data_end
    a, b = chunks(data)[24]                 # the messages at 12.0 s
    bad = bytearray(data[:data_end(data)])
    bad[a + 70] ^= 0x55
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    sos = butter(2, 0.1, output="sos")
    monkeypatch.setattr(chains, "registered", stand_in_chains(lambda chain, section: [
        SosFilter("/tach1/raw", "/f1", sos), SosFilter("/tach2/raw", "/f2", sos)]))
    assert main(["replay", str(tmp_path / "bad.mcap"), "--out", str(tmp_path / "o.mcap"), "--quiet"]) == 0
    lines = capsys.readouterr().err.splitlines()
    with open(tmp_path / "o.mcap", "rb") as f:
        r = make_reader(f)
        msgs = [Diagnostic.from_json(m.data) for _, _, m in r.iter_messages(topics=["/diagnostics"])]
        schema = next(s for s in r.get_summary().schemas.values() if s.name == "rotorscope.Diagnostic")
    assert schema.encoding == "jsonschema"
    assert sorted(lines) == sorted(d.line(0) for d in msgs)
    got = sorted((d.kind, d.topic, d.time_s(0)) for d in msgs)
    assert got == sorted([("nonfinite", "/tach1/raw", 3.0), ("nonfinite", "/tach2/raw", 3.0),
                          ("flat", "/tach1/raw", 8.0), ("flat", "/tach2/raw", 8.0),
                          ("corrupt", "", 12.0), ("gap", "/tach1/raw", 12.0),
                          ("gap", "/tach2/raw", 12.0), ("unfinished", "", 19.5)])
