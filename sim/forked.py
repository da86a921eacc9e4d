"""Work in a forked process that inherits this one's imported modules.

:class:`Forked` forks a worker (``multiprocessing``'s ``fork`` start method:
no re-import, no pickling of the work) that iterates ``work()`` and streams
each ``(key, value)`` it yields back to this process, where :meth:`Forked.get`
returns the value of a key as soon as it has arrived. A worker never outlives
its parent and leaves no half-written file:

* an exception in ``work`` is raised again by :meth:`Forked.get` or
  :meth:`Forked.wait` in the parent, the same type with the same message
  (the worker's traceback is its ``__cause__``), so a ``UserError`` or a
  ``SimulationDiverged`` reaches the command line as the same one line;
* Ctrl-C is the parent's alone (the worker ignores SIGINT): the parent's
  :class:`KeyboardInterrupt` or ``SystemExit`` closes the :class:`Forked`,
  which sends the worker SIGTERM; the worker turns it into ``SystemExit``, so
  :func:`sim.outputs.write_atomic` removes the temporary file it was writing;
* on Linux a worker whose parent dies (even by ``kill -9``) gets SIGTERM too.

Fork is POSIX only: callers run the work in process where it is unavailable
(:func:`can_fork`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import queue
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Hashable, Iterable, Iterator
from multiprocessing.connection import Connection
from typing import Any

from sim.outputs import EXIT_TERMINATED, terminate_as_exit

_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class WorkerLost(RuntimeError):
    """A worker process ended without finishing its work (killed, or it crashed)."""


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker, as text (its ``__cause__``)."""


def can_fork() -> bool:
    """Whether this platform has the ``fork`` start method."""
    return "fork" in multiprocessing.get_all_start_methods()


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the block, and delivered as it ends.

    For a fork, and for imports: a :class:`KeyboardInterrupt` raised inside an
    import can leave a module half imported, and some extension modules'
    import code clears it (measured: a Ctrl-C during SciPy's import was lost,
    or came back at exit as a death by SIGINT). A signal held here arrives
    when the block ends, at a point where Python raises it as it should.
    """
    held = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


class Forked:
    """A forked worker running ``work()``; use it as a context manager.

    Args:
        work: called in the worker; yields ``(key, value)`` pairs (keys
            hashable and distinct, values picklable), which arrive here in
            that order. What it does after its last ``yield`` (writing files)
            is done before :meth:`wait` returns.
    """

    def __init__(self, work: Callable[[], Iterable[tuple[Hashable, Any]]]) -> None:
        self._received: dict[Hashable, Any] = {}
        self._done = False
        reader, writer = multiprocessing.Pipe(duplex=False)
        self._conn = reader
        context = multiprocessing.get_context("fork")
        self._process = context.Process(
            target=_worker_main, args=(work, writer, os.getpid()), daemon=True
        )
        # Signals are held across the fork: the worker installs its own
        # handlers before it takes any; one that arrives meanwhile is ours.
        try:
            with signals_held():
                self._process.start()
        finally:
            writer.close()  # the worker's end: EOF here once the worker exits

    @property
    def pid(self) -> int | None:
        """The worker's process id."""
        return self._process.pid

    def get(self, key: Hashable) -> Any:
        """The value the worker yielded for ``key``, waiting for it if need be.

        Raises:
            Exception: the exception ``work`` raised (same type and message).
            WorkerLost: the worker ended before yielding ``key``.
        """
        while key not in self._received:
            if self._done:
                raise KeyError(f"the worker finished without yielding {key!r}")
            self._receive()
        return self._received.pop(key)

    def wait(self) -> None:
        """Wait until ``work`` has returned (its files are written) and the worker exited.

        Raises:
            Exception: the exception ``work`` raised.
            WorkerLost: the worker ended before finishing.
        """
        while not self._done:
            self._receive()
        self._process.join()

    def close(self) -> None:
        """Stop the worker if it still runs (SIGTERM, then SIGKILL after 10 s) and reap it."""
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(10.0)
            if self._process.is_alive():
                self._process.kill()
        self._process.join()
        self._conn.close()

    def __enter__(self) -> Forked:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _receive(self) -> None:
        try:
            message = pickle.loads(self._conn.recv_bytes())
        except (EOFError, OSError):  # OSError: it died while sending
            self._process.join()
            raise WorkerLost(
                f"a worker process (pid {self.pid}) stopped before finishing its work "
                f"(exit status {_exit_status(self._process.exitcode)})"
            ) from None
        kind = message[0]
        if kind == "item":
            self._received[message[1]] = message[2]
        elif kind == "done":
            self._done = True
        else:
            _, exc, remote = message
            raise exc from RemoteTraceback(remote)


def _exit_status(code: int | None) -> str:
    if code is not None and code < 0:
        return f"{128 - code}: {signal.Signals(-code).name}"
    return str(code)


def _worker_main(
    work: Callable[[], Iterable[tuple[Hashable, Any]]], conn: Connection, parent: int
) -> None:
    """The worker: handlers, then ``work``, each item pickled here and sent by a thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    terminate_as_exit()  # SIGTERM -> SystemExit(143): write_atomic removes its temporary file
    _die_with_parent(parent)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    # The parent reads only when it needs a value: a thread writes (the GIL
    # released) while the work goes on, instead of the work blocking on a full pipe.
    sender = _Sender(conn)
    try:
        for key, value in work():
            sender.put(pickle.dumps(("item", key, value), protocol=pickle.HIGHEST_PROTOCOL))
        sender.put(pickle.dumps(("done",)))
    except Exception as exc:
        sender.put(_error_message(exc))
    sender.close()


def _error_message(exc: Exception) -> bytes:
    remote = "".join(traceback.format_exception(exc))
    try:
        data = pickle.dumps(("error", exc, remote))
        pickle.loads(data)  # one whose __init__ wants other arguments pickles but won't load
        return data
    except Exception:  # an exception that cannot be pickled: its type and message
        return pickle.dumps(("error", RuntimeError(f"{type(exc).__name__}: {exc}"), remote))


class _Sender:
    """A thread writing byte messages to ``conn`` in order."""

    def __init__(self, conn: Connection) -> None:
        self._conn = conn
        self._queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="forked-sender", daemon=True)
        self._thread.start()

    def put(self, data: bytes) -> None:
        self._queue.put(data)

    def close(self) -> None:
        """Send what is queued, then close the connection."""
        self._queue.put(None)
        self._thread.join()
        self._conn.close()

    def _run(self) -> None:
        while (data := self._queue.get()) is not None:
            try:
                self._conn.send_bytes(data)
            except OSError:  # the parent is gone: nobody to tell
                return


def _die_with_parent(parent: int) -> None:
    """SIGTERM to this process when its parent dies (Linux), or exit now if it has."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent:
        raise SystemExit(EXIT_TERMINATED)
