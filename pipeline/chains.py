"""The chain registry: what each chain reads from a rig and from a recording, and its stages.

A chain is a package of ``stages/`` whose ``CHAIN`` is a :class:`ChainSpec`: the rig table it
lives in, the settings types of that table and its subtables (validated by :mod:`pipeline.rig`),
the recording channels a section names, how to build its stages and what it shows in the viewer
(:mod:`pipeline.display`). ``pipeline`` reaches the chains only through this registry, so that
a new chain needs no edit of ``pipeline/`` beyond a line in :data:`CHAIN_PACKAGES`.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping

from .display import ChainDisplay, Displays
from .errors import UserError
from .replay_options import DEFAULT_CHUNK_MS
from .stage import Stage

#: the packages whose ``CHAIN`` is registered, in the order their tables are documented
CHAIN_PACKAGES = ("stages.torque", "stages.clearance")


@dataclass(frozen=True)
class ChainSpec:
    """One chain: its rig table, its settings, how a parsed section becomes stages, its display.

    ``settings`` maps a table path relative to ``table`` ("" for the table itself, "tracker" for
    ``[torque.tracker]``) to the settings types its keys belong to; the first type of "" is the
    section type (the contract keys, with the parsed settings attached). ``table`` with a dot
    (``clearance.probe``) is an array of tables: one section, and one chain, per entry. The
    callables take a parsed section; ``display`` is what the chain shows in the rerun viewer
    (:class:`pipeline.display.ChainDisplay`).
    """

    name: str
    table: str
    settings: Mapping[str, tuple[type, ...]]
    build: Callable[[Any], list[Stage]]
    inputs: Callable[[Any], list[tuple[str, str]]]   # (rig key, channel) the section reads
    analog: Callable[[Any], list[str]]               # channels that get the sample checks
    describe: Callable[[Any], str]                   # one line about a section (rotorscope info)
    check: Callable[[Any], None] | None = None       # rules across tables (SettingsError)
    #: measure rig constants: (section, recording, options) -> (new values of the section's
    #: table, one line to print); options: ``start_s``, ``end_s`` (a steady segment) if given
    calibrate: Callable[[Any, Any, dict], tuple[dict, str]] | None = None
    display: ChainDisplay | None = None              # what the chain shows in the rerun viewer
    #: lines for the end of a replay from the chain's stages after the run (valid shares, counts)
    summary: Callable[[list[Stage]], list[str]] | None = None
    #: processing chunk of an offline replay, ms of recording: long enough to amortise the
    #: per-chunk Python work, short enough that a chunk of the chain's inputs stays small
    chunk_ms: float = DEFAULT_CHUNK_MS


@functools.cache
def registered() -> tuple[ChainSpec, ...]:
    """Every registered chain."""
    out = []
    for name in CHAIN_PACKAGES:
        try:
            out.append(importlib.import_module(name).CHAIN)
        except ModuleNotFoundError as e:
            if e.name and name.startswith(e.name):
                raise UserError(f"this rotorscope has no {name.split('.')[-1]} chain ({name})") from None
            raise
    return tuple(out)


def spec(name: str) -> ChainSpec:
    return next(s for s in registered() if s.name == name)


def sections(rig) -> Iterator[tuple[ChainSpec, Any]]:
    """Every section of the rig with its chain, in the order the chains are registered."""
    for s in registered():
        for section in rig.sections.get(s.name, ()):
            yield s, section


def describe_rig(rig) -> list[str]:
    """One line per section of the rig (``rotorscope info``)."""
    return [s.describe(section) for s, section in sections(rig)]


def displays(rig=None) -> Displays:
    """Each registered chain's display with the rig's sections of that chain (none without a rig)."""
    return tuple((s.display, tuple(rig.sections.get(s.name, ())) if rig is not None else ())
                 for s in registered() if s.display is not None)
