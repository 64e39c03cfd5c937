"""Columns for ``send_columns`` built straight from numpy, without the SDK's per-row conversions.

``rr.TimeColumn`` copies a duration array and checks it for NaT; ``rr.Scalars.columns`` builds
its unit partition from a float array of ones. Both cost more than rerun's own handling of
the rows (15 ns a row of 35 on a replay's batches). :class:`NsColumn` is a ``TimeColumnLike``
(the SDK's protocol for an index column) over an int64 array of nanoseconds, shared without a
copy; :class:`ScalarColumns` gives the ``Scalars`` component column of a float64 array with
cached unit offsets.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa


class NsColumn:
    """A duration timeline ``name`` of int64 nanoseconds ``ns`` (kept, not copied)."""

    def __init__(self, name: str, ns: np.ndarray):
        self.name, self.ns = name, np.ascontiguousarray(ns, np.int64)

    def timeline_name(self) -> str:
        return self.name

    def as_arrow_array(self) -> pa.Array:
        return pa.Array.from_buffers(pa.duration("ns"), len(self.ns), [None, pa.py_buffer(self.ns)])


class ScalarColumns:
    """``rr.Scalars`` columns, one scalar a row, for float64 arrays (``rr``: the SDK)."""

    def __init__(self, rr):
        self.rr = rr
        self.descriptor = rr.Scalars.descriptor_scalars()
        self._offsets = np.arange(1, dtype=np.int32)

    def __call__(self, values: np.ndarray) -> list:
        values = np.ascontiguousarray(values, np.float64)
        n = len(values)
        if len(self._offsets) <= n:   # grown by doubling: one array for every batch
            self._offsets = np.arange(max(n + 1, 2 * len(self._offsets)), dtype=np.int32)
        batch = self.rr.components.ScalarBatch(values)
        return [self.rr.ComponentColumn(self.descriptor, batch, offsets=self._offsets[: n + 1])]


__all__ = ["NsColumn", "ScalarColumns"]
