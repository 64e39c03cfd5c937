"""What the ``simulate`` commands print: a line before the work and one with what was written."""

from __future__ import annotations

import sys
import time
from pathlib import Path


def announce(what: str, duration_s: float, rate_hz: float, out: Path) -> float:
    """The line before simulating; the start time, for :func:`written`."""
    print(f"simulate {what}: {duration_s:g} s at {rate_hz:g} Hz into {out}", file=sys.stderr, flush=True)
    return time.perf_counter()


def written(out: Path, t0: float) -> None:
    """The line after: the recording, its length and size, and how long it took."""
    from ..mcap_source import McapSource

    if not out.is_file():   # /dev/null
        print(f"{out}: written ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        return
    src = McapSource(out)
    print(f"{out}: {src.duration_s:.3f} s of recording, {len(src.available)} channels, "
          f"{out.stat().st_size / 1e6:.1f} MB ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
