"""The defaults ``rotorscope replay`` shows in its ``--help``, and its live-playback options.

This module imports nothing heavy (no numpy, numba, mcap or rerun), so that ``--help`` and an
option error answer at once; the modules that use these defaults import them from here.
"""

from __future__ import annotations

#: processing chunk of a watched replay (--realtime, --follow) and of a chain that names none:
#: larger amortises the per-chunk Python work, smaller lowers the latency of live viewing and the
#: memory a chunk takes; results are equal whatever the chunk. An offline replay takes the
#: shortest ``ChainSpec.chunk_ms`` of its chains (:func:`pipeline.replay.default_chunk_ms`).
DEFAULT_CHUNK_MS = 250.0
#: how long to wait for a logger that stopped writing (its file no longer grows) before ending
FOLLOW_TIMEOUT_S = 10.0
#: samples per series per second of recording shown (beyond it, min/max decimated)
DEFAULT_BUDGET = 5_000


def add_live_arguments(p) -> None:
    """``--realtime``, ``--follow`` and ``--follow-timeout`` of ``rotorscope replay``."""
    from .options import duration

    g = p.add_argument_group("live playback")
    g.add_argument("--realtime", action="store_true",
                   help="pace the replay at recording speed (for watching it in rerun)")
    g.add_argument("--follow", action="store_true",
                   help="process a recording that is still being written, waiting for each new "
                        "record; stop at its footer or after --follow-timeout without growth")
    g.add_argument("--follow-timeout", type=duration, default=FOLLOW_TIMEOUT_S, metavar="S",
                   help=f"with --follow: stop after S seconds without growth (default {FOLLOW_TIMEOUT_S:g})")
