"""Dask orchestration: a local cluster or an existing scheduler, and rows as they complete.

:func:`local_client` is the public starter of an embedded local cluster
(also used by the tuner); :func:`dask_client` picks it or a scheduler.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from models.errors import UserError
from sim.resources import available_memory, cores, gc_frozen
from sim.sweep.case import CaseFn, failed_row, run_cases, sweep_tasks
from sim.sweep.grid import Case

WORKER_MIB = 220
"""Resident memory of one local worker with the simulator imported, MiB (measured)."""

WORKERS_PER_CORE = 4
"""More single-threaded workers than this per core only queue on the CPU."""


class SchedulerLost(OSError):
    """The Dask scheduler went away mid-sweep; the finished rows are kept."""


def default_workers() -> int:
    """One worker per core this process may use."""
    return cores()


def max_workers() -> int:
    """The most local workers that make sense here: cores x 4, and what memory holds."""
    limit = default_workers() * WORKERS_PER_CORE
    memory = available_memory()
    if memory is not None:
        limit = min(limit, max(1, memory // (WORKER_MIB * 2**20)))
    return limit


def check_workers(workers: int | None) -> None:
    """Refuse a local worker count below 0 or above :func:`max_workers`.

    Raises:
        UserError: one line naming the limit and why.
    """
    if workers is None:
        return
    if workers < 0:
        raise UserError(f"--workers must be 0 (in-process) or more, got {workers}")
    limit = max_workers()
    if workers > limit:
        memory = available_memory()
        held = f", {memory / 2**30:.1f} GiB available" if memory is not None else ""
        raise UserError(
            f"--workers {workers} is more than this machine can run: at most {limit} "
            f"({default_workers()} cores x {WORKERS_PER_CORE}, ~{WORKER_MIB} MiB each{held})"
        )


_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):(\d+)")


def check_scheduler(address: str | None) -> None:
    """Refuse a scheduler address that is not ``[PROTOCOL://]HOST:PORT`` before
    anything connects or is written (``None``: no scheduler, nothing to check).

    Raises:
        UserError: one line naming the address and the form expected.
    """
    if address is None:
        return
    match = _ADDRESS.fullmatch(address.strip())
    if match is None or not 0 < int(match.group(1)) < 65536:
        raise UserError(
            f"--scheduler {address!r} is not a Dask scheduler address: give "
            "[PROTOCOL://]HOST:PORT, e.g. tcp://10.0.0.5:8786"
        )


def _quiet_distributed() -> None:
    """Client-side distributed logs (reconnect attempts, a lost scheduler) off the terminal."""
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]
    for name in ("distributed", "distributed.client", "tornado", *names):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


@contextlib.contextmanager
def local_client(workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` on an embedded local cluster of single-threaded workers.

    Workers are forked (set ``DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD``
    to opt out), ignore Ctrl-C (the client owns an interrupt) and log nothing.

    Args:
        workers: worker processes; default one per core.

    Raises:
        UserError: fewer than one worker, or more than :func:`max_workers`.
    """
    import dask
    from distributed import Client, LocalCluster  # before dask.config.set: loads its defaults

    n = default_workers() if workers is None else workers
    if n < 1:
        raise UserError(f"workers must be at least 1, got {n}")
    check_workers(n)
    _quiet_distributed()
    settings = dask.config.set(
        {
            # The workers' statistical profiler feeds only the dashboard (off here)
            # and samples the case's Python stack every 10 ms: a few per cent.
            "distributed.worker.profile.enabled": False,
            # Each wake-up of a worker's event loop takes the GIL from the case
            # running in its task thread: the loop's blocked-tick monitor (every
            # 20 ms by default), the system monitor (0.5 s, dashboard figures) and
            # the memory monitor (0.1 s) wake far less often here.
            "distributed.admin.tick.interval": "1s",
            "distributed.admin.system-monitor.interval": "5s",
            "distributed.worker.memory.monitor-interval": "1s",
            # Fork: a worker starts in ~0.1 s with the simulator already imported
            # instead of ~1.5-2.5 s for a fresh interpreter (spawn).
            "distributed.worker.multiprocessing-method": dask.config.get(
                "distributed.worker.multiprocessing-method", "spawn"
            )
            if os.environ.get("DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD")
            else "fork",
        }
    )
    with settings, contextlib.ExitStack() as stack:
        # The workers fork while the imports' objects (distributed's included) are
        # frozen, and stay so in each worker: its collections skip them for good.
        with gc_frozen():
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    # no dashboard; the scheduler's small HTTP server takes a free port
                    dashboard_address=":0",
                    scheduler_kwargs={"dashboard": False},
                    # Workers report failures through their tasks (recorded as failed
                    # rows); their own log lines would break the one-line output.
                    silence_logs=logging.CRITICAL,
                    preload=["sim.sweep.cluster"],  # imports the simulator; runs dask_setup
                )
            )
        yield stack.enter_context(Client(cluster))


