"""Timing helpers: best-of-N wall time of a callable, and the result rows the table prints."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable


@dataclass
class Row:
    group: str
    name: str
    impl: str            # "rotorscope", "numpy/scipy", "pure Python", ...
    samples: int         # input samples processed per call
    seconds: float       # best wall time per call
    rate_hz: float = 0.0  # total input sample rate of the bench signal (0: no real-time factor)

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.seconds

    @property
    def realtime(self) -> float | None:
        return self.samples_per_s / self.rate_hz if self.rate_hz else None


def best_time(fn: Callable[[], object], *, repeat: int = 3, min_time: float = 0.2) -> float:
    """Best wall time of ``fn()`` over ``repeat`` rounds (each at least ``min_time`` long)."""
    fn()  # warm-up: numba compile / caches
    best = float("inf")
    for _ in range(repeat):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        best = min(best, dt / n)
    return best


def table(rows: list[Row]) -> str:
    """Rows grouped by benchmark, each with its speed ratio to rotorscope's implementation."""
    lines = [f"| {'benchmark':<34} | {'implementation':<14} | {'Msamples/s':>10} | {'x real time':>11} | {'vs ours':>8} |",
             f"|{'-' * 36}|{'-' * 16}|{'-' * 12}|{'-' * 13}|{'-' * 10}|"]
    ours = {(r.group, r.name): r for r in rows if r.impl == "rotorscope"}
    for r in rows:
        ref = ours.get((r.group, r.name))
        ratio = f"{ref.samples_per_s / r.samples_per_s:7.1f}x" if ref and r is not ref else ""
        rt = f"{r.realtime:10.1f}" if r.realtime is not None else ""
        lines.append(f"| {r.group + ': ' + r.name:<34} | {r.impl:<14} | {r.samples_per_s / 1e6:10.2f} | "
                     f"{rt:>11} | {ratio:>8} |")
    return "\n".join(lines)
