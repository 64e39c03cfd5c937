"""rotorscope regress on synthetic recordings through small stand-in chains (issue 7).

The stand-in chain (an IIR filter writing /torque/twist, an intermediate, and block minima of
the probe code as /clearance/ecs1/passages) is monkeypatched into the replay, so these tests
run serially or on an in-process Dask cluster; the real chains are in test_regress_shipped.py.
"""

import math
import tomllib

import numpy as np
import pytest
from scipy import signal

import pipeline.chains
from pipeline import Chunk, EventChunk, Stage
from pipeline.cli import main
from pipeline.mcap_sink import McapSink
from pipeline.regress import expected_path, find_recordings, summarize_all, summarize_results
from pipeline.regress_expect import compare, load_expectation, to_expectation
from pipeline.testing import TORQUE_RIG, stand_in_chains, write_recording
from stages.iir import SosFilter

RIG = TORQUE_RIG + """
[[clearance.probe]]
name = "ecs1"
topic = "/ecs1/code"
blades = 8
circuit_gain_codes = 50000.0
ld_over_l0 = 0.0187
"""
TACH_RATE, CODE_RATE, SECONDS = 10_000.0, 20_000.0, 1.5
BLOCK = 50  # code samples per "blade passage"


class BlockMinima(Stage):
    """Stand-in clearance chain: the minimum of each BLOCK samples (global grid) is a passage."""

    def __init__(self, inp, out, blades, gain):
        self.inputs, self.outputs = (inp,), (out,)
        self.blades, self.gain = blades, gain
        self.carry, self.next = np.empty(0), None

    def process(self, c: Chunk):
        if self.next is not None and c.start != self.next:
            self.carry = np.empty(0)
        self.next = c.stop
        x = np.concatenate([self.carry, c.samples.astype(np.float64)])
        start = c.stop - len(x)
        lo, hi = -(-start // BLOCK) * BLOCK, (c.stop // BLOCK) * BLOCK
        self.carry = x[max(hi, lo) - start:]
        rows = x[lo - start:hi - start].reshape(-1, BLOCK) if hi > lo else np.empty((0, BLOCK))
        k = np.arange(lo, hi, BLOCK) // BLOCK
        code = rows.min(axis=1)
        gap = rows.max(axis=1)
        fields = {"index": (k * BLOCK + rows.argmin(axis=1)).astype(np.int64),
                  "blade": (k % self.blades).astype(np.int32), "revolution": k // self.blades,
                  "code_blade": code, "code_gap": gap, "delta_code": gap - code,
                  "clearance_mm": self.gain * (gap - code)}
        return [EventChunk(self.outputs[0], fields, c.rate_hz, c.stop, origin_ns=c.origin_ns)]


def stand_in_chain(cutoff=0.05, gain=1e-3, carrier_cutoff=0.2):
    def build(chain, section):
        if chain == "torque":
            return [SosFilter("/tach1/raw", "/torque/twist", signal.butter(2, cutoff, output="sos")),
                    SosFilter("/tach2/raw", "/torque/turbine/carrier",
                              signal.butter(2, carrier_cutoff, output="sos"))]
        return [BlockMinima(section.topic, "/clearance/ecs1/passages", section.blades, gain)]
    return stand_in_chains(build)


@pytest.fixture
def chain(monkeypatch):
    def use(**params):
        monkeypatch.setattr(pipeline.chains, "registered", stand_in_chain(**params))
    use()
    return use


def make_recording(path, seed=0, tach_scale=1.0, code_offset=0.0):
    rng = np.random.default_rng(seed)
    n, m = int(TACH_RATE * SECONDS), int(CODE_RATE * SECONDS)
    t = np.arange(n) / TACH_RATE
    tach1 = tach_scale * np.sin(2 * np.pi * 50 * t) + 0.1 * rng.standard_normal(n)
    tach2 = np.sin(2 * np.pi * 80 * t) + 0.1 * rng.standard_normal(n)
    k = np.arange(m)
    depth = 1000 + 100 * ((k // BLOCK) % 8)  # a different dip per blade
    code = 30000 + code_offset - depth * np.exp(-(((k % BLOCK) - 25) / 6.0) ** 2) \
        + 5 * rng.standard_normal(m)
    write_recording(path, {"/tach1/raw": (TACH_RATE, tach1, "V"), "/tach2/raw": (TACH_RATE, tach2, "V"),
                           "/ecs1/code": (CODE_RATE, code.astype(np.int32), "code")},
                    rig_text=RIG, message_len=2000)
    return path


@pytest.fixture
def archive(tmp_path, chain):
    folder = tmp_path / "recordings"
    folder.mkdir()
    make_recording(folder / "a.mcap", seed=0)
    make_recording(folder / "b.mcap", seed=1)
    assert main(["regress", "--update", str(folder)]) == 0
    return folder


def test_summary_statistics_of_known_results(tmp_path):
    rate, origin = 1000.0, 5_000_000_000
    x = np.linspace(0.0, 1.0, 1000)
    x[10] = np.nan
    out = tmp_path / "r.results.mcap"
    with McapSink(out) as sink:
        sink.write(Chunk("/torque/twist", 0, rate, x[:600], "rad", origin))
        sink.write(Chunk("/torque/twist", 800, rate, x[600:], "rad", origin))  # a 200-sample gap
        blade = np.arange(40) % 4
        val = 1.0 + blade + 0.01 * np.arange(40)
        sink.write(EventChunk("/clearance/p/passages",
                              {"index": np.arange(40) * 10, "blade": blade.astype(np.int32),
                               "revolution": np.arange(40) // 4, "clearance_mm": val,
                               "delta_code": 100 * val}, rate, 400, origin_ns=origin))
    s = summarize_results(out, origin - 1_000_000_000, trace_points=12)
    tw = s["/torque/twist"]
    f = x[np.isfinite(x)]
    assert (tw["count"], tw["nonfinite"], tw["unit"], tw["rate_hz"]) == (1000, 1, "rad", rate)
    assert tw["start_s"] == 1.0 and tw["duration_s"] == 1.2
    assert tw["mean"] == pytest.approx(f.mean(), rel=1e-12)
    assert tw["p95"] == pytest.approx(np.percentile(f, 95), rel=1e-12)
    assert len(tw["trace"]) == 12
    assert tw["trace"][0] == pytest.approx(np.nanmean(x[:100]), rel=1e-12)
    assert [math.isnan(v) for v in tw["trace"][5:9]] == [False, True, True, False]  # the gap
    ev = s["/clearance/p/passages"]
    assert ev["count"] == 40 and ev["duration_s"] == pytest.approx(0.39)
    pb = ev["per_blade"]
    assert pb["column"] == "clearance_mm" and pb["blade"] == [0, 1, 2, 3] and pb["count"] == [10] * 4
    assert pb["mean"][2] == pytest.approx(val[blade == 2].mean())
    assert pb["std"][1] == pytest.approx(val[blade == 1].std())
    assert ev["delta_code"]["max"] == pytest.approx(100 * val.max())
    assert "trace" in ev["clearance_mm"] and "trace" not in ev["delta_code"]


def test_update_writes_small_reviewable_files_and_regress_passes(archive, capsys):
    for name in ("a", "b"):
        path = archive / f"{name}.expected.toml"
        text = path.read_text()
        assert len(text) < 12_000, f"{path.name} is {len(text)} bytes"
        doc = tomllib.loads(text)
        assert set(doc["topics"]) == {"/torque/twist", "/clearance/ecs1/passages"}  # no intermediate
        twist = doc["topics"]["/torque/twist"]
        assert twist["tolerance"]["rel"] == 1e-4 and twist["tolerance"]["abs"] > 0
        assert len(twist["trace"]) == 200 and doc["tolerance"]["count"]["abs"] == 0
        assert doc["topics"]["/clearance/ecs1/passages"]["per_blade"]["blade"] == list(range(8))
        digits = [len(repr(v).split("e")[0].replace("-", "").replace(".", "").strip("0"))
                  for v in [twist["mean"], twist["std"], *twist["trace"]]]
        assert max(digits) <= 6  # rounded to 6 significant digits
    capsys.readouterr()
    assert main(["regress", str(archive)]) == 0
    out = capsys.readouterr().out
    assert "a.mcap" in out and "/clearance/ecs1/passages" in out and "MOVED" not in out
    assert "2 recording(s) within tolerance" in out


def test_swapped_recording_data_fails_naming_what_moved(archive, capsys):
    (archive / "a.mcap").replace(archive / "tmp.mcap")
    (archive / "b.mcap").replace(archive / "a.mcap")
    (archive / "tmp.mcap").replace(archive / "b.mcap")
    capsys.readouterr()
    assert main(["regress", str(archive / "a.mcap")]) == 1
    out = capsys.readouterr().out
    assert "a.mcap: /torque/twist: trace[" in out and "moved by" in out
    assert "a.mcap: /clearance/ecs1/passages" in out
    assert "1 of 1 recording(s) moved: a.mcap" in out


def test_modified_signal_fails_and_names_the_topic(archive, tmp_path, capsys):
    copy = tmp_path / "copy"
    copy.mkdir()
    make_recording(copy / "a.mcap", seed=0, tach_scale=1.002)  # 0.2 % more tach amplitude
    (copy / "a.expected.toml").write_bytes((archive / "a.expected.toml").read_bytes())
    capsys.readouterr()
    assert main(["regress", str(copy)]) == 1
    out = capsys.readouterr().out
    moved = [line for line in out.splitlines() if "moved by" in line]
    assert moved and all("/torque/twist" in line for line in moved), out
    assert any(": std moved by" in line for line in moved)
    row = next(line for line in out.splitlines() if "/clearance/ecs1/passages" in line)
    assert " ok" in row


def test_changed_stage_parameter_fails(archive, chain, capsys):
    chain(gain=1.001e-3)  # clearance gain +0.1 %
    capsys.readouterr()
    assert main(["regress", str(archive)]) == 1
    out = capsys.readouterr().out
    assert "a.mcap: /clearance/ecs1/passages: clearance_mm.mean moved by" in out
    assert "per_blade.mean[blade " in out
    assert "/torque/twist" not in "".join(line for line in out.splitlines() if "moved by" in line)
    chain(cutoff=0.0502)
    assert main(["regress", str(archive / "b.mcap")]) == 1
    assert "b.mcap: /torque/twist:" in capsys.readouterr().out


def test_intermediates_compared_only_on_request(tmp_path, chain, capsys):
    rec = make_recording(tmp_path / "a.mcap")
    assert main(["regress", "--update", "--intermediates", str(rec)]) == 0
    assert "/torque/turbine/carrier" in load_expectation(rec)["topics"]
    chain(carrier_cutoff=0.21)
    assert main(["regress", str(rec)]) == 0
    capsys.readouterr()
    assert main(["regress", "--intermediates", str(rec)]) == 1
    assert "a.mcap: /torque/turbine/carrier:" in capsys.readouterr().out


def test_report_plots_what_moved(archive, chain, tmp_path):
    chain(gain=1.01e-3)
    report = tmp_path / "report"
    assert main(["regress", "--report", str(report), str(archive)]) == 1
    index = (report / "index.md").read_text()
    assert "## a.mcap: /clearance/ecs1/passages" in index and "/torque/twist | " in index
    pngs = sorted(p.name for p in report.glob("*.png"))
    assert pngs == ["a_clearance_ecs1_passages.png", "b_clearance_ecs1_passages.png"]
    assert all(f"]({p})" in index for p in pngs)
    assert (report / pngs[0]).read_bytes()[:4] == b"\x89PNG"


def test_bad_input_exits_2_with_a_reason(tmp_path, chain, capsys):
    rec = make_recording(tmp_path / "a.mcap")
    cases = [
        ([str(tmp_path / "nope")], "no such file or folder"),
        ([str(rec)], "regress --update"),  # no expectations yet: says how to make them
        ([str(tmp_path / "empty")], "no recordings"),
        ([str(tmp_path / "a.results.mcap")], "not a recording"),
        (["--jobs", "0", str(rec)], "--jobs"),
    ]
    (tmp_path / "empty").mkdir()
    (tmp_path / "a.results.mcap").write_bytes(b"")
    for argv, reason in cases:
        capsys.readouterr()
        assert main(["regress", *argv]) == 2, argv
        assert reason in capsys.readouterr().err, argv
    assert main(["regress", "--update", str(rec)]) == 0
    capsys.readouterr()
    assert main(["regress", "--intermediates", str(rec)]) == 2
    assert "--update --intermediates" in capsys.readouterr().err
    expected_path(rec).write_text("format = 1\n")
    assert main(["regress", str(rec)]) == 2
    assert "not an expectation file" in capsys.readouterr().err


def test_folder_search_skips_results(tmp_path):
    (tmp_path / "sub").mkdir()
    for name in ("x.mcap", "x.results.mcap", "sub/y.mcap", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    assert find_recordings([tmp_path, tmp_path / "x.mcap"]) == [tmp_path / "sub/y.mcap", tmp_path / "x.mcap"]


def test_in_process_dask_cluster_gives_identical_summaries(archive):
    distributed = pytest.importorskip("distributed")
    recs = find_recordings([archive])
    serial = summarize_all(recs)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        on_dask = summarize_all(recs, dask=cluster.scheduler_address)
    assert repr(on_dask) == repr(serial)  # bit-identical (repr keeps every digit, NaN included)
    for rec, s in zip(recs, serial):
        assert compare(load_expectation(rec), s) == []
        assert to_expectation(s) == to_expectation(on_dask[recs.index(rec)])


def test_a_probe_name_with_a_slash_is_refused_not_passed_falsely(tmp_path, chain, capsys):
    """Issue 19, item 6: the name made /clearance/a/b/passages, which regress did not count as a
    result topic, so an expectation of 5 passages passed against thousands."""
    rec = tmp_path / "slash.mcap"
    make_recording(rec)
    rig = RIG.replace('name = "ecs1"', 'name = "a/b"')
    code = (np.arange(int(CODE_RATE * SECONDS)) % 100).astype(np.int32)
    write_recording(rec, {"/tach1/raw": (TACH_RATE, np.zeros(int(TACH_RATE * SECONDS)), "V"),
                          "/tach2/raw": (TACH_RATE, np.zeros(int(TACH_RATE * SECONDS)), "V"),
                          "/ecs1/code": (CODE_RATE, code, "code")}, rig_text=rig, message_len=2000)
    expected_path(rec).write_text(
        'format = 1\nrecording = "slash.mcap"\nintermediates = false\ntrace_points = 200\n'
        '[tolerance.count]\nabs = 0\nrel = 0.0\n[tolerance.time_s]\nabs = 1e-06\nrel = 0.0\n'
        '[topics."/clearance/a/b/passages"]\nkind = "events"\ncount = 5\n')
    capsys.readouterr()
    assert main(["regress", str(rec)]) == 2
    err = capsys.readouterr().err
    assert "clearance.probe[0].name: 'a/b' is not a plain name" in err
