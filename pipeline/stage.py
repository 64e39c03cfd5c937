"""The stage protocol.

A stage names the signals it reads (``inputs``) and writes (``outputs``), keeps its state in
explicit numpy arrays and turns input chunks into output chunks. A stage with several sample
inputs receives them aligned: equal ``start`` and equal length. Run one alone by calling
:meth:`Stage.process` yourself, or :func:`run_stage` over a list of chunks.

The contract that makes output independent of chunking: a stage's outputs for a stream of
samples are the same however that stream is cut, empty chunks included. Periodic work (a
tracker step, a decimated output) fires on the global sample grid (``index % period == 0``),
never on chunk boundaries.
"""

from __future__ import annotations

from typing import Sequence

from .chunk import Chunk, EventChunk

Item = Chunk | EventChunk


class Stage:
    """Base class: subclasses set ``inputs``/``outputs`` and implement :meth:`process`."""

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    def process(self, *chunks: Item) -> list[Item]:
        """Consume one chunk per input (aligned), return chunks of output signals."""
        raise NotImplementedError

    def finish(self) -> list[Item]:
        """Emit whatever is held back at the end of the stream (default: nothing)."""
        return []

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self.inputs)} -> {', '.join(self.outputs)})"


class Continuity:
    """Tells a stage where its input jumps: a chunk that does not start where the last one
    stopped follows a gap (its filter states belong to the past). Empty chunks are neither."""

    def __init__(self):
        self.next_start: int | None = None

    def first(self, chunk: Chunk) -> bool:
        """The first non-empty chunk since the stage was made."""
        return bool(len(chunk)) and self.next_start is None

    def gap(self, chunk: Chunk) -> bool:
        """Whether ``chunk`` follows a gap; then it becomes the last chunk seen (if not empty)."""
        if not len(chunk):
            return False
        jumped = self.next_start is not None and chunk.start != self.next_start
        self.next_start = chunk.stop
        return jumped


def run_stage(stage: Stage, *streams: Sequence[Item]) -> list[Item]:
    """Run a stage alone over pre-aligned chunk lists (one list per input), then finish it."""
    out: list[Item] = []
    for chunks in zip(*streams, strict=True):
        out.extend(stage.process(*chunks))
    out.extend(stage.finish())
    return out