@contextlib.contextmanager
def dask_client(*, workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: an embedded local cluster, or an existing scheduler.

    Args:
        workers: local worker processes (one thread each); default one per core.
        scheduler: address of a running scheduler (``tcp://HOST:8786``); then
            ``workers`` must be ``None``.

    Raises:
        UserError: both given, or a bad worker count.
        OSError: the scheduler cannot be reached or has no worker within 60 s.
    """
    if scheduler is None:
        with local_client(workers) as client:
            yield client
        return
    from distributed import Client

    if workers is not None:
        raise UserError("give either workers or a scheduler, not both")
    check_scheduler(scheduler)
    _quiet_distributed()
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise OSError(f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            raise OSError(f"the Dask scheduler {scheduler!r} has no workers") from None
        yield client
    finally:
        with contextlib.suppress(Exception):  # a scheduler already gone
            client.close(timeout=5)


def dask_setup(worker: Any) -> None:
    """Dask's preload hook, run in each local worker process at start: ignore Ctrl-C.

    The client owns an interrupt: it keeps the completed rows and closes the
    cluster. The local workers share the terminal's process group, so without
    this each would also get the SIGINT and print a traceback of its own.
    """
    del worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _cancelled(exc: BaseException) -> bool:
    import asyncio
    import concurrent.futures

    return isinstance(exc, asyncio.CancelledError | concurrent.futures.CancelledError) or (
        type(exc).__name__ == "FutureCancelledError"
    )


def dask_rows(
    client: Any,
    cases: Sequence[Case],
    case_fn: CaseFn,
    *,
    batch: int = 1,
    stop: Callable[[], bool] = lambda: False,
    poll_s: float = 0.05,
) -> Iterator[dict[str, Any]]:
    """Rows of ``cases`` computed on ``client``'s workers, as they complete.

    Args:
        client: the Dask client.
        cases: what to compute.
        case_fn: computes one row (picklable).
        batch: cases per task; above 1 each task is
            :func:`sim.sweep.case.run_cases` of one of :func:`~sim.sweep.case.sweep_tasks` (one
            :func:`sim.batch.batch_metrics` call for :func:`run_case`), and its
            rows arrive together.
        stop: polled every ``poll_s`` while waiting; true raises
            ``KeyboardInterrupt`` (an interrupt that a signal handler recorded).
        poll_s: s.

    Raises:
        KeyboardInterrupt: ``stop()`` became true.
        SchedulerLost: a case was cancelled (the scheduler went away); the rows
            yielded so far are complete.
    """
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]  # a rerun in the same client never meets an old key
    if batch > 1:
        chunks = sweep_tasks(cases, batch)
        futures = {
            client.submit(
                run_cases, chunk, case_fn, key=f"cases-{chunk[0].case_id}-{token}", retries=0
            ): chunk
            for chunk in chunks
        }
    else:
        futures = {
            client.submit(case_fn, case, key=f"case-{case.case_id}-{token}", retries=0): case
            for case in cases
        }
    try:
        pending = as_completed(futures)
        while futures:
            if stop():
                raise KeyboardInterrupt
            if not pending.has_ready():
                time.sleep(poll_s)
                continue
            for future in pending.next_batch(block=False):
                yield from _rows_of(future, futures.pop(future))
    finally:
        if futures:
            with contextlib.suppress(Exception):  # the scheduler may be gone
                client.cancel(list(futures))


def _rows_of(future: Any, task: Case | list[Case]) -> list[dict[str, Any]]:
    """The rows of one task (a case, or a batch of cases)."""
    cases = task if isinstance(task, list) else [task]
    try:
        out = future.result()
        rows = out if isinstance(task, list) else [out]
    except Exception as exc:  # e.g. KilledWorker: the task killed every worker it met
        if _cancelled(exc) or future.status == "cancelled":
            raise SchedulerLost("the Dask scheduler went away (cases were cancelled)") from None
        error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        rows = [failed_row(case, error) for case in cases]
    except BaseException as exc:
        if _cancelled(exc):
            raise SchedulerLost("the Dask scheduler went away (cases were cancelled)") from None
        raise
    future.release()
    return rows


__all__ = [
    "SchedulerLost",
    "check_scheduler",
    "check_workers",
    "dask_client",
    "dask_rows",
    "dask_setup",
    "default_workers",
    "local_client",
    "max_workers",
]
