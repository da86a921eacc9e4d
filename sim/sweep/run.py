"""Running a sweep: what is pending, where it runs, what an interrupt keeps."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from models.errors import UserError
from sim.outputs import sigint_handler
from sim.resources import gc_frozen
from sim.sweep.case import BATCH_CASES, CaseFn, run_case, run_cases, sweep_tasks
from sim.sweep.cluster import SchedulerLost, check_workers, dask_client, dask_rows
from sim.sweep.grid import Case, Sweep
from sim.sweep.league import software_sets, write_league
from sim.sweep.store import ResultStore, folder_lock, prepare_writer


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was interrupted; completed cases are kept (the message says where)."""


@dataclasses.dataclass(frozen=True)
class SweepReport:
    """What a sweep did.

    Attributes:
        out_dir: the output folder.
        total: cases in the sweep.
        ran: cases computed in this run.
        skipped: cases already ``ok`` on disk, not recomputed.
        ok: cases ``ok`` after the run.
        failed: cases ``failed`` after the run.
        workers: Dask workers used (0: in-process).
        startup_s: connecting to or starting the cluster, s.
        wall_s: running the cases, after start-up, s.
        league_markdown: the league table.
        software: the software sets the rows were made with
            (:func:`~sim.sweep.league.software_sets`; more than one: a cluster of
            mixed releases).
    """

    out_dir: Path
    total: int
    ran: int
    skipped: int
    ok: int
    failed: int
    workers: int
    startup_s: float
    wall_s: float
    league_markdown: str
    software: tuple[str, ...] = ()

    def summary(self) -> str:
        """One paragraph for the end of the command."""
        head = f"{self.total} cases: {self.ok} ok, {self.failed} failed; "
        tail = f"; wrote {self.out_dir}/results.parquet, league.md, league.png"
        if len(self.software) > 1:
            tail += (
                f"; warning: the rows were made with {len(self.software)} different "
                "software sets (Python, MuJoCo, numpy, SciPy: see league.md)"
            )
        if self.ran == 0:
            return f"{head}nothing to run ({self.skipped} already done){tail}"
        where = "in-process" if self.workers == 0 else f"on {self.workers} workers"
        return (
            f"{head}ran {self.ran} ({self.skipped} already done) {where} in {self.wall_s:.1f} s "
            f"+ {self.startup_s:.1f} s start-up ({self.ran / self.wall_s:.2f} cases/s){tail}"
        )


class InterruptGuard:
    """Records every SIGINT, so that none is lost.

    Python raises ``KeyboardInterrupt`` wherever the main thread happens to
    be; inside a garbage-collector callback (distributed registers one) or a
    ``__del__`` it is printed as "Exception ignored" and dropped. The guard's
    handler sets :attr:`hit` first; while :attr:`deferred` it raises nothing
    (the sweep's loop polls :attr:`hit`), otherwise it raises
    ``KeyboardInterrupt`` as usual.
    """

    def __init__(self) -> None:
        self.hit = 0
        self.deferred = False

    def _handler(self, signum: int, frame: Any) -> None:
        del signum, frame
        self.hit += 1
        if not self.deferred:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self) -> Iterator[InterruptGuard]:
        """Install the handler for the block (main thread only; elsewhere a no-op)."""
        with sigint_handler(self._handler):
            yield self


TABLE_SHARE = 20.0
"""Seconds between two rewrites of the running table per second one rewrite took:
at most 5 % of the client's time goes to the table, however many rows it holds."""


def _serial_rows(cases: Sequence[Case], case_fn: CaseFn, batch: int) -> Iterator[dict[str, Any]]:
    if batch <= 1:
        for case in cases:
            yield case_fn(case)
        return
    for chunk in sweep_tasks(cases, batch):
        yield from run_cases(chunk, case_fn)


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    force: bool = False,
    case_fn: CaseFn = run_case,
    batch: int | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    show_progress: bool = True,
    table_interval_s: float = 1.0,
    league_md: str | Path | None = None,
) -> SweepReport:
    """Run every case not yet done and write the results and the league table.

    Args:
        sweep: what to run (:func:`load_sweep`).
        out_dir: output folder (created, and locked while the sweep runs).
        workers: local Dask worker processes (default one per core, at most
            :func:`~sim.sweep.cluster.max_workers`); ``0`` runs the cases in
            this process without Dask.
        scheduler: address of an existing Dask scheduler instead.
        client: an existing ``distributed.Client`` instead (for tests and notebooks).
        force: recompute cases already ``ok``.
        case_fn: computes one row (a picklable top-level function; default :func:`run_case`).
        batch: cases per task (in-process: per call): default
            :data:`~sim.sweep.case.BATCH_CASES` for :func:`run_case`, whose
            tasks then run their cases through one :func:`sim.batch.batch_metrics`
            call, and 1 for any other ``case_fn``. An interrupt keeps every
            finished task's rows; a task in flight is run again on resume.
        on_row: called with each new row after it is stored.
        show_progress: draw a progress bar on stderr.
        table_interval_s: rewrite ``results.parquet`` at most this often while
            running, s (always at the end and on interrupt); less often where a
            rewrite takes longer than ``1 / TABLE_SHARE`` of it (a large sweep);
            0 rewrites it after every row.
        league_md: also write the league table to this path.

    Returns:
        What ran and where it went.

    Raises:
        SweepInterrupted: on Ctrl-C (every time), after the table is written.
        SchedulerLost: the scheduler went away; the finished rows are kept.
        UserError: a bad worker count, the folder locked by another sweep.
        OSError: an unreachable scheduler.
    """
    check_workers(workers)
    if batch is None:
        batch = BATCH_CASES if case_fn is run_case else 1
    if batch < 1:
        raise UserError(f"batch must be at least 1 case, got {batch}")
    prepare_writer()
    # gc_frozen: the imports' objects out of every collection of the sweep (its
    # last table write met one of 0.16 s) and of its local workers'.
    with folder_lock(out_dir), gc_frozen():
        return _run_locked(
            sweep,
            ResultStore(out_dir),
            workers=workers,
            scheduler=scheduler,
            client=client,
            force=force,
            case_fn=case_fn,
            batch=batch,
            on_row=on_row,
            show_progress=show_progress,
            table_interval_s=table_interval_s,
            league_md=league_md,
        )


