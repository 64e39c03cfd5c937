"""Many recordings at once: finding them, and running one task per recording serially, in local
processes (``jobs``) or on a Dask cluster (``dask``). ``regress`` and batch ``replay`` share it.

Tasks are module-level functions of picklable arguments that return picklable results (only
those travel); results come back in the order of the tasks. ``on_done(index, result)`` is
called as each finishes (progress).
"""

from __future__ import annotations

import glob
import multiprocessing
import socket
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence
from urllib.parse import urlparse

from .errors import UserError

#: how long to try reaching a Dask scheduler once it answers on its port
DASK_CONNECT_S = 30
#: how long a Dask scheduler's port may take to accept a TCP connection before it counts as
#: unreachable (a scheduler on the network answers in milliseconds)
DASK_PROBE_S = 3.0
GLOB_CHARS = "*?["


def _is_results(p: Path) -> bool:
    return p.name.endswith(".results.mcap")


def find_recordings(paths: Iterable[str | Path], *, named: bool = True) -> list[Path]:
    """Recordings named by ``paths``: files, glob patterns, or folders searched recursively for
    ``*.mcap`` (``*.results.mcap`` are replay outputs, not recordings). ``named``: a file given
    by name must be a ``NAME.mcap`` too (``regress`` finds its expectations by that name)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists() and any(c in str(p) for c in GLOB_CHARS):
            hits = sorted(Path(h) for h in glob.glob(str(p), recursive=True))
            recs = [h for h in hits if h.is_file() and h.name.endswith(".mcap") and not _is_results(h)]
            if not recs:
                raise UserError(f"{p}: no recording (*.mcap) matches this pattern")
            found += recs
        elif p.is_dir():
            recs = sorted(q for q in p.rglob("*.mcap") if not _is_results(q))
            if not recs:
                raise UserError(f"{p}: no recordings (*.mcap) in this folder")
            found += recs
        elif p.is_file():
            if named and (not p.name.endswith(".mcap") or _is_results(p)):
                raise UserError(f"{p}: not a recording (expected NAME.mcap, not *.results.mcap)")
            found.append(p)
        else:
            raise UserError(f"{p}: no such file or folder")
    return list(dict.fromkeys(found))


def check_workers(jobs: int, dask: str | None) -> None:
    """``--jobs`` and ``--dask`` as one-line errors (a scheduler that does not answer, too)."""
    if jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {jobs}")
    if dask and jobs != 1:
        raise UserError("--jobs and --dask exclude each other (Dask sizes its own workers)")
    if dask:
        probe(dask)


def probe(address: str) -> None:
    """Fail at once, with one line, when nothing listens at a TCP scheduler address."""
    u = urlparse(address if "://" in address else f"tcp://{address}")
    if u.scheme not in ("tcp", "tls"):
        return          # inproc:// and others: the client itself will tell
    try:
        host, port = u.hostname, u.port
    except ValueError:
        raise UserError(f"--dask {address}: not an address (tcp://HOST:PORT)") from None
    if not host or not port:
        raise UserError(f"--dask {address}: not an address (tcp://HOST:PORT)")
    try:
        with socket.create_connection((host, port), timeout=DASK_PROBE_S):
            pass
    except OSError as e:
        raise UserError(f"--dask {address}: cannot reach the scheduler ({e.strerror or e})") from None


def fan_out(task: Callable[..., Any], calls: Sequence[tuple], *, jobs: int = 1,
            dask: str | None = None, on_done: Callable[[int, Any], None] | None = None) -> list:
    """``[task(*args) for args in calls]``, serially, on ``jobs`` local processes (spawned) or
    as one task per call on the Dask cluster at ``dask``."""
    out: list = [None] * len(calls)

    def done(k: int, result) -> None:
        out[k] = result
        if on_done is not None:
            on_done(k, result)

    if dask is not None:
        try:
            from distributed import Client, as_completed as dask_completed
        except ImportError:
            raise UserError("--dask needs Dask: pip install 'rotorscope[dask]'") from None
        probe(dask)
        try:
            client = Client(dask, timeout=DASK_CONNECT_S)
        except OSError as e:
            raise UserError(f"--dask {dask}: cannot reach the scheduler: {e}") from None
        with client:
            futures = [client.submit(task, *args, pure=False) for args in calls]
            index = {f.key: k for k, f in enumerate(futures)}
            for f in dask_completed(futures):
                done(index[f.key], f.result())
        return out
    if jobs > 1 and len(calls) > 1:
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=min(jobs, len(calls)), mp_context=ctx)
        try:
            futures = {pool.submit(task, *args): k for k, args in enumerate(calls)}
            for f in as_completed(futures):
                done(futures[f], f.result())
        finally:   # on Ctrl-C the tasks not started are dropped; the running ones finish their files
            pool.shutdown(wait=True, cancel_futures=True)
        return out
    for k, args in enumerate(calls):
        done(k, task(*args))
    return out


__all__ = ["DASK_CONNECT_S", "DASK_PROBE_S", "check_workers", "fan_out", "find_recordings", "probe"]
