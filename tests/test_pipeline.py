"""Composition: wiring by name, fan-out, aligned multi-input stages, chunk invariance."""

import numpy as np
import pytest
from scipy import signal

from pipeline import Chunk, Pipeline, PipelineError, Stage, collect, run_stage
from pipeline.testing import assert_chunk_invariant, cut
from stages.iir import SosFilter

RATE = 1000.0


def chunk(name, x, start=0):
    return Chunk(name, start, RATE, np.asarray(x, dtype=np.float64), "V")


class Difference(Stage):
    """A two-input stage: a - b."""

    def __init__(self, a, b, out):
        self.inputs, self.outputs = (a, b), (out,)

    def process(self, a, b):
        assert a.start == b.start and len(a) == len(b)
        return [a.derive(a.samples - b.samples, signal=self.outputs[0])]


SOS = signal.butter(4, 0.1, output="sos")


def test_sos_filter_alone_matches_scipy():
    x = np.random.default_rng(1).standard_normal(5000)
    f = SosFilter("/x", "/y", SOS)
    out = run_stage(f, cut(chunk("/x", x), [0, 1, 1, 100, 4999]))
    assert np.allclose(np.concatenate([o.samples for o in out]), signal.sosfilt(SOS, x), atol=1e-12)


def make_graph():
    return [Difference("/low_a", "/low_b", "/diff"),  # listed before its producers on purpose
            SosFilter("/a", "/low_a", SOS), SosFilter("/b", "/low_b", SOS),
            SosFilter("/a", "/low_a2", SOS, dtype=np.float32)]  # fan-out of /a


def test_pipeline_wires_by_name_with_fan_out_and_alignment():
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal(3000), rng.standard_normal(3200)
    pipe = Pipeline(make_graph())
    assert set(pipe.source_signals) == {"/a", "/b"}
    out = collect(pipe.push(chunk("/a", a)) + pipe.push(chunk("/b", b, start=-200)) + pipe.finish())
    la, lb = signal.sosfilt(SOS, a), signal.sosfilt(SOS, b)
    assert np.allclose(out["/diff"], la - lb[200:], atol=1e-12)  # only the common index range
    assert out["/low_a2"].dtype == np.float32


def test_graph_chunk_invariance():
    rng = np.random.default_rng(3)
    inputs = {"/a": chunk("/a", rng.standard_normal(6000)), "/b": chunk("/b", rng.standard_normal(6000))}
    assert_chunk_invariant(make_graph, inputs)


def test_wiring_errors():
    with pytest.raises(PipelineError, match="produced by both"):
        Pipeline([SosFilter("/a", "/y", SOS), SosFilter("/b", "/y", SOS)])
    with pytest.raises(PipelineError, match="cycle"):
        Pipeline([SosFilter("/y", "/z", SOS), SosFilter("/z", "/y", SOS)])


def test_the_plan_resolves_the_rig_against_the_recording_once():
    from pathlib import Path

    from pipeline.graph import source_signals
    from pipeline.plan import plan_replay
    demos = Path(__file__).resolve().parents[1] / "recordings"
    for name, inputs, checked in (("torque_demo", ("/tach1/raw", "/tach2/raw"), ("/tach1/raw", "/tach2/raw")),
                                  ("clearance_demo", ("/ecs1/code", "/opr/raw"), ("/ecs1/code",))):
        plan = plan_replay(demos / f"{name}.mcap")
        assert plan.inputs == inputs and plan.checked == checked and not plan.diagnostics
        assert plan.others and all(t.startswith("/truth/") for t in plan.others)   # the simulator's truth
        assert [c.spec.name for c in plan.chains] == [name.split("_")[0]]
        assert source_signals(plan.stages()) == plan.inputs
        a, b = plan.stages(), plan.stages()
        assert all(x is not y for x, y in zip(a, b))                              # fresh stages per run
        shown = {d.tabs.__module__: sections for d, sections in plan.displays}
        assert set(shown) == {"stages.torque.display", "stages.clearance.display"}
        assert tuple(plan.rig.sections[plan.chains[0].spec.name]) == shown[f"stages.{name.split('_')[0]}.display"]


def test_sinks_see_every_intermediate():
    seen = []

    class Sink:
        def write(self, item):
            seen.append(item.signal)

        def close(self):
            seen.append("closed")

    Pipeline(make_graph(), [Sink()]).run([chunk("/a", np.ones(10)), chunk("/b", np.ones(10))],
                                         raw_to_sinks=True)
    assert {"/a", "/b", "/low_a", "/low_b", "/low_a2", "/diff"} <= set(seen) and seen[-1] == "closed"


