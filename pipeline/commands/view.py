"""Serve rerun recordings (``.rrd``) with the web viewer on this machine and print its address.

Works without a display: open the address in a browser (from another machine, through an SSH
tunnel: ``ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST``). Bound to 127.0.0.1 unless
``--bind`` says otherwise; kept up until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import sys
from pathlib import Path

NAME = "view"
GROUP = None
HELP = "serve .rrd recordings with the rerun web viewer on 127.0.0.1"


def add_arguments(p) -> None:
    from ..rerun_viewer import GRPC_PORT, LOCALHOST, WEB_PORT

    p.add_argument("rrd", nargs="+", type=Path, metavar="FILE.rrd", help="rerun recordings")
    p.add_argument("--bind", default=LOCALHOST, metavar="ADDR",
                   help=f"address to bind (default {LOCALHOST}, this machine only)")
    p.add_argument("--port", type=int, default=GRPC_PORT, help=f"gRPC port (default {GRPC_PORT})")
    p.add_argument("--web-port", type=int, default=WEB_PORT,
                   help=f"web viewer port (default {WEB_PORT})")


def paths(args):
    return list(args.rrd), []


def run(args) -> int:
    from ..errors import UserError
    from ..rerun_viewer import ViewerServer

    for f in args.rrd:
        if not f.is_file():
            raise UserError(f"{f}: no such file")
    for port in (args.port, args.web_port):
        if not 0 < port < 65536:
            raise UserError(f"not a port number: {port}")
    server = ViewerServer(args.bind, args.port, args.web_port, files=tuple(args.rrd))
    try:
        print(f"rerun web viewer: {server.web_url}  (Ctrl-C to stop)", file=sys.stderr, flush=True)
        server.wait()
    finally:
        server.stop()
    return 0
