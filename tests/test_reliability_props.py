"""Property-based: the codec round-trips or raises CodecError; the rig parser raises only RigError."""

import copy

import numpy as np
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.codec import CodecError, decode_passages, decode_samples, encode_samples
from pipeline.rig import RigError, parse_rig

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

GOOD = {
    "torque": {"tach_gearbox": "/tach1/raw", "tach_turbine": "/tach2/raw", "teeth": 40,
               "phase_offset_rad": 0.5, "inertia_turbine": 1.8,
               "inertia_propellers": [150.0, 140.0], "gear_ratios": [5.5, 5.5],
               "tracker": {"f_min_hz": 60.0, "f_max_hz": 200.0, "f_init_hz": 110.0}},
    "clearance": {"probe": [{"name": "ecs1", "topic": "/ecs1/code", "blades": 60,
                             "circuit_gain_codes": 50000.0, "ld_over_l0": 0.0187,
                             "calibration": {"clearance_mm": [0.3, 0.6, 1.0],
                                             "code_blade": [100.0, 300.0, 500.0],
                                             "code_gap": [1000.0, 1000.0, 1000.0]}}]},
}
toml_values = st.recursive(
    st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=8), st.booleans()),
    lambda kids: st.one_of(st.lists(kids, max_size=4),
                           st.dictionaries(st.text(min_size=1, max_size=6), kids, max_size=4)),
    max_leaves=12)


def paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from paths(v, prefix + (k,))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                if isinstance(x, dict):
                    yield from paths(x, prefix + (k, i))


ALL_PATHS = list(paths(GOOD))


def parse_only_rig_errors(text):
    try:
        parse_rig(text, "r.toml")
    except RigError as e:
        assert str(e).startswith("r.toml: ") and "\n" not in str(e).strip()


@FAST
@given(st.lists(st.tuples(st.sampled_from(ALL_PATHS), st.one_of(st.none(), toml_values)), max_size=4))
def test_rig_mutations_raise_only_rig_error(mutations):
    doc = copy.deepcopy(GOOD)
    for path, value in mutations:
        node = doc
        for k in path[:-1]:
            ok = (k in node) if isinstance(node, dict) else isinstance(k, int) and k < len(node)
            node = node[k] if ok else None
            if not isinstance(node, (dict, list)):
                break
        if isinstance(node, dict):
            if value is None:
                node.pop(path[-1], None)
            else:
                node[path[-1]] = value
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable in TOML
    parse_only_rig_errors(text)


@FAST
@given(st.dictionaries(st.text(min_size=1, max_size=8), toml_values, max_size=5))
def test_random_toml_documents_raise_only_rig_error(doc):
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return
    parse_only_rig_errors(text)


@FAST
@given(st.text(max_size=300))
def test_random_text_raises_only_rig_error(text):
    parse_only_rig_errors(text)


@FAST
@given(st.binary(max_size=400))
def test_random_bytes_decode_or_raise_codec_error(data):
    for decode in (decode_samples, decode_passages):
        try:
            decode(data)
        except CodecError:
            pass


@FAST
@given(st.integers(-2**62, 2**62), st.floats(1e-3, 1e9), st.text(max_size=5),
       st.sampled_from(["<f8", "<f4", "<i4"]), st.integers(0, 50), st.data())
def test_samples_round_trip_and_mutations_never_crash(t0, rate, unit, dtype, n, data):
    x = np.arange(n).astype(dtype)
    blob = encode_samples(t0, rate, unit, x)
    s = decode_samples(blob)
    assert (s.t0_ns, s.rate_hz, s.unit) == (t0, rate, unit) and np.array_equal(s.samples, x)
    if blob:
        k = data.draw(st.integers(0, len(blob) - 1))
        bad = bytearray(blob)
        bad[k] ^= data.draw(st.integers(1, 255))
        for cut in (bytes(bad), blob[:k]):
            try:
                decode_samples(cut)
            except CodecError:
                pass