def test_a_stage_says_what_it_cannot_measure():
    """Diagnostic items among a stage's outputs go to on_diagnostic, never to the sinks."""
    from pipeline.diagnostics import Diagnostic

    class Says(Stage):
        inputs, outputs = ("/x",), ("/y",)

        def process(self, c):
            out = [c.derive(c.samples * 2, signal="/y")]
            if c.start == 0:
                out.append(Diagnostic("cannot_measure", "/y", 0, "no line yet"))
            return out

    class Sink:
        def __init__(self):
            self.items = []

        def write(self, item):
            self.items.append(item)

        def close(self):
            pass

    said, sink = [], Sink()
    pipe = Pipeline([Says()], [sink], on_diagnostic=said.append)
    produced = pipe.push(Chunk("/x", 0, 10.0, np.ones(4)))
    produced += pipe.push(Chunk("/x", 4, 10.0, np.ones(4)))
    assert [d.kind for d in said] == ["cannot_measure"]
    assert all(isinstance(i, Chunk) for i in produced + sink.items) and len(sink.items) == 2
    quiet = Pipeline([Says()])
    quiet.push(Chunk("/x", 0, 10.0, np.ones(4)))
    assert [d.detail for d in quiet.diagnostics] == ["no line yet"]


class Lag(Stage):
    """``/x`` delayed by ``n`` samples, given out in two pieces per input chunk (as a stage whose
    output grid is not its input's)."""

    def __init__(self, src, out, n):
        self.inputs, self.outputs, self.n = (src,), (out,), n
        self.held = np.zeros(n)

    def process(self, c):
        x = np.concatenate([self.held, c.samples])
        y, self.held = x[:len(c)], x[len(c):]
        h = len(y) // 2
        return [c.derive(y[:h], signal=self.outputs[0]),
                c.derive(y[h:], signal=self.outputs[0], start=c.start + h)]


class Sum(Stage):
    """The sum of its inputs; counts its calls."""

    def __init__(self, inputs, out):
        self.inputs, self.outputs, self.calls = inputs, (out,), 0

    def process(self, *cs):
        assert len({(c.start, len(c)) for c in cs}) == 1
        self.calls += 1
        return [cs[0].derive(sum(c.samples for c in cs), signal=self.outputs[0])]


def lagged_graph():
    return [Sum(("/a", "/l3", "/l50", "/b"), "/sum"), Lag("/a", "/l3", 3), Lag("/b", "/l50", 50)]


def test_a_stage_of_several_inputs_runs_once_per_source_chunk():
    """Its producers lag one another and cut their outputs anywhere: the pipeline still runs it
    once per source chunk, on everything the chunk completed, and the sum is exact."""
    rng = np.random.default_rng(4)
    a, b = rng.standard_normal(5000), rng.standard_normal(5000)
    stages = lagged_graph()
    pipe = Pipeline(stages)
    out = []
    for k in range(0, 5000, 250):
        for name, x in (("/a", a), ("/b", b)):
            calls = stages[0].calls
            out += pipe.push(chunk(name, x[k:k + 250], start=k))
            assert stages[0].calls - calls <= 1
    got = collect(out + pipe.finish())["/sum"]
    lag = lambda x, n: np.concatenate([np.zeros(n), x])[:len(x)]   # noqa: E731
    assert np.array_equal(got, (a + lag(a, 3) + lag(b, 50) + b)[:len(got)])
    assert len(got) == 5000 and stages[0].calls == 20   # the /b chunks release; the /a ones wait


def test_a_stage_of_several_inputs_is_chunk_invariant_with_lagging_producers():
    rng = np.random.default_rng(5)
    inputs = {"/a": chunk("/a", rng.standard_normal(4000)), "/b": chunk("/b", rng.standard_normal(4000))}
    assert_chunk_invariant(lagged_graph, inputs, trials=5)


def test_the_aligner_joins_abutting_pieces_and_splits_at_a_gap():
    from pipeline.graph import Aligner
    al = Aligner(("/a", "/b"))
    for lo, hi in ((0, 100), (100, 250), (300, 400)):   # a gap at 250-300 in /a
        al.add(chunk("/a", np.arange(lo, hi), start=lo))
    al.add(chunk("/b", np.arange(-50, 350), start=-50))
    out = al.release()
    assert [(x.start, len(x), y.start, len(y)) for x, y in out] == [(0, 250, 0, 250), (300, 50, 300, 50)]
    assert all(np.array_equal(x.samples, y.samples) for x, y in out)
    assert [(c.start, len(c)) for c in al.pending["/a"]] == [(350, 50)] and not al.pending["/b"]
