"""rotorscope's framework: chunks, the stage protocol, composition, MCAP source and sink."""

__version__ = "0.1.0"

from . import _numba_cache  # noqa: F401,E402  (numba's cache dir, before numba is imported)
from .chunk import Chunk, EventChunk, concat, index_to_ns, ns_to_index  # noqa: E402
from .graph import Aligner, Pipeline, PipelineError, collect  # noqa: E402
from .stage import Stage, run_stage  # noqa: E402

__all__ = ["Aligner", "Chunk", "EventChunk", "Pipeline", "PipelineError", "Stage", "collect",
           "concat", "index_to_ns", "ns_to_index", "run_stage", "__version__"]