def _run_locked(sweep: Sweep, store: ResultStore, **kw: Any) -> SweepReport:
    ids = [case.case_id for case in sweep.cases]
    store.check_paths(ids)
    rows = {} if kw["force"] else store.load(ids)
    pending = [case for case in sweep.cases if rows.get(case.case_id, {}).get("status") != "ok"]
    if rows:
        store.write_table([rows[cid] for cid in ids if cid in rows])
    start = time.perf_counter()
    guard = InterruptGuard()
    with guard.installed(), contextlib.ExitStack() as stack:
        client = kw["client"]
        in_process = client is None and kw["workers"] == 0 and kw["scheduler"] is None
        n_workers = 0
        guard.deferred = not in_process
        if not pending or in_process:
            source = _serial_rows(pending, kw["case_fn"], kw["batch"])
        else:
            if client is None:
                client = stack.enter_context(
                    dask_client(workers=kw["workers"], scheduler=kw["scheduler"])
                )
            n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
            source = dask_rows(
                client, pending, kw["case_fn"], batch=kw["batch"], stop=lambda: guard.hit > 0
            )
        startup_s = time.perf_counter() - start
        ran = _consume(sweep, store, rows, pending, source, guard, kw)
        wall_s = time.perf_counter() - start - startup_s
    final = [rows[cid] for cid in ids if cid in rows]
    store.write_table(final)
    if guard.hit:  # a Ctrl-C after the last row, while the cluster closed: still one
        raise SweepInterrupted(_kept("interrupted", final, len(ids), store.out_dir))
    markdown = write_league(final, store.out_dir, title=sweep.source, league_md=kw["league_md"])
    software = tuple(software_sets(r.get("software") for r in final))
    n_ok = sum(1 for r in final if r["status"] == "ok")
    return SweepReport(
        out_dir=store.out_dir,
        total=len(ids),
        ran=ran,
        skipped=len(sweep.cases) - len(pending),
        ok=n_ok,
        failed=len(final) - n_ok,
        workers=n_workers,
        startup_s=startup_s,
        wall_s=wall_s,
        league_markdown=markdown,
        software=software,
    )


def _kept(what: str, rows: Sequence[dict[str, Any]], total: int, out_dir: Path) -> str:
    """The one line a stopped sweep ends with: what stopped it and what it kept."""
    done = sum(1 for r in rows if r["status"] == "ok")
    return (
        f"{what}: {done} of {total} cases done, kept in {out_dir}/; "
        "rerun the same command to finish"
    )


def _consume(
    sweep: Sweep,
    store: ResultStore,
    rows: dict[str, dict[str, Any]],
    pending: Sequence[Case],
    source: Iterator[dict[str, Any]],
    guard: InterruptGuard,
    kw: dict[str, Any],
) -> int:
    """Store each row of ``source`` as it arrives; returns how many arrived."""
    from sim.progress import Progress

    ids = [case.case_id for case in sweep.cases]
    labels = {case.case_id: case.label for case in pending}
    progress = Progress(len(pending), "sweep", enabled=kw["show_progress"] and bool(pending))
    last_table = time.perf_counter()
    table_gap = kw["table_interval_s"]
    in_flight: dict[str, Any] | None = None
    ran = 0

    def keep_and_say(what: str) -> str:
        if in_flight is not None and store.row_path(in_flight["case_id"]).exists():
            rows[in_flight["case_id"]] = in_flight  # interrupted just after its rename
        kept = [rows[cid] for cid in ids if cid in rows]
        store.write_table(kept)
        return _kept(what, kept, len(ids), store.out_dir)

    try:
        for row in source:
            in_flight = row
            store.put(row)
            rows[row["case_id"]] = row
            in_flight = None
            ran += 1
            if time.perf_counter() - last_table >= table_gap:
                started = time.perf_counter()
                store.write_table([rows[cid] for cid in ids if cid in rows])
                last_table = time.perf_counter()
                # The table grows with the sweep: rewriting it must not crowd out
                # the client's other work (a few per cent of its time at most).
                if table_gap > 0.0:  # 0: after every row, as asked
                    table_gap = max(kw["table_interval_s"], TABLE_SHARE * (last_table - started))
            progress.advance(f"{labels[row['case_id']]}: {row['status']}")
            if kw["on_row"] is not None:
                kw["on_row"](row)
            if guard.hit:
                raise KeyboardInterrupt
        if guard.hit:  # an interrupt that Python dropped still interrupts
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        guard.deferred = True  # a further Ctrl-C while the table is written is recorded only
        source.close()  # cancels what is still queued on the cluster
        raise SweepInterrupted(keep_and_say("interrupted")) from None
    except SchedulerLost as exc:
        source.close()
        raise SchedulerLost(keep_and_say(str(exc))) from None
    return ran
