"""The ``rotorscope`` command line (also ``python -m pipeline``).

Each command is a module of ``pipeline.commands`` with ``NAME``, ``GROUP`` (``None`` or a
group such as ``simulate``), ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``. Bad
input ends with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

COMMANDS = [
    "pipeline.commands.replay",
    "pipeline.commands.info",
    "pipeline.commands.regress",
    "pipeline.commands.simulate_torque",
    "pipeline.commands.calibrate_torque",
    "pipeline.commands.simulate_clearance",
    "pipeline.commands.influence",
    "pipeline.commands.calibrate_clearance",
    "pipeline.commands.export",
]
GROUPS = {
    "simulate": "make bench recordings with known truth",
    "calibrate": "measure rig constants from a recording and write them into a rig file",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rotorscope", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"rotorscope {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    for name in COMMANDS:
        mod = importlib.import_module(name)
        if mod.GROUP:
            if mod.GROUP not in groups:
                g = sub.add_parser(mod.GROUP, help=GROUPS[mod.GROUP], description=GROUPS[mod.GROUP])
                groups[mod.GROUP] = g.add_subparsers(dest="what", required=True, metavar="WHAT")
            p = groups[mod.GROUP].add_parser(mod.NAME, help=mod.HELP, description=mod.__doc__)
        else:
            p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.__doc__)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .codec import CodecError
    from .errors import UserError
    from .graph import PipelineError
    from .mcap_source import RecordingError
    from .rig import RigError

    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UserError, RigError, RecordingError, CodecError, PipelineError) as e:
        print(f"rotorscope: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rotorscope: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
