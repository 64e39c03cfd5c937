"""Where commands write: every output checked against every input before anything is opened.

Each command names its input files and its outputs (``paths(args)`` in its module);
:func:`check` refuses, with one line, an output that would harm an input or cannot be written:

- an output file that is an input: the same path, a relative alias, a symlink or a hard link
  (``os.path.samefile``);
- an output file that is a folder, or an existing file that is not a regular file (a device such
  as ``/dev/full``; ``/dev/null`` is allowed, to discard results);
- an output in a folder that does not exist, cannot be written (read-only, permissions) or
  whose file system has no space left.

:func:`open_output` opens an output file locked (:func:`lock`) against a second rotorscope, with
write errors that name the file (a disk that fills up later is one line too, see
:func:`pipeline.cli.main`).
"""

from __future__ import annotations

import fcntl
import io
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from .errors import UserError


@dataclass(frozen=True)
class Output:
    """One place a command writes: a file, or a folder it creates and fills."""

    path: Path
    option: str            # how the user named it, for the error line ("--out")
    folder: bool = False


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _existing_ancestor(p: Path) -> Path:
    """``p`` or its nearest ancestor that exists (the folder a new path is created in)."""
    p = Path(os.path.abspath(p))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable_folder(folder: Path, what: str) -> None:
    if not folder.is_dir():
        raise UserError(f"{what}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"{what}: the folder {folder} is not writable (read-only or no permission)")
    st = os.statvfs(folder)
    if st.f_bavail == 0:
        raise UserError(f"{what}: no space left on the file system of {folder}")


def check_file(out: Output, inputs: list[Path]) -> None:
    """One output file (see the module docstring); :class:`UserError` if it is refused."""
    p, what = out.path, f"{out.option} {out.path}"
    for i in inputs:
        if _same(p, i):
            raise UserError(f"{what}: is the input {i}; refusing to overwrite it")
    if p.is_dir():
        raise UserError(f"{what}: is a folder; give a file name")
    if p.exists():
        if os.path.samefile(p, os.devnull):
            return
        if not p.is_file():
            raise UserError(f"{what}: is not a regular file; refusing to write there")
        if not os.access(p, os.W_OK):
            raise UserError(f"{what}: the file is not writable")
    parent = Path(os.path.abspath(p)).parent
    if not parent.exists():
        raise UserError(f"{what}: no such folder {parent}")
    _writable_folder(parent, what)


def check_folder(out: Output, inputs: list[Path]) -> None:
    """A folder the command creates (with its parents) if need be and writes files into."""
    p, what = out.path, f"{out.option} {out.path}"
    if p.exists() and not p.is_dir():
        raise UserError(f"{what}: is a file, not a folder")
    _writable_folder(_existing_ancestor(p), what)


def check(inputs: Iterable[Path | None], outputs: Iterable[Output | None]) -> None:
    """Refuse any output that would harm an input or cannot be written (module docstring)."""
    ins = [Path(i) for i in inputs if i is not None and Path(i).exists()]
    for out in outputs:
        if out is None:
            continue
        (check_folder if out.folder else check_file)(out, ins)


class _Named(io.FileIO):
    """A file whose write errors name it (``res.mcap: No space left on device``)."""

    def __init__(self, fd: int, path: Path):
        super().__init__(fd, "wb", closefd=True)
        self.path = path

    def write(self, b) -> int:
        try:
            return super().write(b)
        except OSError as e:
            raise OSError(e.errno, e.strerror, str(self.path)) from None


def lock(path: str | Path) -> int:
    """A descriptor of ``path`` (created if need be, not truncated) holding an exclusive lock
    (``flock``, released when it is closed or the process ends); :class:`UserError` if another
    rotorscope holds it. Taken before anything is written, so a second replay into the same file
    fails with one line and leaves the first one's output alone."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise UserError(f"{path}: another rotorscope is writing this file") from None
    return fd


def open_output(path: str | Path) -> io.BufferedWriter:
    """Open an output file for writing, locked (:func:`lock`) against a second rotorscope."""
    path = Path(path)
    fd = lock(path)
    if stat.S_ISREG(os.fstat(fd).st_mode):
        os.ftruncate(fd, 0)
    return io.BufferedWriter(_Named(fd, path))


__all__ = ["Output", "check", "check_file", "check_folder", "lock", "open_output"]
