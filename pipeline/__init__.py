"""rotorscope's framework: chunks, the stage protocol, composition, MCAP source and sink.

The names below are imported on first use, so that ``rotorscope`` starts (and handles Ctrl-C)
before numpy and numba are loaded.
"""

import importlib

__version__ = "0.1.0"

from . import _numba_cache  # noqa: F401,E402  (numba's cache dir, before numba is imported)

#: public name -> the module that defines it
_LAZY = {"Chunk": "chunk", "EventChunk": "chunk", "concat": "chunk", "index_to_ns": "chunk",
         "ns_to_index": "chunk", "Aligner": "graph", "Pipeline": "graph",
         "PipelineError": "graph", "collect": "graph", "Stage": "stage", "run_stage": "stage"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [*sorted(_LAZY), "__version__"]
