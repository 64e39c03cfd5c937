"""The pipelined replay's threads: the input read ahead, the results written behind.

With ``--threads`` 2 or more, ``replay`` runs three threads: :class:`ReadAhead` reads,
decompresses and checks the recording (file reads, zstd/lz4 and the numba checks release the
GIL), the caller's thread runs the chains (their kernels are ``nogil``), and
:class:`WriterThread` compresses and writes the results file. Bounded queues between them keep
memory flat. Neither changes what is done, only where: the read-ahead hands over the source's
problems in the order they were found among its chunks, and the writer thread makes the mcap
``Writer``'s calls in the order they were made, so the results file is the same byte for byte
as a single-threaded replay's.
"""

from __future__ import annotations

import os
import queue
import threading
from typing import Iterator

#: source chunks read ahead of the chains (each about a processing chunk of one channel) ...
READ_AHEAD = 8
#: ... holding at most this many bytes of samples (always at least one chunk): eight chunks of a
#: 1 MHz channel (250 ms, float64 once checked) would hold 16 MB, and more the slower the chains
READ_AHEAD_BYTES = 4 << 20
#: calls to the results file's writer waiting to be made (each at most one message, <= 0.5 MB)
WRITE_BEHIND = 8
#: a sink's sends waiting (each holds arrays the sink has already made: the queue adds no copy)
SENDS_BEHIND = 256
#: how often (seconds) a thread blocked on a full or empty queue looks whether to stop
POLL_S = 0.1


def available_cores() -> int:
    """The cores this process may run on (its affinity, e.g. under ``taskset``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        return os.cpu_count() or 1


class _Problem:
    """A source problem, carried through the queue in its place among the chunks."""

    __slots__ = ("diagnostic",)

    def __init__(self, diagnostic):
        self.diagnostic = diagnostic


class _End:
    """The source's end (``error``: what it raised)."""

    __slots__ = ("error",)

    def __init__(self, error: BaseException | None = None):
        self.error = error


