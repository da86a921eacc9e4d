"""Where evaluations run: a Dask cluster (local or given) or this process.

The cluster itself comes from :func:`sim.sweep.dask_client` (an embedded
local cluster with forked, Ctrl-C-ignoring workers, or an existing
scheduler); this module only maps evaluations onto it and yields their
results as they finish.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from models.errors import UserError
from sim.tune.objective import EvalTask, run_task

TaskFn = Callable[[EvalTask], dict[str, Any]]


class Runner:
    """Runs evaluations on ``client``'s workers, or here when ``client`` is ``None``.

    Args:
        client: a ``distributed.Client`` or ``None`` (in this process, in order).
        task_fn: computes one result (a picklable top-level function).
    """

    def __init__(self, client: Any = None, *, task_fn: TaskFn = run_task) -> None:
        self.client = client
        self.task_fn = task_fn

    @property
    def workers(self) -> int:
        """Dask workers (0: this process)."""
        if self.client is None:
            return 0
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def unordered(self, tasks: Sequence[EvalTask]) -> Iterator[dict[str, Any]]:
        """Results of ``tasks`` as they finish (in task order in this process).

        A task whose worker died every time it was tried (Dask's
        ``KilledWorker``) gives a ``failed`` result; closing the iterator
        early (an interrupt) cancels what is still queued.
        """
        if self.client is None:
            for task in tasks:
                yield self.task_fn(task)
            return
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]  # a rerun in the same client never meets an old key
        futures = {
            self.client.submit(
                self.task_fn, task, key=f"tune-{token}-{i}", pure=False, retries=0
            ): task
            for i, task in enumerate(tasks)
        }
        try:
            for future in as_completed(futures):
                task = futures.pop(future)
                try:
                    result = future.result()
                except Exception as exc:  # e.g. KilledWorker
                    message = " ".join(str(exc).split())
                    result = {
                        "key": task.key,
                        "state": "failed",
                        "error": f"{type(exc).__name__}: {message}",
                        "metrics": None,
                        "wall_s": float("nan"),
                        "worker": None,
                        "software": None,
                    }
                future.release()
                yield result
        finally:
            if futures:
                self.client.cancel(list(futures))


@contextlib.contextmanager
def open_runner(
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    task_fn: TaskFn = run_task,
) -> Iterator[Runner]:
    """A :class:`Runner`: a local cluster (default), a scheduler, a client, or here (``workers=0``).

    Raises:
        ValueError: a negative worker count, or both ``workers`` and ``scheduler``.
        OSError: the scheduler cannot be reached.
    """
    if workers is not None and workers < 0:
        raise UserError(f"workers must be 0 (in this process) or more, got {workers}")
    if client is not None or (workers == 0 and scheduler is None):
        yield Runner(client, task_fn=task_fn)
        return
    from sim.sweep import dask_client

    with dask_client(workers=workers, scheduler=scheduler) as dask:
        yield Runner(dask, task_fn=task_fn)


__all__ = ["Runner", "open_runner"]
