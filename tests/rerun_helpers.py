"""Shared by the rerun and follow tests: small stages standing in for the chains, and .rrd readers."""

from __future__ import annotations

import socket
import warnings

import numpy as np
from scipy.signal import butter

from pipeline import Chunk, EventChunk, Stage
from stages.iir import SosFilter
from pipeline.testing import TORQUE_RIG

RIG = TORQUE_RIG + """[torque.tracker]
f_min_hz = 60.0
f_max_hz = 200.0

[[clearance.probe]]
name = "ecs1"
topic = "/ecs1/code"
blades = 12
circuit_gain_codes = 50000.0
ld_over_l0 = 0.0187
"""
TORQUE_ONLY_RIG = RIG.split("[[clearance.probe]]")[0]


class Decimate(Stage):
    """Every ``factor``-th sample on the global grid (index % factor == 0)."""

    def __init__(self, input: str, output: str, factor: int):
        self.inputs, self.outputs, self.factor = (input,), (output,), factor

    def process(self, c: Chunk) -> list[Chunk]:
        first = -(-c.start // self.factor) * self.factor
        x = c.samples[first - c.start::self.factor]
        return [Chunk(self.outputs[0], first // self.factor, c.rate_hz / self.factor, x, c.unit,
                      c.origin_ns)]


class FakePassages(Stage):
    """One 'passage' every ``period`` code samples: blade, revolution, code and clearance columns."""

    def __init__(self, probe: str, topic: str, blades: int, period: int = 100):
        self.inputs, self.outputs = (topic,), (f"/clearance/{probe}/passages",)
        self.blades, self.period = blades, period

    def process(self, c: Chunk) -> list[EventChunk]:
        first = -(-c.start // self.period) * self.period
        idx = np.arange(first, c.stop, self.period, dtype=np.int64)
        k = idx // self.period
        code = c.samples[idx - c.start].astype(np.float64)
        return [EventChunk(self.outputs[0], {
            "index": idx, "blade": (k % self.blades).astype(np.int32),
            "revolution": k // self.blades, "code_blade": code, "code_gap": code + 100.0,
            "delta_code": np.full(len(idx), 100.0), "clearance_mm": 1.0 + 0.01 * (k % self.blades),
        }, c.rate_hz, c.stop, origin_ns=c.origin_ns)]


def fake_stages(chain: str, section):
    """Stand-ins for the torque and clearance chains, named like their documented topics
    (for :func:`pipeline.testing.stand_in_chains`)."""
    if chain == "torque":
        sos = butter(2, 0.1, output="sos")
        return [SosFilter(section.tach_gearbox, "/torque/gearbox/carrier", sos),
                SosFilter(section.tach_turbine, "/torque/turbine/carrier", sos),
                Decimate("/torque/gearbox/carrier", "/torque/speed", 50),
                Decimate("/torque/turbine/carrier", "/torque/tracker/gearbox/nu", 50)]
    return [FakePassages(section.name, section.topic, section.blades)]


def bench_channels(seconds: float = 1.0, tach_hz: float = 50_000.0, code_hz: float = 100_000.0):
    rng = np.random.default_rng(1)
    n, m = int(seconds * tach_hz), int(seconds * code_hz)
    t = np.arange(n) / tach_hz
    return {
        "/tach1/raw": (tach_hz, (np.sin(2 * np.pi * 4000 * t) + 0.1 * rng.standard_normal(n)).astype(np.float32), "V"),
        "/tach2/raw": (tach_hz, (np.sin(2 * np.pi * 4000 * t + 0.3)).astype(np.float32), "V"),
        "/ecs1/code": (code_hz, rng.integers(20_000, 30_000, m).astype(np.int32), "code"),
    }


def _reader(path):
    """A reader of ``path``; files saved by ``rerun --save`` have no footer, which only warns."""
    import rerun.chunk as rc
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rc.RrdReader(str(path))


def rrd_rows(path) -> dict[str, int]:
    """Rows per entity on the ``time`` timeline (static styling rows left out)."""
    reader = _reader(path)
    out: dict[str, int] = {}
    for ch in reader.stream(store=reader.recordings()[0]).to_chunks():
        if not ch.is_static and "time" in ch.timeline_names:
            out[ch.entity_path] = out.get(ch.entity_path, 0) + ch.num_rows
    return out


def rrd_column(path, entity: str, column: str = "Scalars:scalars"):
    """(time ns, values) of one entity."""
    reader = _reader(path)
    ts, vs = [], []
    for ch in reader.stream(store=reader.recordings()[0]).to_chunks():
        if ch.entity_path == entity and not ch.is_static and "time" in ch.timeline_names:
            rb = ch.to_record_batch()
            ts.append(rb.column("time").cast("int64").to_numpy())
            vs.append(np.concatenate([np.asarray(v) for v in rb.column(column).to_pylist()]))
    t, v = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def rrd_blueprint(path) -> tuple[list[str], list[str]]:
    """(container names, view names) of the blueprint sent last (a live sink may send several)."""
    reader = _reader(path)
    stores = reader.blueprints()
    assert stores, f"{path}: no blueprint"
    found = []
    for store in stores:
        containers, views, sent = [], [], 0
        for ch in reader.stream(store=store).to_chunks():
            rb = ch.to_record_batch()
            names = rb.schema.names
            if "log_time" in names:
                sent = max(sent, max(rb.column("log_time").cast("int64").to_pylist()))
            for col, into in (("ContainerBlueprint:display_name", containers),
                              ("ViewBlueprint:display_name", views)):
                if col in names:
                    for v in rb.column(col).to_pylist():
                        into.extend(v if isinstance(v, list) else [v])
        found.append((sent, containers, views))
    _, containers, views = max(found, key=lambda f: f[0])
    return containers, views


def rrd_properties(path) -> dict:
    reader = _reader(path)
    out = {}
    for ch in reader.stream(store=reader.recordings()[0]).to_chunks():
        if ch.entity_path == "/__properties/rotorscope":
            rb = ch.to_record_batch()
            for name in rb.schema.names:
                if not name.startswith("rerun."):
                    v = rb.column(name).to_pylist()[0]
                    out[name] = v[0] if isinstance(v, list) else v
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class HeadlessChromium:
    """Headless Chromium driven over ``--remote-debugging-pipe`` (the DevTools protocol on fds 3/4)."""

    FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--enable-unsafe-swiftshader"]

    def __init__(self, exe: str = "/usr/bin/chromium", size=(1600, 1000)):
        import os
        import subprocess
        import tempfile
        to_chrome, self._w = os.pipe()
        self._r, from_chrome = os.pipe()

        def fds():  # the pipe ends become fds 3 and 4 of the child, as the protocol wants
            a, b = os.dup(to_chrome), os.dup(from_chrome)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.profile = tempfile.mkdtemp(prefix="chromium-")
        self.proc = subprocess.Popen(
            [exe, *self.FLAGS, f"--user-data-dir={self.profile}", "--remote-debugging-pipe",
             f"--window-size={size[0]},{size[1]}", "about:blank"],
            preexec_fn=fds, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_chrome)
        os.close(from_chrome)
        self._id, self._buf = 0, b""
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]

    def call(self, method: str, params=None, session: str | None = None) -> dict:
        import json
        import os
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                data = os.read(self._r, 1 << 20)
                if not data:
                    raise EOFError("chromium closed the DevTools pipe")
                self._buf += data
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def open(self, url: str) -> None:
        self.call("Page.navigate", {"url": url}, self.session)

    def screenshot(self) -> bytes:
        import base64
        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"}, self.session)["data"])

    def close(self) -> None:
        import os
        import shutil
        self.proc.kill()
        self.proc.wait()
        for fd in (self._w, self._r):
            os.close(fd)
        shutil.rmtree(self.profile, ignore_errors=True)
