"""The replay plan: a rig resolved against a recording, once, before any work.

:func:`plan_replay` loads the rig (``--rig FILE``, else the recording's ``rig.toml``
attachment), which :mod:`pipeline.rig` validates, and :func:`resolve` resolves it against the
recording's summary through the chain registry (:mod:`pipeline.chains`):

- every channel the rig names must be in the recording as a ``SampleChunk`` channel (else one
  clear error, before any work);
- which chains run: a stage aligning several inputs sample by sample cannot be fed when the
  recording channels they come from (traced back through the stages that make them) disagree
  in rate, so its whole chain is left out, reported as a ``rate_mismatch`` diagnostic; the
  other chains run (none left is an error);
- the recording channels the chains that run read, and which of them get the sample-quality
  checks of :mod:`pipeline.quality` (the chains' analog inputs: tachometers, probe codes; a
  once-per-revolution TTL, flat by nature, does not);
- the recording's other signal channels (a simulator's truth), for sinks that show raw signals;
  a summary-less recording is read only as far as planning needs (its first chunks, on to the
  rig's channels), and its duration is known once the replay has read it (:mod:`pipeline.mcap_summary`);
- each chain's display with its rig sections, for the rerun sink.

A :class:`ReplayPlan` holds the result. :func:`pipeline.replay.replay` runs it; its source and
sinks take what they need from it, not from the rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .chains import ChainSpec, displays, sections
from .diagnostics import Diagnostic
from .display import Displays
from .errors import UserError
from .graph import source_signals
from .mcap_source import McapSource, RecordingError
from .mcap_summary import SummaryInfo
from .proto import BLADE_PASSAGES, SAMPLE_CHUNK
from .rig import Rig, load_rig, parse_rig
from .stage import Stage

#: the most of a recording's other channels (a simulator's truth) a replay reads for the viewer:
#: each is an entity in rerun, and a recording of 50 000 channels would take gigabytes there
MAX_OTHERS = 256


@dataclass(frozen=True)
class PlannedChain:
    """One chain that runs: its registry entry and its rig section."""

    spec: ChainSpec
    section: Any

    def build(self) -> list[Stage]:
        return self.spec.build(self.section)


@dataclass(frozen=True)
class ReplayPlan:
    """What a replay of ``recording`` with ``rig`` runs, reads and shows (the module docstring)."""

    recording: Path
    rig: Rig
    origin_ns: int                       # sample index 0: the recording's earliest message time
    duration_s: float | None             # None: a summary-less recording, not read to its end yet
    chains: tuple[PlannedChain, ...]     # the chains that run
    inputs: tuple[str, ...]              # the recording channels they read, in dependency order
    checked: tuple[str, ...]             # of those, the ones that get the sample-quality checks
    others: tuple[str, ...]              # the recording's other SampleChunk/BladePassages
                                         # channels (at most MAX_OTHERS of them)
    diagnostics: tuple[Diagnostic, ...]  # found while planning (chains left out)
    displays: Displays                   # each chain's display with its rig sections
    others_left_out: int = 0             # other channels beyond MAX_OTHERS
    summary: SummaryInfo | None = field(default=None, compare=False, repr=False)
                                         # the recording's summary, for the replay's source

    def stages(self) -> list[Stage]:
        """Fresh stages of every chain that runs (stages keep state: one list per run)."""
        return [st for chain in self.chains for st in chain.build()]


def recording_rig(source: McapSource, rig_path: str | Path | None) -> Rig:
    """``--rig FILE`` if given, else the recording's ``rig.toml`` attachment."""
    if rig_path is not None:
        return load_rig(rig_path)
    if source.rig_text is None:
        raise UserError(f"{source.path}: has no rig.toml attachment; give one with --rig FILE")
    return parse_rig(source.rig_text, f"{source.path}:rig.toml")


def plan_replay(recording: str | Path | McapSource, rig: Rig | str | Path | None = None) -> ReplayPlan:
    """The plan of replaying ``recording`` (a path, or a source of it) with ``rig`` (a parsed
    rig, a rig file, or None for the recording's attachment)."""
    source = recording if isinstance(recording, McapSource) else McapSource(recording)
    if source.origin_ns is None:
        raise RecordingError(f"{recording}: no message could be read")
    if not isinstance(rig, Rig):
        rig = recording_rig(source, rig)
    return resolve(rig, source)


