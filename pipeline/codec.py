"""Fast numpy codec for the contract's messages.

A packed repeated field's payload is the raw little-endian array, so a ``SampleChunk`` is a few
header bytes around one ``ndarray.tobytes()`` and decodes with one ``np.frombuffer``. Anything
unusual on the wire (unpacked repeated fields, several sample fields) falls back to, or is checked
against, the protobuf runtime; the tests cross-check both directions against it.
"""

from __future__ import annotations

import struct
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from . import _numba_cache  # noqa: F401  (before numba)
from numba import njit

from . import proto
from .proto import PASSAGE_FIELDS


class CodecError(ValueError):
    """A message that is not a valid SampleChunk / BladePassages."""


class Samples(NamedTuple):
    t0_ns: int
    rate_hz: float
    unit: str
    samples: np.ndarray


_SAMPLE_FIELD = {4: np.dtype("<f8"), 5: np.dtype("<f4"), 6: np.dtype("<i4")}
_FIELD_OF_DTYPE = {np.dtype("<f8"): 4, np.dtype("<f4"): 5, np.dtype("<i4"): 6}


def _varint(v: int) -> bytes:
    v &= (1 << 64) - 1
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _read_varint(buf, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(buf):
            raise CodecError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise CodecError("varint too long")


def _signed64(v: int) -> int:
    return v - (1 << 64) if v >= 1 << 63 else v


def _header(t0_ns: int, rate_hz: float, unit: str, field: int, n_bytes: int) -> bytes:
    """A SampleChunk up to its samples' payload of ``n_bytes`` in ``field`` (none if 0)."""
    head = b"\x08" + _varint(int(t0_ns)) if t0_ns else b""
    tail = bytes([field << 3 | 2]) + _varint(n_bytes) if n_bytes else b""
    return head + _rate_and_unit(rate_hz, unit) + tail


@lru_cache(maxsize=1024)
def _rate_and_unit(rate_hz: float, unit: str) -> bytes:
    """Fields 2 and 3 of a SampleChunk, the same for every message of a topic."""
    parts = []
    if rate_hz:
        parts.append(b"\x11" + struct.pack("<d", rate_hz))
    if unit:
        u = unit.encode()
        parts.append(b"\x1a" + _varint(len(u)) + u)
    return b"".join(parts)


def encode_samples(t0_ns: int, rate_hz: float, unit: str, samples: np.ndarray) -> bytes:
    """Serialize a SampleChunk; f64, f32 and i32 arrays go to their own field."""
    return encode_sample_parts(t0_ns, rate_hz, unit, [samples])


def encode_sample_parts(t0_ns: int, rate_hz: float, unit: str, parts: list[np.ndarray]) -> bytes:
    """:func:`encode_samples` of the concatenation of ``parts`` (a non-empty list of arrays of
    one dtype), the samples copied once, straight into the message."""
    field = _FIELD_OF_DTYPE.get(parts[0].dtype)  # little-endian f64, f32 or i32 as they are
    if field is None:
        dt = parts[0].dtype
        dt = dt.newbyteorder("<") if dt.byteorder == ">" else dt
        field = _FIELD_OF_DTYPE.get(np.dtype(dt), 4)
        parts = [np.concatenate(parts).astype(_SAMPLE_FIELD[field])]
    parts = [np.ascontiguousarray(p) for p in parts]
    return b"".join([_header(t0_ns, rate_hz, unit, field, sum(p.nbytes for p in parts)), *parts])


def decode_samples(data: bytes) -> Samples:
    """Parse a SampleChunk (zero-copy for the samples)."""
    mv = memoryview(data)
    pos, n = 0, len(data)
    t0 = 0
    rate = 0.0
    unit = ""
    found: dict[int, list[np.ndarray]] = {}
    try:
        while pos < n:
            key, pos = _read_varint(mv, pos)
            field, wire = key >> 3, key & 7
            if wire == 0:
                v, pos = _read_varint(mv, pos)
                if field == 1:
                    t0 = _signed64(v)
            elif wire == 1:
                if pos + 8 > n:
                    raise CodecError("truncated fixed64")
                if field == 2:
                    rate = struct.unpack_from("<d", mv, pos)[0]
                elif field in _SAMPLE_FIELD:
                    return _decode_samples_runtime(data)
                pos += 8
            elif wire == 2:
                length, pos = _read_varint(mv, pos)
                if pos + length > n:
                    raise CodecError("truncated field")
                if field == 3:
                    unit = bytes(mv[pos:pos + length]).decode()
                elif field in _SAMPLE_FIELD:
                    dt = _SAMPLE_FIELD[field]
                    if length % dt.itemsize:
                        raise CodecError(f"packed field {field} has {length} bytes")
                    found.setdefault(field, []).append(
                        np.frombuffer(data, dtype=dt, count=length // dt.itemsize, offset=pos))
                pos += length
            elif wire == 5:
                if field in _SAMPLE_FIELD:
                    return _decode_samples_runtime(data)
                pos += 4
            else:
                raise CodecError(f"unsupported wire type {wire}")
    except UnicodeDecodeError as e:
        raise CodecError(f"unit is not UTF-8: {e}") from None
    found = {f: v for f, v in found.items() if sum(len(a) for a in v)}
    if len(found) > 1:
        raise CodecError(f"more than one sample field is set ({sorted(found)})")
    if not found:
        return Samples(t0, rate, unit, np.empty(0, dtype="<f8"))
    (arrays,) = found.values()
    samples = arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
    return Samples(t0, rate, unit, samples)


def _decode_samples_runtime(data: bytes) -> Samples:
    m = proto.SampleChunkMsg()   # protobuf, imported at the first message that needs it
    try:
        m.ParseFromString(data)
    except Exception as e:  # protobuf's DecodeError
        raise CodecError(str(e)) from None
    arrays = [(np.asarray(m.samples_f64, "<f8")), np.asarray(m.samples_f32, "<f4"),
              np.asarray(m.samples_i32, "<i4")]
    nonempty = [a for a in arrays if len(a)]
    if len(nonempty) > 1:
        raise CodecError("more than one sample field is set")
    return Samples(m.t0_ns, m.rate_hz, m.unit, nonempty[0] if nonempty else arrays[0])


@njit(cache=True, nogil=True)
def _varints_encode(values):
    out = np.empty(len(values) * 10, dtype=np.uint8)
    k = 0
    for v in values:
        u = np.uint64(v)
        while u >= 0x80:
            out[k] = np.uint8((u & np.uint64(0x7F)) | np.uint64(0x80))
            u >>= np.uint64(7)
            k += 1
        out[k] = np.uint8(u)
        k += 1
    return out[:k]


@njit(cache=True, nogil=True)
def _varints_decode(buf):
    out = np.empty(len(buf), dtype=np.int64)
    n = 0
    u = np.uint64(0)
    shift = np.uint64(0)
    for b in buf:
        u |= np.uint64(b & 0x7F) << shift
        if b & 0x80:
            shift += np.uint64(7)
        else:
            out[n] = np.int64(u)
            n += 1
            u = np.uint64(0)
            shift = np.uint64(0)
    if shift:
        raise ValueError("truncated varint")
    return out[:n]


_VARINT_COLUMNS = {"blade", "revolution", "flags"}


def encode_passages(columns: dict[str, np.ndarray]) -> bytes:
    """Serialize a BladePassages message from its columns (missing columns stay empty)."""
    parts = []
    for number, (name, dt) in enumerate(PASSAGE_FIELDS.items(), start=1):
        col = columns.get(name)
        if col is None or not len(col):
            continue
        if name in _VARINT_COLUMNS:  # int32, int64 (two's complement) and uint32 varints
            payload = _varints_encode(np.asarray(col, dtype=np.int64)).tobytes()
        else:
            payload = np.ascontiguousarray(col, dtype=dt).tobytes()
        parts.append(bytes([number << 3 | 2]) + _varint(len(payload)) + payload)
    return b"".join(parts)


def decode_passages(data: bytes) -> dict[str, np.ndarray]:
    """Parse a BladePassages message into columns (empty columns are absent from the wire)."""
    names = list(PASSAGE_FIELDS)
    chunks: dict[str, list[np.ndarray]] = {}
    mv = memoryview(data)
    pos, n = 0, len(data)
    while pos < n:
        key, pos = _read_varint(mv, pos)
        field, wire = key >> 3, key & 7
        if wire != 2 or not 1 <= field <= len(names):
            return _decode_passages_runtime(data)
        length, pos = _read_varint(mv, pos)
        if pos + length > n:
            raise CodecError("truncated field")
        name = names[field - 1]
        raw = np.frombuffer(data, dtype=np.uint8, count=length, offset=pos)
        if name in _VARINT_COLUMNS:
            try:
                vals = _varints_decode(raw)
            except ValueError:
                raise CodecError(f"truncated varint in {name}") from None
            arr = vals.astype(PASSAGE_FIELDS[name]) if name != "revolution" else vals
        else:
            dt = np.dtype(PASSAGE_FIELDS[name])
            if length % dt.itemsize:
                raise CodecError(f"packed field {name} has {length} bytes")
            arr = raw.view(dt)
        chunks.setdefault(name, []).append(arr)
        pos += length
    return {k: v[0] if len(v) == 1 else np.concatenate(v) for k, v in chunks.items()}


def _decode_passages_runtime(data: bytes) -> dict[str, np.ndarray]:
    m = proto.BladePassagesMsg()
    try:
        m.ParseFromString(data)
    except Exception as e:
        raise CodecError(str(e)) from None
    return {name: np.asarray(getattr(m, name), dtype=dt) for name, dt in PASSAGE_FIELDS.items()
            if len(getattr(m, name))}
