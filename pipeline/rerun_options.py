"""The ``--rerun*`` options of ``rotorscope replay``: what they ask for, checked, and its sinks."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import UserError
from .options import non_negative
from .paths import lock
from .rerun_sink import DEFAULT_BUDGET, RerunSink
from .rerun_viewer import DEFAULT_URL, GRPC_PORT, LOCALHOST, WEB_PORT, RerunTargets, open_recording

if TYPE_CHECKING:
    from .plan import ReplayPlan


def add_arguments(p) -> None:
    """The ``--rerun*`` options of ``rotorscope replay``."""
    g = p.add_argument_group("rerun (live visual debugging; any combination)")
    g.add_argument("--rerun", type=Path, metavar="FILE.rrd",
                   help="write a rerun recording with its blueprint")
    g.add_argument("--rerun-connect", nargs="?", const=DEFAULT_URL, metavar="URL",
                   help=f"stream to a running rerun viewer (default {DEFAULT_URL})")
    g.add_argument("--rerun-serve", action="store_true",
                   help="serve the recording over gRPC with a web viewer (kept up until Ctrl-C)")
    g.add_argument("--rerun-bind", default=LOCALHOST, metavar="ADDR",
                   help=f"with --rerun-serve: address to bind (default {LOCALHOST}, this machine only)")
    g.add_argument("--rerun-port", type=int, default=GRPC_PORT, metavar="PORT",
                   help=f"with --rerun-serve/--rerun-spawn: gRPC port (default {GRPC_PORT})")
    g.add_argument("--rerun-web-port", type=int, default=WEB_PORT, metavar="PORT",
                   help=f"with --rerun-serve: web viewer port (default {WEB_PORT})")
    g.add_argument("--rerun-spawn", action="store_true",
                   help="start a native rerun viewer (needs a display)")
    g.add_argument("--rerun-budget", type=non_negative, default=DEFAULT_BUDGET, metavar="N",
                   help=f"display budget: samples per series per second of recording, min/max "
                        f"decimated beyond it (default {DEFAULT_BUDGET}; 0 = every sample)")


def check_arguments(args) -> None:
    """The ``--rerun*`` values that cannot work, as one-line errors (before any work)."""
    for name in ("rerun_port", "rerun_web_port"):
        if not 0 < getattr(args, name) < 65536:
            raise UserError(f"--{name.replace('_', '-')}: not a port number: {getattr(args, name)}")


class RerunOutput:
    """What the ``--rerun*`` options ask for (checked by :func:`check_arguments`): the sinks for
    ``replay``, and a server to keep up. The sink takes the chains' displays and the rig from
    ``plan``."""

    def __init__(self, args, plan: ReplayPlan, *, command: str | None = None):
        self.targets = RerunTargets(save=args.rerun, connect=args.rerun_connect, serve=args.rerun_serve,
                                    bind=args.rerun_bind, grpc_port=args.rerun_port,
                                    web_port=args.rerun_web_port, spawn=args.rerun_spawn)
        self.sinks, self.server, self._lock = [], None, None
        if not self.targets.any:
            return
        if self.targets.save:   # the .rrd is rerun's to write; the lock keeps a second replay out
            self._lock = lock(self.targets.save)
        if plan.others_left_out:
            print(f"rerun: {plan.others_left_out} of the recording's other channels are not shown "
                  f"(the first {len(plan.others)} are)", file=sys.stderr)
        rec, self.server = open_recording(self.targets)
        if self.server is not None:
            print(f"rerun web viewer: {self.server.web_url}", file=sys.stderr)
        self.sinks.append(RerunSink(rec, plan=plan, source=str(plan.recording), command=command,
                                    budget=args.rerun_budget, live=self.targets.live))

    def finish(self) -> None:
        """With ``--rerun-serve``, keep serving until Ctrl-C or SIGTERM."""
        if self.server is not None:
            print(f"rerun: serving at {self.server.web_url} (gRPC {self.server.grpc_url}); "
                  "Ctrl-C to stop", file=sys.stderr, flush=True)
            self.server.wait()

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None


__all__ = ["RerunOutput", "add_arguments", "check_arguments"]