def resolve(rig: Rig, source: McapSource) -> ReplayPlan:
    """The rig resolved against the recording ``source`` has read the summary of."""
    named = list(sections(rig))
    _check_channels(named, source)
    built = [(PlannedChain(spec, section), spec.build(section)) for spec, section in named]
    stages = [st for _, chain in built for st in chain]
    producer = {o: st for st in stages for o in st.outputs}
    rates = source.rates({n for st in stages for n in st.inputs if n not in producer})
    kept: list[tuple[PlannedChain, list[Stage]]] = []
    dropped: list[Diagnostic] = []
    for planned, chain in built:
        bad = _mixed_rates(chain, rates, producer)
        if bad is None:
            kept.append((planned, chain))
            continue
        what = ", ".join(f"{n} at {v:g} Hz" for n, v in bad.items())
        outputs = sorted(o for st in chain for o in st.outputs)
        dropped.append(Diagnostic("rate_mismatch", ", ".join(bad), source.origin_ns or 0,
                                  f"inputs of one chain disagree in rate ({what}): the chain is not "
                                  f"run ({len(outputs)} outputs missing, e.g. {outputs[0]})"))
    if stages and not any(chain for _, chain in kept):
        raise UserError(f"{source.path}: nothing to replay: {'; '.join(d.detail for d in dropped)}")
    inputs = source_signals(st for _, chain in kept for st in chain)
    analog = {c for spec, section in named for c in spec.analog(section)}
    others = tuple(t for t, s in source.available.items()
                   if s in (SAMPLE_CHUNK, BLADE_PASSAGES) and t not in inputs)
    return ReplayPlan(
        recording=source.path, rig=rig, origin_ns=source.origin_ns,
        duration_s=source.duration_s if source.end_known else None,
        chains=tuple(planned for planned, _ in kept), inputs=inputs,
        checked=tuple(t for t in inputs if t in analog),
        others=others[:MAX_OTHERS], others_left_out=max(0, len(others) - MAX_OTHERS),
        diagnostics=tuple(dropped), displays=displays(rig), summary=source.info)


def _mixed_rates(chain: list[Stage], rates: dict[str, float], producer: dict[str, Stage]) -> dict | None:
    """The recording channels, with their rates, that feed one stage of ``chain`` aligning
    several inputs, when they disagree in rate (None: every stage can be fed).

    A stage's inputs are traced back through the stages that produce them (``producer``) to the
    recording channels they come from: two tachometers at different rates make carriers at
    different rates, which the phase stage cannot align.
    """
    def origins(signal: str, seen: frozenset = frozenset()) -> set[str]:
        st = producer.get(signal)
        if st is None:
            return {signal}
        if signal in seen:   # a cycle is the graph's error, reported when it is wired
            return set()
        return set().union(*(origins(n, seen | {signal}) for n in st.inputs))

    for st in chain:
        if len(st.inputs) < 2:
            continue
        channels = set().union(*(origins(n) for n in st.inputs))
        r = {n: rates[n] for n in sorted(channels) if n in rates}
        if len(set(r.values())) > 1:
            return r
    return None


def _check_channels(named: list[tuple[ChainSpec, Any]], source: McapSource) -> None:
    """Every channel the rig names must be in the recording (a clear error before any work)."""
    channels = [kc for spec, section in named for kc in spec.inputs(section)]
    source.find(t for _, t in channels)
    missing = [f"{t} ({key})" for key, t in channels if t not in source.available]
    if missing:
        have = ", ".join(sorted(source.available)) or "none"
        raise RecordingError(f"{source.path}: no channel {', '.join(missing)} named by the rig "
                             f"(it has: {have})")
    wrong = [(key, t) for key, t in channels if source.available[t] != SAMPLE_CHUNK]
    if wrong:
        key, t = wrong[0]
        raise RecordingError(f"{source.path}: channel {t} ({key}) has schema "
                             f"{source.available[t]!r}, expected {SAMPLE_CHUNK}")


__all__ = ["PlannedChain", "ReplayPlan", "plan_replay", "recording_rig", "resolve"]
