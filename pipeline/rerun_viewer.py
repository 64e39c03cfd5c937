"""Where a rerun log goes: a file, a running viewer, a served web viewer, a spawned viewer.

:func:`open_recording` makes a ``rerun.RecordingStream`` logging to any combination of them
(:class:`RerunTargets`); :class:`ViewerServer` runs ``rerun --serve-web`` as a child process in
its own process group, so that it outlives the replay until stopped and leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlparse

from .errors import UserError

APPLICATION_ID = "rotorscope"
LOCALHOST = "127.0.0.1"
#: rerun's own default ports (gRPC, web viewer)
GRPC_PORT, WEB_PORT = 9876, 9090
DEFAULT_URL = f"rerun+http://{LOCALHOST}:{GRPC_PORT}/proxy"
#: the served viewer keeps at most this much of the recording in memory
SERVER_MEMORY = "2GiB"
#: how long a viewer's port may take to accept a connection before it counts as absent
CONNECT_TIMEOUT_S = 2.0
#: ... when checking that a port is free (nothing should answer at all), and while the server starts
PORT_PROBE_S, START_PROBE_S = 0.5, 0.2
#: Linux's prctl option that sends a signal to a child when its parent dies
PR_SET_PDEATHSIG = 1
#: how long the server may take to start, how often it is polled, how long it may take to stop
SERVER_START_S, POLL_S, SERVER_STOP_S = 20.0, 0.1, 10.0


@dataclass
class RerunTargets:
    """Where to send the log: any combination of a file, a viewer, a server and a spawned viewer."""

    save: Path | None = None
    connect: str | None = None
    serve: bool = False
    bind: str = LOCALHOST
    grpc_port: int = GRPC_PORT
    web_port: int = WEB_PORT
    spawn: bool = False

    @property
    def any(self) -> bool:
        return bool(self.save or self.connect or self.serve or self.spawn)

    @property
    def live(self) -> bool:
        return bool(self.connect or self.serve or self.spawn)


def _host_port(url: str) -> tuple[str, int]:
    u = urlparse(url)
    if u.scheme not in ("rerun", "rerun+http", "rerun+https") or u.path.rstrip("/") != "/proxy":
        raise UserError(f"{url}: a rerun viewer URL looks like {DEFAULT_URL}")
    return u.hostname or LOCALHOST, u.port or (443 if u.scheme == "rerun+https" else GRPC_PORT)


def _reachable(host: str, port: int, timeout: float = CONNECT_TIMEOUT_S) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def rerun_cli() -> list[str]:
    """The rerun viewer/server binary that ships with the SDK (not its Python wrapper script,
    which would leave the binary running when stopped)."""
    try:
        import rerun_cli as pkg
        exe = Path(pkg.__file__).with_name("rerun")
        if exe.exists():
            return [str(exe)]
    except ImportError:
        pass
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun_cli"]


def _die_with_parent() -> None:
    """In the server's process (Linux): end when rotorscope ends, even by SIGKILL."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


class ViewerServer:
    """``rerun --serve-web``: a gRPC server and a web viewer bound to ``bind``, as a child process.

    It outlives the replay, so a browser opened later still gets the whole recording; stop it
    with :meth:`stop` (the command waits for Ctrl-C or SIGTERM); it ends with the process that
    started it in any case. ``files``: ``.rrd`` recordings it serves from the start.
    """

    def __init__(self, bind: str = LOCALHOST, grpc_port: int = GRPC_PORT, web_port: int = WEB_PORT,
                 memory_limit: str = SERVER_MEMORY, timeout_s: float = SERVER_START_S,
                 files: tuple[Path, ...] = ()):
        self.host = LOCALHOST if bind in ("0.0.0.0", "::") else bind
        for port in (grpc_port, web_port):
            if _reachable(self.host, port, PORT_PROBE_S):
                raise UserError(f"port {port} on {bind} is already in use "
                                "(choose --rerun-port / --rerun-web-port)")
        self.grpc_port, self.web_port = grpc_port, web_port
        self.log = tempfile.TemporaryFile(mode="w+")    # the server's log (a pipe would fill up)
        self.proc = subprocess.Popen(
            [*rerun_cli(), "--serve-web", "--bind", bind, "--port", str(grpc_port),
             "--web-viewer-port", str(web_port), "--server-memory-limit", memory_limit,
             *map(str, files)],
            stdout=subprocess.DEVNULL, stderr=self.log,
            start_new_session=True,   # a Ctrl-C at the terminal stops the replay, not the server
            preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout_s
        while not (_reachable(self.host, grpc_port, START_PROBE_S)
                   and _reachable(self.host, web_port, START_PROBE_S)):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                self.log.seek(0)
                last = (self.log.read().strip().splitlines() or ["timeout"])[-1]
                raise UserError(f"rerun --serve-web did not start: {last}")
            time.sleep(POLL_S)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str:
        return f"http://{self.host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def wait(self) -> None:
        """Block until the server exits or Ctrl-C."""
        try:
            self.proc.wait()
        except KeyboardInterrupt:
            pass

    def stop(self) -> None:
        """End the server (its own process group: nothing of it is left behind)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=SERVER_STOP_S)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_recording(targets: RerunTargets, *, recording_id: str | None = None):
    """A ``RecordingStream`` logging to ``targets``, and the :class:`ViewerServer` if one was started."""
    import rerun as rr
    if targets.spawn and not has_display():
        raise UserError("--rerun-spawn needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is set; "
                        "use --rerun FILE.rrd, --rerun-serve or --rerun-connect URL instead")
    if targets.save and not Path(targets.save).parent.is_dir():
        raise UserError(f"{targets.save}: no such folder {Path(targets.save).parent}")
    sinks, server = [], None
    if targets.connect:
        host, port = _host_port(targets.connect)
        if not _reachable(host, port):
            raise UserError(f"no rerun viewer listens at {targets.connect} (start one with `rerun`)")
        sinks.append(rr.GrpcSink(targets.connect))
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    if targets.spawn:
        port = targets.grpc_port + 1 if targets.serve else targets.grpc_port
        rr.spawn(port=port, connect=False, recording=rec)
        sinks.append(rr.GrpcSink(f"rerun+http://{LOCALHOST}:{port}/proxy"))
    if targets.serve:
        server = ViewerServer(targets.bind, targets.grpc_port, targets.web_port)
        sinks.append(rr.GrpcSink(server.grpc_url))
    if targets.save:
        sinks.append(rr.FileSink(str(targets.save)))
    rec.set_sinks(*sinks)
    return rec, server


__all__ = ["APPLICATION_ID", "DEFAULT_URL", "RerunTargets", "ViewerServer", "has_display", "open_recording",
           "rerun_cli"]