class ReadAhead:
    """``source`` iterated in a thread of its own, ``depth`` chunks ahead of the caller and at
    most ``max_bytes`` of their samples ahead (a larger chunk alone).

    It stands for the source: its chunks, its :meth:`progress` and :meth:`seconds_read` as the
    source said them when it gave the chunk last yielded, its other attributes. The source's
    problems (its ``on_problem``) travel through the queue: they are reported in the caller's
    thread, just before the chunk that followed them, as in a single-threaded replay.
    :meth:`close` stops the thread (an interrupted replay) and waits for it.
    """

    def __init__(self, source, depth: int = READ_AHEAD, max_bytes: int = READ_AHEAD_BYTES):
        self.source = source
        self._report, source.on_problem = source.on_problem, self._found
        self._queue: queue.Queue = queue.Queue(depth)
        self._stop = threading.Event()
        self.max_bytes, self._bytes = max_bytes, 0   # the samples' bytes in the queue
        self._room = threading.Condition()
        self._progress, self._seconds = 0.0, 0.0
        self._thread = threading.Thread(target=self._run, name="rotorscope-read", daemon=True)
        self._thread.start()

    def _put(self, entry) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(entry, timeout=POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _found(self, diagnostic) -> None:
        self._put(_Problem(diagnostic))

    def _reserve(self, n: int) -> bool:
        """Wait until ``n`` more bytes fit (or the queue holds none); False when stopped."""
        with self._room:
            while self._bytes and self._bytes + n > self.max_bytes:
                if self._stop.is_set():
                    return False
                self._room.wait(POLL_S)
            self._bytes += n
        return True

    def _run(self) -> None:
        src = self.source
        try:
            for item in src:
                n = _nbytes(item)
                if not (self._reserve(n) and self._put((item, n, src.progress(), src.seconds_read()))):
                    return
        except BaseException as e:   # handed to the caller's thread, raised there
            self._put(_End(e))
            return
        self._put(_End())

    def progress(self) -> float:
        return self._progress

    def seconds_read(self) -> float:
        return self._seconds

    def __getattr__(self, name: str):
        return getattr(self.source, name)

    def __iter__(self) -> Iterator:
        while True:
            entry = self._queue.get()
            if isinstance(entry, _Problem):
                if self._report is not None:
                    self._report(entry.diagnostic)
            elif isinstance(entry, _End):
                self._thread.join()
                if entry.error is not None:
                    raise entry.error
                return
            else:
                item, n, self._progress, self._seconds = entry
                with self._room:
                    self._bytes -= n
                    self._room.notify()
                yield item

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def _nbytes(item) -> int:
    """The bytes of a chunk's samples or an event chunk's columns."""
    samples = getattr(item, "samples", None)
    if samples is not None:
        return samples.nbytes
    return sum(getattr(v, "nbytes", 0) for v in getattr(item, "fields", {}).values())


class WriterThread:
    """An object (the mcap ``Writer``) whose calls are made in a thread of its own, in the order
    they are made here.

    The calls named in ``behind`` (the writer's ``add_message`` and ``flush``: the compression
    and the file writes) return at once; the others (registering a schema or channel,
    ``finish``) wait for those queued before them and return their result. An error in the
    thread (a full disk) is raised by the next call. :meth:`join` ends the thread.
    """

    #: the mcap ``Writer``'s calls that return nothing and need not be waited for
    BEHIND = frozenset({"add_message", "add_channel", "flush", "add_metadata", "add_attachment"})

    def __init__(self, writer, depth: int = WRITE_BEHIND, behind: frozenset = BEHIND):
        self._writer, self._behind = writer, behind
        self._queue: queue.Queue = queue.Queue(depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="rotorscope-write", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            call = self._queue.get()
            try:
                if call is None:
                    return
                name, args, kwargs, result = call
                if self._error is None:
                    try:
                        value = getattr(self._writer, name)(*args, **kwargs)
                    except BaseException as e:   # raised in the caller's thread by its next call
                        self._error = e
                    else:
                        if result is not None:
                            result.append(value)
            finally:
                self._queue.task_done()

    def _call(self, name: str, args: tuple, kwargs: dict):
        if self._error is not None:
            raise self._error
        if name in self._behind:
            self._queue.put((name, args, kwargs, None))
            return None
        result: list = []
        self._queue.put((name, args, kwargs, result))
        self._queue.join()
        if self._error is not None:
            raise self._error
        return result[0]

    def __getattr__(self, name: str):
        getattr(self._writer, name)   # an AttributeError here, for what the object lacks
        return lambda *args, **kwargs: self._call(name, args, kwargs)

    def join(self) -> None:
        """Wait for the queued calls and end the thread (the file may then be closed)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()


class SinkThread(WriterThread):
    """A sink (the rerun sink) run beside the caller's thread: ``write`` and ``write_diagnostic``
    return at once, ``close`` waits for them, closes the sink and ends the thread.

    A sink with a ``behind(wrap)`` method keeps its own work (the rerun sink's decimation and
    batching) in the caller's thread and calls ``wrap(output, calls)``, which puts those calls of
    its output (rerun's recording stream, whose sends release the GIL) in the thread: the sink's
    Python in a second thread would only compete with the chains for the GIL.
    """

    def __init__(self, sink, depth: int = WRITE_BEHIND):
        self._sink = sink if hasattr(sink, "behind") else None
        if self._sink is None:
            super().__init__(sink, depth, behind=frozenset({"write", "write_diagnostic"}))
        else:
            sink.behind(lambda output, calls: WriterThread(output, max(depth, SENDS_BEHIND), behind=calls))

    def __getattr__(self, name: str):
        if self.__dict__.get("_sink") is not None:
            return getattr(self._sink, name)
        return super().__getattr__(name)

    def close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            return
        try:
            self._call("close", (), {})
        finally:
            self.join()


__all__ = ["READ_AHEAD", "READ_AHEAD_BYTES", "ReadAhead", "SinkThread", "WRITE_BEHIND", "WriterThread", "available_cores"]
