"""The rerun sink: every result topic in the .rrd with the right sample count, the blueprint, the
display budget, and the live path into a headless ``rerun --save`` server."""

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import pipeline.chains as chains
from pipeline.blueprint import dashboards
from pipeline.chunk import indices_to_ns
from pipeline.cli import main
from pipeline.decimation import Series, grid_ns
from pipeline.results import load
from pipeline.rerun_viewer import rerun_cli
from pipeline.rig import parse_rig
from pipeline.testing import stand_in_chains, write_recording
from rerun_helpers import (RIG, TORQUE_ONLY_RIG, bench_channels, fake_stages, free_port,
                           rrd_blueprint, rrd_column, rrd_properties, rrd_rows)

pytest.importorskip("rerun")
T0_NS = 1_700_000_000_000_000_000   # a bench clock in Unix time


@pytest.fixture
def recording(tmp_path, monkeypatch):
    monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
    path = tmp_path / "bench.mcap"
    channels = bench_channels()
    channels["/truth/speed"] = (1000.0, np.linspace(600.0, 700.0, 1000), "rad/s")
    write_recording(path, channels, rig_text=RIG, t0_ns=T0_NS)
    return path, channels


def expected_rows(results_path, channels) -> dict[str, int]:
    """Entity rows a budget-free .rrd must hold: each results topic, its events, and the inputs."""
    signals, events = load(results_path)
    want = {t: len(s.samples) for t, s in signals.items() if not t.startswith("/diagnostics")}
    for topic, cols in events.items():
        n = len(cols["t_ns"])
        for name in ("code_blade", "code_gap", "delta_code"):
            if name in cols:
                want[f"{topic}/{name}"] = n
    want.update({t: len(x) for t, (_, x, _) in channels.items()})
    return want, events


def test_rrd_holds_every_result_topic_and_the_blueprint(recording, tmp_path):
    path, channels = recording
    out, rrd = tmp_path / "res.mcap", tmp_path / "view.rrd"
    assert main(["replay", str(path), "--out", str(out), "--rerun", str(rrd),
                 "--rerun-budget", "0", "--quiet"]) == 0
    rows = rrd_rows(rrd)
    want, events = expected_rows(out, channels)
    assert len(want) >= 10 and "/truth/speed" in want          # the truth is shown, too ...
    assert "/truth/speed" not in load(out)[0]                   # ... but not written as a result
    for entity, n in want.items():
        assert rows.get(entity) == n, f"{entity}: {rows.get(entity)} rows in the .rrd, {n} in the results"
    # clearance: one series per blade, together every passage; values and times exact
    cols = events["/clearance/ecs1/passages"]
    blades = sorted(e for e in rows if e.startswith("/clearance/ecs1/clearance/blade_"))
    assert blades == [f"/clearance/ecs1/clearance/blade_{b:02d}" for b in range(12)]
    assert sum(rows[b] for b in blades) == len(cols["t_ns"])
    t, v = rrd_column(rrd, "/clearance/ecs1/clearance/blade_07")
    m = cols["blade"] == 7
    assert np.array_equal(t, cols["t_ns"][m] - T0_NS)   # the timeline: ns since the recording origin
    assert np.allclose(v, cols["clearance_mm"][m])
    assert rows["/clearance/ecs1/clearance_map"] >= 1
    # sample times come from the integer index: speed at 1 kHz is exactly k ms
    t, v = rrd_column(rrd, "/torque/speed")
    assert np.array_equal(t, indices_to_ns(0, np.arange(1000), 1000.0))
    containers, views = rrd_blueprint(rrd)
    assert {"Torque", "Torque signals", "Clearance ecs1"} <= set(containers)
    assert {"Speed (rad/s)", "Tracker ν, line frequency vs search range (Hz)", "Clearance per blade (mm)",
            "Raw code with detected blade and gap extremes",
            "Clearance map: blade × revolution (mm)"} <= set(views)
    props = rrd_properties(rrd)
    assert props["rig"] == RIG and props["source"] == str(path) and props["version"]


def test_torque_only_rig_shows_only_torque(tmp_path, monkeypatch):
    monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
    path, rrd = tmp_path / "t.mcap", tmp_path / "t.rrd"
    ch = bench_channels(0.3)
    del ch["/ecs1/code"]
    write_recording(path, ch, rig_text=TORQUE_ONLY_RIG)
    assert main(["replay", str(path), "--out", str(tmp_path / "r.mcap"), "--rerun", str(rrd), "--quiet"]) == 0
    containers, _ = rrd_blueprint(rrd)
    assert "Torque" in containers and not any(c.startswith("Clearance") for c in containers)


