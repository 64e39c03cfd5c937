"""Types of the command-line options: numbers that are finite and in range, or a one-line error.

Each is an ``argparse`` type (``type=seconds``): ``nan``, ``inf`` or a value out of range end
with ``rotorscope CMD: error: argument --start: ...`` and exit status 2, before any work.
"""

from __future__ import annotations

import argparse
import math

#: the longest time an option may name, in seconds (about 30 years: larger values are typos, and
#: in nanoseconds they would leave the recording clock's int64)
MAX_SECONDS = 1e9
#: seeds fit a TOML integer (int64), so that a scenario with its seed can be saved
MAX_SEED = 2**63 - 1


def _number(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return x


def finite(text: str) -> float:
    """Any finite number."""
    return _number(text)


def positive(text: str) -> float:
    """A finite number > 0."""
    x = _number(text)
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return x


def non_negative(text: str) -> float:
    """A finite number ≥ 0."""
    x = _number(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {text}")
    return x


def seconds(text: str) -> float:
    """A time in seconds: finite, ≥ 0 and at most :data:`MAX_SECONDS`."""
    x = non_negative(text)
    if x > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_SECONDS:g} s, got {text}")
    return x


def duration(text: str) -> float:
    """A length of time in seconds: > 0 and at most :data:`MAX_SECONDS`."""
    x = seconds(text)
    if x == 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return x


def integer(text: str, lo: int, hi: int) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not lo <= n <= hi:
        raise argparse.ArgumentTypeError(f"must be in {lo}..{hi}, got {text}")
    return n


def seed(text: str) -> int:
    """A random seed: 0 .. :data:`MAX_SEED`."""
    return integer(text, 0, MAX_SEED)


def count(text: str) -> int:
    """A count ≥ 1 (jobs, blades)."""
    return integer(text, 1, MAX_SEED)


__all__ = ["MAX_SECONDS", "MAX_SEED", "count", "duration", "finite", "integer", "non_negative",
           "positive", "seconds", "seed"]
