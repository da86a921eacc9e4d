"""Running one case: a row of inputs, status and flattened metrics."""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from sim.resources import one_blas_thread, software_label
from sim.sweep.grid import Case

CaseFn = Callable[[Case], dict[str, Any]]

BATCH_CASES = 2
"""Cases one sweep task runs together through :func:`sim.batch.batch_metrics`.

A constant, not a share of the pending cases: the same cases then form the
same batches in-process and on any number of workers. Small, because on
MuJoCo a batch of a few cars costs about what its single runs do (measured:
4 cases 2.7 s CPU batched, 2.6-2.7 s one by one), so a batch buys little
there while coarse tasks cost balance across the workers (44 cases in 11
tasks of 4 gave 1.55 on 2 workers); the linear engine gains more from
larger batches (``run_sweep(..., batch=)``)."""

ROW_STATUSES: tuple[str, ...] = ("ok", "failed")


def flatten_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Metrics as one flat row (:func:`sim.metrics.flat_row`): ``susp_defl_rms_FL``, ..."""
    from sim.metrics import flat_row

    return flat_row(metrics)


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _row(
    case: Case, status: str, error: str | None, wall_s: float, worker: str | None
) -> dict[str, Any]:
    """A case's row; ``software`` is this process's when it ran here (``worker`` given),
    ``None`` for a row the client writes for a task its workers lost."""
    s = case.scenario
    return {
        "case_id": case.case_id,
        **case.inputs,
        "engine": s.engine,
        "duration": s.duration,
        "status": status,
        "error": error,
        "wall_s": wall_s,
        "worker": worker,
        "software": software_label() if worker is not None else None,  # a cluster may mix
    }


def failed_row(
    case: Case, error: str, *, wall_s: float = math.nan, worker: str | None = None
) -> dict[str, Any]:
    """The row of a case that did not complete, with its one-line ``error``.

    Args:
        case: the case.
        error: ``"ExceptionType: message"``.
        wall_s: time it ran, s (NaN when unknown, e.g. its workers died; stored as
            JSON ``null``).
        worker: ``host:pid`` where it failed (``None``: not on a worker; the row's
            ``software`` is then ``None`` too, as nothing says what it ran on).
    """
    return _row(case, "failed", error, wall_s, worker)


def is_row(data: Any, case_id: str) -> bool:
    """Whether parsed JSON is a row of case ``case_id`` (a row file that is not is absent).

    A row is a mapping with this ``case_id``, a known ``status`` and, when
    ``ok``, a metric (``body_acc_wk_rms``) that is a number.
    """
    if not isinstance(data, Mapping) or data.get("case_id") != case_id:
        return False
    if data.get("status") not in ROW_STATUSES:
        return False
    if data["status"] == "ok":
        wk = data.get("body_acc_wk_rms")
        return isinstance(wk, int | float) and not isinstance(wk, bool)
    return True


def run_case(case: Case) -> dict[str, Any]:
    """Simulate one case and return its row (never raises on a failing case).

    Returns:
        The case's inputs, ``engine``, ``duration`` (s), ``status`` (``ok`` or
        ``failed``), ``error`` (``None`` or ``"ExceptionType: message"``),
        ``wall_s`` (s), ``worker`` (``host:pid``) and every metric of
        :func:`sim.metrics.trajectory_metrics`, flattened.
    """
    from sim.metrics import trajectory_metrics
    from sim.scenario import simulate

    start = time.perf_counter()
    try:
        with one_blas_thread():
            traj = simulate(case.scenario)
            metrics = trajectory_metrics(traj, settle=case.scenario.settle)
    except Exception as exc:  # a raising case is a result, not a crash of the sweep
        return failed_row(case, _error(exc), wall_s=_since(start), worker=_worker_name())
    return _row(case, "ok", None, _since(start), _worker_name()) | flatten_metrics(metrics)


def batches(cases: Sequence[Case], batch: int) -> list[list[Case]]:
    """``cases`` cut into the tasks of a sweep: ``batch`` consecutive cases each, except
    that the last ``2 * batch`` to ``3 * batch - 1`` cases (what is left after whole
    batches) are tasks of one case.

    Short last tasks balance the workers at the end of a sweep (with tasks of
    ``batch`` cases one worker would idle for up to a task while another
    finishes). A pure function of the cases, so the serial run and every
    cluster compute the same batches (and the same numbers).
    """
    cases = list(cases)
    if batch <= 1:
        return [[case] for case in cases]
    split = max(len(cases) - 2 * batch, 0) // batch * batch
    head = [cases[i : i + batch] for i in range(0, split, batch)]
    return head + [[case] for case in cases[split:]]


def batch_order(cases: Sequence[Case]) -> list[Case]:
    """``cases`` in the order a sweep batches them: those that can share a lockstep
    group and one stacked controller and damper call (engine, timestep, duration,
    control rate, controller, damper, topology) next to each other, grid order
    within; a pure function of the cases, so a batch does not depend on where it runs."""

    def key(case: Case) -> tuple:
        s = case.scenario
        return (s.engine, s.timestep, s.duration, s.control_rate, s.controller, s.damper,
                s.topology, case.index)  # fmt: skip

    return sorted(cases, key=key)


def sweep_tasks(cases: Sequence[Case], batch: int) -> list[list[Case]]:
    """The tasks a sweep of ``cases`` runs, in-process or on a cluster: the cases in
    :func:`batch_order` cut by :func:`batches` (``batch`` 1: one case a task, grid order)."""
    return batches(batch_order(cases) if batch > 1 else cases, batch)


def run_cases(cases: Sequence[Case], case_fn: CaseFn | None = None) -> list[dict[str, Any]]:
    """Rows of several cases: one :func:`sim.batch.batch_metrics` call (metrics only).

    Each row is :func:`run_case`'s for that case (the same metrics, to
    1e-12 relative; bit for bit on MuJoCo, tested); ``wall_s`` is the batch's
    time shared equally among its cases. A case that fails is a failed row,
    the others run on.

    Args:
        cases: what to run (cases of another timestep or duration run as
            another lockstep group inside the batch).
        case_fn: ``None`` (or :func:`run_case`): the batch; any other function
            is called case by case (a sweep's custom ``case_fn``).
    """
    if case_fn is not None and case_fn is not run_case:
        return [case_fn(case) for case in cases]
    from sim.batch import batch_metrics

    start = time.perf_counter()
    try:
        with one_blas_thread():
            results = batch_metrics([case.scenario for case in cases])
    except Exception as exc:  # a batch that cannot start at all: each case on its own
        del exc
        return [run_case(case) for case in cases]
    wall_s = _since(start) / max(len(cases), 1)
    worker = _worker_name()
    return [
        failed_row(case, _error(r), wall_s=wall_s, worker=worker)
        if isinstance(r, Exception)
        else _row(case, "ok", None, wall_s, worker) | flatten_metrics(r)
        for case, r in zip(cases, results, strict=True)
    ]


def _error(exc: BaseException) -> str:
    """``"ExceptionType: message"`` on one line."""
    message = " ".join(str(exc).split()) or "(no message)"
    return f"{type(exc).__name__}: {message}"


def _since(start: float) -> float:
    return time.perf_counter() - start