def test_dashboards_follow_the_entities():
    shown = chains.displays(parse_rig(RIG, "rig"))
    tabs = dashboards({"/torque/speed", "/torque/torque", "/torque/valid", "/truth/torque"}, shown)
    assert [t.name for t in tabs] == ["Torque"]
    views = {v.name: v.entities for v in tabs[0].views}
    assert views == {"Speed (rad/s)": ("/torque/speed",),
                     "Torque (N·m)": ("/torque/torque", "/truth/torque"),
                     "Validity (bitmask) and tracker lock": ("/torque/valid",)}
    tabs = dashboards({"/clearance/ecs1/clearance/blade_00", "/ecs1/code", "/torque/new_thing"}, shown)
    assert [t.name for t in tabs] == ["Clearance ecs1", "Other"]
    assert tabs[1].views[0].entities == ("/torque/new_thing",)   # nothing renamed gets lost


def test_a_third_chain_brings_its_own_display(tmp_path, monkeypatch):
    """A chain's display is all the sink and the layout know of it: no edit of pipeline/."""
    import dataclasses

    from pipeline import Chunk
    from pipeline.display import ChainDisplay, Guide, tab
    from pipeline.rerun_sink import RerunSink
    from pipeline.rerun_viewer import RerunTargets, open_recording
    vibration = ChainDisplay(
        tabs=lambda entities, sections, known: [t for t in [tab(
            "Vibration", entities, [("Casing level (g)", ["/vib/level", "/vib/limit"], "series")], known)] if t],
        colours={"level": (1, 2, 3)}, steps=frozenset({"level"}), label_prefixes=("/vib/",),
        scope="/vib/", guides=lambda sections: [Guide("/vib/limit", "limit", (9, 9, 9), 4.0)])
    real = chains.registered()
    third = dataclasses.replace(real[0], name="vibration", table="vibration", display=vibration)
    monkeypatch.setattr(chains, "registered", lambda: (*real, third))
    rec, _ = open_recording(RerunTargets(save=tmp_path / "v.rrd"))
    sink = RerunSink(rec)
    sink.write(Chunk("/vib/level", 0, 100.0, np.arange(200.0)))
    sink.close()
    rows = rrd_rows(tmp_path / "v.rrd")
    assert rows["/vib/level"] == 200 and rows["/vib/limit"] == 2       # the guide over the span
    t, v = rrd_column(tmp_path / "v.rrd", "/vib/limit")
    assert t.tolist() == [0, 1_990_000_000] and v.tolist() == [4.0, 4.0]
    containers, views = rrd_blueprint(tmp_path / "v.rrd")
    assert "Vibration" in containers and "Casing level (g)" in views and "Other" not in containers
    assert sink.style.label("/vib/level") == "level" and sink.style.colour("/vib/level") == (1, 2, 3)


def test_minmax_keeps_extremes_in_time_order():
    vals = np.array([3.0, 9.0, -1.0, 4.0, np.nan, np.nan, 5.0, 2.0, 2.0, 7.0])
    events = np.array([0, 1, 2, 3, 4, 5, 8, 9, 10, 11])          # buckets of 4: 0 0 0 0 1 1 2 2 2 2
    s = Series("/e", 1e9, 4)
    s.add_events(events, vals)
    idx, val = s.take(False)                                      # the last bucket may still grow
    assert idx.tolist() == [1, 2, 4] and np.array_equal(val, [9.0, -1.0, np.nan], equal_nan=True)
    idx, val = s.take(True)
    assert idx.tolist() == [9, 11] and val.tolist() == [2.0, 7.0]
    s = Series("/r", 1000.0, 8)                                  # runs 0-2 and 6-8: a gap
    s.add_run(0, vals[:3])
    s.add_run(6, vals[3:6])
    idx, val = s.take(True)
    assert idx.tolist() == [1, 2, 8] and np.array_equal(val, [9.0, -1.0, np.nan], equal_nan=True)


