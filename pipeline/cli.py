"""The ``rotorscope`` command line (also ``python -m pipeline``).

Each command is a module of ``pipeline.commands`` with ``NAME``, ``GROUP`` (``None`` or a
group such as ``simulate``), ``HELP``, ``add_arguments(parser)``, ``run(args) -> int`` and, if
it reads or writes files, ``paths(args) -> (inputs, outputs)``: every output is checked
against every input before the command runs (:mod:`pipeline.paths`). Bad input, a bad option
and an output that cannot be written end with one line on stderr and exit status 2; SIGINT and
SIGTERM with one line and 128 + the signal's number.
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
    "pipeline.commands.view",
]
GROUPS = {
    "simulate": "make bench recordings with known truth",
    "calibrate": "measure rig constants from a recording and write them into a rig file",
}


class Parser(argparse.ArgumentParser):
    """An option error is one line (``rotorscope replay: error: ...``) and exit status 2."""

    def error(self, message: str):
        from .diagnostics import printable
        self.exit(2, printable(f"{self.prog}: error: {message} (see {self.prog} --help)") + "\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="rotorscope", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"rotorscope {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    groups: dict[str, argparse._SubParsersAction] = {}
    for name in COMMANDS:
        mod = importlib.import_module(name)
        if mod.GROUP:
            if mod.GROUP not in groups:
                g = sub.add_parser(mod.GROUP, help=GROUPS[mod.GROUP], description=GROUPS[mod.GROUP])
                groups[mod.GROUP] = g.add_subparsers(dest="what", required=True, metavar="WHAT",
                                                     parser_class=Parser)
            p = groups[mod.GROUP].add_parser(mod.NAME, help=mod.HELP, description=mod.__doc__)
        else:
            p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.__doc__)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The parsed command line; ``args._module`` is the command's module."""
    return build_parser().parse_args(argv)


def _known_errors() -> tuple[type, ...]:
    from .codec import CodecError
    from .errors import UserError
    from .graph import PipelineError
    from .mcap_source import RecordingError
    from .rig import RigError
    return UserError, RigError, RecordingError, CodecError, PipelineError


def error_line(e: BaseException) -> str:
    """What the user is told about ``e``, as one line (no ``rotorscope: error:`` prefix)."""
    from .diagnostics import printable
    if isinstance(e, _known_errors()):
        text = str(e)
    elif isinstance(e, OSError):   # reading or writing failed (disk full, I/O error)
        text = f"{e.filename}: {e.strerror or e}" if e.filename else str(e.strerror or e)
    else:
        text = f"internal error: {type(e).__name__}: {e}"
    return printable(" ".join(text.split("\n")))


def main(argv: list[str] | None = None) -> int:
    from .reliability import Interrupted, handle_signals

    handle_signals()
    try:
        from .paths import check

        try:
            args = parse(argv)
        except SystemExit as e:   # --help, --version, an option error (one line, status 2)
            return e.code if isinstance(e.code, int) else 2
        try:
            if hasattr(args._module, "paths"):
                check(*args._module.paths(args))
            return int(args._module.run(args) or 0)
        except BrokenPipeError:
            return 1
        except (*_known_errors(), OSError) as e:
            print(f"rotorscope: error: {error_line(e)}", file=sys.stderr)
            return 2
    except Interrupted as e:
        print(f"rotorscope: {e.word}", file=sys.stderr)
        return e.exit_status
    except KeyboardInterrupt:
        print("rotorscope: interrupted", file=sys.stderr)
        return 130
