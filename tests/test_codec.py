"""The fast numpy codec against the protobuf runtime, both directions."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from pipeline.codec import (CodecError, decode_passages, decode_samples, encode_passages, encode_sample_parts,
                           encode_samples)
from pipeline.proto import PASSAGE_FIELDS, BladePassagesMsg, SampleChunkMsg

FIELD = {np.dtype("<f8"): "samples_f64", np.dtype("<f4"): "samples_f32", np.dtype("<i4"): "samples_i32"}

sample_arrays = st.one_of(
    hnp.arrays(np.float64, st.integers(0, 300)),
    hnp.arrays(np.float32, st.integers(0, 300)),
    hnp.arrays(np.int32, st.integers(0, 300)),
)


def runtime_bytes(t0, rate, unit, x):
    m = SampleChunkMsg(t0_ns=t0, rate_hz=rate, unit=unit)
    getattr(m, FIELD[x.dtype]).extend(x.tolist())
    return m.SerializeToString()


@settings(max_examples=200, deadline=None)
@given(t0=st.integers(-2**63, 2**63 - 1), rate=st.floats(1e-3, 1e9), unit=st.text(max_size=8),
       x=sample_arrays)
def test_samples_match_runtime(t0, rate, unit, x):
    data = encode_samples(t0, rate, unit, x)
    assert data == runtime_bytes(t0, rate, unit, x)
    d = decode_samples(data)
    assert (d.t0_ns, d.rate_hz, d.unit) == (t0, rate, unit)
    if len(x):
        assert d.samples.dtype == x.dtype
    assert np.array_equal(d.samples, x, equal_nan=x.dtype.kind == "f")


@settings(max_examples=200, deadline=None)
@given(t0=st.integers(-2**63, 2**63 - 1) | st.just(0), rate=st.floats(1e-3, 1e9) | st.just(0.0),
       unit=st.text(max_size=8), x=sample_arrays, cuts=st.lists(st.integers(0, 300), max_size=4),
       step=st.sampled_from([1, 2]), swap=st.booleans())
def test_sample_parts_match_runtime(t0, rate, unit, x, cuts, step, swap):
    """The sink's path: a message of several parts (views, strided or big-endian too) is the
    runtime's serialization of their concatenation, header defaults omitted as the runtime does."""
    if swap:  # big-endian parts: written little-endian, as encode_samples writes them
        x = x.astype(x.dtype.newbyteorder(">"))
    parts = [p[::step] for p in np.split(x, sorted(c for c in cuts if c <= len(x)))]
    whole = np.concatenate(parts).astype(x.dtype.newbyteorder("<"))
    data = encode_sample_parts(t0, rate, unit, parts)
    assert data == runtime_bytes(t0, rate, unit, whole) == encode_samples(t0, rate, unit, whole)
    d = decode_samples(data)
    assert (d.t0_ns, d.rate_hz, d.unit) == (t0, rate, unit)
    assert np.array_equal(d.samples, whole, equal_nan=x.dtype.kind == "f")


def test_unpacked_and_split_fields_decode_like_runtime():
    # an unpacked repeated double (wire type 1, one tag per value), as an old writer may send
    data = b"\x08\x05" + b"".join(b"\x21" + np.float64(v).tobytes() for v in (1.5, -2.0))
    d = decode_samples(data)
    assert d.t0_ns == 5 and d.samples.tolist() == [1.5, -2.0]
    # a packed field split in two runs concatenates
    part = np.arange(3, dtype="<f4").tobytes()
    d = decode_samples(b"\x2a\x0c" + part + b"\x2a\x0c" + part)
    assert d.samples.tolist() == [0, 1, 2, 0, 1, 2]


def test_two_sample_fields_are_an_error():
    f64 = np.ones(2).tobytes()
    f32 = np.ones(2, "<f4").tobytes()
    with pytest.raises(CodecError):
        decode_samples(b"\x22\x10" + f64 + b"\x2a\x08" + f32)
    with pytest.raises(CodecError):
        decode_samples(b"\x22\x10" + f64[:5])


passage_columns = st.integers(0, 50).flatmap(lambda n: st.fixed_dictionaries({
    "t_ns": hnp.arrays(np.int64, n), "blade": hnp.arrays(np.int32, n),
    "revolution": hnp.arrays(np.int64, n), "code_blade": hnp.arrays(np.float64, n),
    "code_gap": hnp.arrays(np.float64, n), "delta_code": hnp.arrays(np.float64, n),
    "clearance_mm": hnp.arrays(np.float64, n), "flags": hnp.arrays(np.uint32, n)}))


@settings(max_examples=100, deadline=None)
@given(cols=passage_columns)
def test_passages_match_runtime(cols):
    data = encode_passages(cols)
    m = BladePassagesMsg(**{k: v.tolist() for k, v in cols.items()})
    assert data == m.SerializeToString()
    back = decode_passages(data)
    for name in PASSAGE_FIELDS:
        got = back.get(name, np.empty(0))
        assert np.array_equal(got, cols[name], equal_nan=True), name


def test_flags_are_field_8_and_older_messages_still_decode():
    """BladePassages.flags = 8 (uint32, packed varints) is an addition: a message of the fields
    1-7 only (an older writer) decodes as before, without a flags column, in both codecs."""
    cols = {"t_ns": np.array([5, 6], np.int64), "clearance_mm": np.array([0.9, 1.1]),
            "flags": np.array([0, 2**31 + 512], np.uint32)}
    m = BladePassagesMsg(**{k: v.tolist() for k, v in cols.items()})
    assert encode_passages(cols) == m.SerializeToString()
    assert BladePassagesMsg.DESCRIPTOR.fields_by_name["flags"].number == 8
    back = decode_passages(m.SerializeToString())
    assert back["flags"].dtype == np.uint32 and back["flags"].tolist() == cols["flags"].tolist()
    old = BladePassagesMsg(t_ns=[5], clearance_mm=[0.9]).SerializeToString()
    assert set(decode_passages(old)) == {"t_ns", "clearance_mm"}


def test_the_kept_descriptor_is_the_one_protobuf_builds():
    """pipeline.proto keeps the FileDescriptorSet as bytes (no protobuf import at start-up): the
    same bytes as protobuf serializes from the message definitions."""
    from pipeline.proto import FILE_DESCRIPTOR_SET
    from pipeline.proto.runtime import FILE_DESCRIPTOR_SET as built
    assert FILE_DESCRIPTOR_SET == built