def test_budget_decimation_is_chunking_invariant_and_keeps_extremes():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(200_003)
    x[123_457] = 50.0
    rate, budget = 100_000.0, 1000.0

    def run(cuts, flushes):
        s = Series("/x", rate, int(np.ceil(2 * rate / budget)))
        out_i, out_v = [], []
        edges = [0, *cuts, len(x)]
        for k, (a, b) in enumerate(zip(edges, edges[1:])):
            s.add_run(a, x[a:b])
            if k in flushes:
                i, v = s.take(False)
                out_i.append(i), out_v.append(v)
        i, v = s.take(True)
        return np.concatenate(out_i + [i]), np.concatenate(out_v + [v])

    whole = run([], set())
    for _ in range(3):
        cuts = sorted(rng.integers(0, len(x), 30).tolist())
        got = run(cuts, set(rng.integers(0, 31, 12).tolist()))
        assert np.array_equal(got[0], whole[0]) and np.array_equal(got[1], whole[1])
    idx, val = whole
    assert len(idx) <= budget * len(x) / rate + 2
    assert np.all(np.diff(idx) > 0)
    b = int(np.ceil(2 * rate / budget))
    buckets = x[: len(x) // b * b].reshape(-1, b)
    assert np.array_equal(np.sort(val[: 2 * len(buckets)][::2].tolist() + val[: 2 * len(buckets)][1::2].tolist()),
                          np.sort(np.concatenate([buckets.min(1), buckets.max(1)])))
    assert 50.0 in val
    # the same for irregular samples (events, e.g. blade passages), cut anywhere
    t = np.cumsum(rng.integers(1, 20, len(x)))
    ev = []
    for cuts in ([], sorted(rng.integers(0, len(x), 40).tolist())):
        s = Series("/e", 1e9, 500)
        parts = []
        for a, b in zip([0, *cuts], [*cuts, len(x)]):
            s.add_events(t[a:b], x[a:b])
            parts.append(s.take(False))
        parts.append(s.take(True))
        ev.append((np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])))
    assert np.array_equal(ev[0][0], ev[1][0]) and np.array_equal(ev[0][1], ev[1][1])
    assert len(np.unique(ev[0][0] // 500)) == len(np.unique(t // 500))   # every bucket shows


def test_grid_ns_is_indices_to_ns():
    idx = np.array([0, 1, 99_999, 100_000, 10**12 + 7], np.int64)
    for rate in (1000.0, 100_000.0, 3000.0, 1e9, 12_345.6):
        assert np.array_equal(grid_ns(idx, rate), indices_to_ns(0, idx, rate)), rate


def test_budget_limits_high_rate_series_in_the_rrd(recording, tmp_path):
    path, channels = recording
    rrd = tmp_path / "b.rrd"
    assert main(["replay", str(path), "--out", str(tmp_path / "r.mcap"), "--rerun", str(rrd),
                 "--rerun-budget", "2000", "--quiet"]) == 0
    rows = rrd_rows(rrd)
    assert rows["/torque/speed"] == 1000                      # 1 kHz: under the budget, all kept
    assert 1900 <= rows["/tach1/raw"] <= 2000                 # 50 kHz, 1 s -> 2000 per second
    t, v = rrd_column(rrd, "/tach1/raw")
    raw = channels["/tach1/raw"][1]
    assert v.max() == raw.max() and v.min() == raw.min()


def test_spawn_without_display_is_a_clear_error(recording, tmp_path, monkeypatch, capsys):
    path, _ = recording
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(path), "--out", str(tmp_path / "r.mcap"), "--rerun-spawn", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--rerun-spawn needs a display" in err and "Traceback" not in err


def test_connect_to_nothing_is_a_clear_error(recording, tmp_path, capsys):
    path, _ = recording
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    assert main(["replay", str(path), "--out", str(tmp_path / "r.mcap"), "--rerun-connect", url, "--quiet"]) == 2
    assert "no rerun viewer listens" in capsys.readouterr().err


def _wait_port(port, proc, timeout=20.0):
    import socket
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.1)
    raise AssertionError("rerun server did not start")


def test_live_path_into_headless_rerun_save(recording, tmp_path):
    path, channels = recording
    port, saved, out = free_port(), tmp_path / "live.rrd", tmp_path / "r.mcap"
    server = subprocess.Popen([*rerun_cli(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(saved)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True)
    try:
        _wait_port(port, server)
        assert main(["replay", str(path), "--out", str(out), "--rerun-budget", "0", "--quiet",
                     "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"]) == 0
        size, still = -1, 0
        while still < 5:                         # the server writes what it got: until the file rests
            time.sleep(0.2)
            now = saved.stat().st_size if saved.exists() else -1
            still, size = (still + 1, size) if now == size else (0, now)
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    rows = rrd_rows(saved)
    want, _ = expected_rows(out, channels)
    for entity, n in want.items():
        assert rows.get(entity) == n, entity
    containers, _ = rrd_blueprint(saved)
    assert "Torque" in containers and "Clearance ecs1" in containers


def _listeners(port: int) -> set[str]:
    """Local addresses listening on ``port`` (IPv4, from /proc/net/tcp)."""
    out = set()
    with open("/proc/net/tcp") as f:
        for line in f.readlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if int(p, 16) == port and state == "0A":
                out.add(".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def test_serve_binds_to_localhost_and_stops_at_ctrl_c(recording, tmp_path):
    import os
    import sys
    import urllib.request
    path, _ = recording
    grpc, web = free_port(), free_port()
    launcher = ("import sys, pipeline.chains as c, pipeline.testing as t, rerun_helpers as h; "
                "c.registered = t.stand_in_chains(h.fake_stages); "
                "from pipeline.cli import main; sys.exit(main(sys.argv[1:]))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", launcher, "replay", str(path), "--out", str(tmp_path / "r.mcap"),
                             "--quiet", "--rerun-serve", "--rerun-port", str(grpc), "--rerun-web-port", str(web)],
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            lines.append(line)
            if "serving at" in line or not line:
                break
        assert "serving at" in lines[-1], "".join(lines)
        assert _listeners(grpc) == {"127.0.0.1"} and _listeners(web) == {"127.0.0.1"}
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
        assert not _listeners(grpc) and not _listeners(web)     # the server went with it
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_rows_sharing_an_instant_are_a_table_not_decimated(tmp_path):
    from pipeline import EventChunk
    from pipeline.rerun_sink import RerunSink
    from pipeline.rerun_viewer import RerunTargets, open_recording
    rec, _ = open_recording(RerunTargets(save=tmp_path / "t.rrd"))
    sink = RerunSink(rec, budget=10)
    blocks, blades = 50, 12
    t = np.repeat(np.arange(blocks, dtype=np.int64) * 1_000_000, blades)    # all blades at once
    sink.write(EventChunk("/clearance/p1/blade_mean", {
        "index": t, "blade": np.tile(np.arange(blades), blocks), "clearance_mm": np.random.rand(len(t)),
        "revolution": np.repeat(np.arange(blocks), blades)}, 1e9, int(t[-1]) + 1))
    n = 100_000                                          # a passages-rate series is decimated
    sink.write(EventChunk("/clearance/p1/gap_extremes", {
        "index": np.arange(n, dtype=np.int64) * 10_000, "code_gap": np.random.rand(n)}, 1e9, n * 10_000))
    sink.close()
    rows = rrd_rows(tmp_path / "t.rrd")
    assert rows["/clearance/p1/blade_mean/clearance_mm"] == blocks * blades
    assert rows["/clearance/p1/gap_extremes/code_gap"] <= 10 + 2


def test_problems_of_the_recording_show_as_a_diagnostics_log(tmp_path, monkeypatch):
    monkeypatch.setattr(chains, "registered", stand_in_chains(fake_stages))
    path, rrd = tmp_path / "gap.mcap", tmp_path / "gap.rrd"
    ch = bench_channels(0.3)
    write_recording(path, ch, rig_text=RIG, drop={"/tach1/raw": {5}, "/tach2/raw": {5}})
    assert main(["replay", str(path), "--out", str(tmp_path / "r.mcap"), "--rerun", str(rrd), "--quiet"]) == 0
    rows = rrd_rows(rrd)
    assert rows.get("/diagnostics", 0) >= 1
    containers, views = rrd_blueprint(rrd)
    assert "Diagnostics" in containers and "Problems found in the recording" in views


SHIPPED = Path(__file__).parent.parent / "recordings"


@pytest.mark.parametrize("name, chain", [("torque_demo", "stages.torque.chain"),
                                         ("clearance_demo", "stages.clearance.chain")])
def test_real_chains_every_result_topic_in_the_rrd(tmp_path, name, chain):
    import importlib.util
    recording = SHIPPED / f"{name}.mcap"
    if not recording.exists() or importlib.util.find_spec(chain) is None:
        pytest.skip(f"no {recording.name} or no {chain}")
    out, rrd = tmp_path / "r.mcap", tmp_path / "r.rrd"
    assert main(["replay", str(recording), "--out", str(out), "--rerun", str(rrd), "--rerun-budget", "0",
                 "--end", "0.5", "--quiet"]) == 0
    rows = rrd_rows(rrd)
    signals, events = load(out)
    assert signals or events
    for topic, s in signals.items():
        assert rows.get(topic) == len(s.samples), topic
    for topic, cols in events.items():
        n = len(cols["t_ns"])
        if topic.endswith("/passages"):
            base = topic[: -len("/passages")]
            assert sum(v for e, v in rows.items() if e.startswith(f"{base}/clearance/blade_")) \
                == int((cols["blade"] >= 0).sum()), topic
        for col in ("code_blade", "code_gap", "delta_code"):
            if col in cols:
                assert rows.get(f"{topic}/{col}") == n, f"{topic}/{col}"
    containers, _ = rrd_blueprint(rrd)
    assert ("Torque" if name.startswith("torque") else "Clearance ecs1") in containers
