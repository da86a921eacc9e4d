"""The study: one Optuna multi-objective study per controller, trials on Dask.

Sampler: :class:`optuna.samplers.TPESampler`, multivariate, with the travel
constraint (``Trial.set_constraint``, which replaces ``constraints_func`` in
Optuna 5) and the constant liar for trials still in flight. At the trial
counts a 2-core machine affords (tens per controller) NSGA-II would be one or
two generations of a 50-individual population: random search, in effect.
Multi-objective TPE models good and bad points from the first ten random
trials on and concentrates on the front, and its constrained variant ranks
infeasible trials behind every feasible one.

Persistence: one Optuna journal file, ``DIR/study.journal``
(``optuna.storages.journal.JournalFileBackend``), every ask and tell appended
as it happens, so a killed process loses only the trials in flight. Those
stay ``RUNNING`` in the journal and the next run evaluates them again with
the same parameters; then it continues to the requested count.

Reproducibility: the main process asks a batch of ``batch`` trials of each
controller, submits them as futures, tells each as it finishes, and asks the
next batch only once every trial of the batch is told; each batch's sampler
is seeded by ``(seed, controller, first trial number)``. So the parameters
and results of every trial are bit-identical for any worker count, on a
local cluster or a scheduler, in one run or resumed after an interrupt
(trial evaluation is deterministic: one BLAS thread). A larger ``--trials``
continues the same study; it matches a from-scratch run of the larger count
when the earlier count was a multiple of ``batch``. What varies with the
workers is only the order of the journal's records and the wall times.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import logging
import shutil
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from models.errors import UserError
from sim.outputs import sigint_handler
from sim.tune.cluster import Runner, TaskFn, open_runner
from sim.tune.objective import EvalTask, make_task, run_task
from sim.tune.schema import OBJECTIVES, Tune
from sim.tune.spaces import default_point

JOURNAL = "study.journal"
EVALUATIONS = "evaluations"
FINGERPRINT_ATTR = "tune_fingerprint"


class TuneInterrupted(KeyboardInterrupt):
    """The study was interrupted; finished trials are kept (the message says where)."""


def _quiet_optuna() -> Any:
    import optuna

    optuna.logging.set_verbosity(logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


def journal_storage(out_dir: str | Path) -> Any:
    """The study's storage: ``DIR/study.journal``."""
    _quiet_optuna()
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    return JournalStorage(JournalFileBackend(str(Path(out_dir) / JOURNAL)))


def batch_seed(seed: int, controller: str, start: int) -> int:
    """The sampler seed of the batch of ``controller`` whose first trial is ``start``."""
    text = f"{seed}:{controller}:{start}".encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "little")


def make_sampler(seed: int) -> Any:
    """Multi-objective, multivariate TPE with the travel constraint (see the module docstring)."""
    optuna = _quiet_optuna()
    return optuna.samplers.TPESampler(
        seed=seed, multivariate=True, constant_liar=True
    )  # the travel constraint reaches it through Trial.set_constraint (Optuna 5)


def open_study(storage: Any, tune: Tune, controller: str, *, sampler: Any = None) -> Any:
    """Load (or create) ``controller``'s study, refusing one made from another tune file.

    Raises:
        UserError: the study's fingerprint differs from ``tune``'s.
    """
    optuna = _quiet_optuna()
    study = optuna.create_study(
        study_name=controller,
        storage=storage,
        directions=["minimize"] * len(OBJECTIVES),
        sampler=sampler,
        load_if_exists=True,
    )
    mine = tune.fingerprint()
    theirs = study.user_attrs.get(FINGERPRINT_ATTR)
    if theirs is None:
        study.set_user_attr(FINGERPRINT_ATTR, mine)
    elif theirs != mine:
        raise UserError(
            f"the study of {controller} in this folder was made from another tune file "
            "(settings, training roads or search space differ): use another --out, or --force "
            "to start afresh"
        )
    return study


@dataclasses.dataclass(frozen=True)
class TuneReport:
    """What a run of :func:`run_tune` did.

    Attributes:
        out_dir: the output folder.
        target: trials per controller asked for.
        ran: trials evaluated in this run (re-evaluated in-flight ones included).
        complete: ``complete`` trials in the folder, all controllers.
        failed: ``failed`` trials.
        workers: Dask workers (0: in this process).
        startup_s: starting or connecting to the cluster, s.
        wall_s: the trials of this run, after the references, s.
        total_s: everything, s.
        picks: controller -> picked trial number (``None``: no trial qualified).
    """

    out_dir: Path
    target: int
    ran: int
    complete: int
    failed: int
    workers: int
    startup_s: float
    wall_s: float
    total_s: float
    picks: Mapping[str, int | None]

    def summary(self) -> str:
        """One paragraph for the end of the command."""
        where = "in this process" if self.workers == 0 else f"on {self.workers} workers"
        rate = f" ({self.ran / self.wall_s:.2f} trials/s)" if self.ran and self.wall_s > 0 else ""
        picked = ", ".join(
            f"{c} #{n}" if n is not None else f"{c} none" for c, n in self.picks.items()
        )
        return (
            f"{self.complete} trials complete, {self.failed} failed; ran {self.ran} {where} in "
            f"{self.wall_s:.1f} s{rate}, {self.total_s:.1f} s in all; picks: {picked}; wrote "
            f"{self.out_dir}/trials.parquet, pareto.png, tuning.md, league.md, tuned/"
        )


@contextlib.contextmanager
def _folder_lock(out_dir: Path) -> Iterator[None]:
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / ".lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UserError(f"another tune is running on {out_dir}/") from None
        yield


def recover_journal(out_dir: Path) -> None:
    """Undo what a killed run can leave in the journal; only under the folder lock.

    Optuna's journal lock is a symlink its holder removes: a process killed
    while holding it leaves it behind, and the next run would wait 30 s before
    breaking it. The folder lock (``fcntl``, released by the kernel when its
    holder dies) says no other tune uses this folder, so a journal lock found
    now is stale and is removed. A last line cut short by the kill (no line
    end) is cut off: that record's tell did not complete, so its trial stays
    ``RUNNING`` and is evaluated again.
    """
    from optuna.storages.journal._file import LOCK_FILE_SUFFIX, RENAME_FILE_SUFFIX

    journal = out_dir / JOURNAL
    for suffix in (LOCK_FILE_SUFFIX, RENAME_FILE_SUFFIX):
        for stale in out_dir.glob(f"{JOURNAL}{suffix}*"):
            stale.unlink(missing_ok=True)
    try:
        data = journal.read_bytes()
    except FileNotFoundError:
        return
    if data and not data.endswith(b"\n"):
        with open(journal, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def _clear(out_dir: Path) -> None:
    for name in (
        JOURNAL,
        f"{JOURNAL}.lock",
        "trials.parquet",
        "pareto.png",
        "tuning.md",
        "league.md",
        "league.png",
    ):
        (out_dir / name).unlink(missing_ok=True)
    for name in (EVALUATIONS, "tuned"):
        shutil.rmtree(out_dir / name, ignore_errors=True)


class _Interrupt:
    """Ctrl-C deferred to a safe point: between two results, never inside a journal write.

    The first SIGINT sets :attr:`requested`; :meth:`check` then raises
    ``KeyboardInterrupt`` where the loop calls it (after the result in hand is
    told, so a tell is never cut in half and the journal's file lock is never
    left held). A second SIGINT interrupts at once. Outside the main thread
    (no signal handlers there) Ctrl-C keeps Python's default behaviour.
    """

    def __init__(self) -> None:
        self.requested = False

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a Ctrl-C came."""
        if self.requested:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self) -> Iterator[_Interrupt]:
        """Install the handler for the duration of the block (main thread only)."""
        with sigint_handler(self._handler):
            yield self


class EvaluationCache:
    """Reference evaluations (passive, default gains, picks) in ``DIR/evaluations/<hash>.json``.

    The hash covers the controller table and every scenario, so a cached
    result is reused only for exactly the same runs.
    """

    def __init__(self, out_dir: Path) -> None:
        self.dir = out_dir / EVALUATIONS

    @staticmethod
    def digest(task: EvalTask) -> str:
        """16 hex digits of the task's table and scenarios."""
        data = {"table": task.table, "scenarios": [s.describe() for s in task.scenarios]}
        text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    def get(self, task: EvalTask) -> dict[str, Any] | None:
        """The stored result, or ``None``."""
        try:
            return json.loads((self.dir / f"{self.digest(task)}.json").read_text("utf-8"))
        except (OSError, ValueError):
            return None

    def put(self, task: EvalTask, result: Mapping[str, Any]) -> None:
        """Store a result atomically."""
        from sim.outputs import write_text

        write_text(self.dir / f"{self.digest(task)}.json", json.dumps(result) + "\n")


def evaluate_cached(
    runner: Runner,
    cache: EvaluationCache,
    tasks: Sequence[EvalTask],
    progress: Any = None,
    interrupt: _Interrupt | None = None,
) -> dict[tuple[Any, ...], dict[str, Any]]:
    """Results of ``tasks`` by key, from the cache or run (and stored).

    Raises:
        KeyboardInterrupt: ``interrupt`` was requested (after the result in hand is stored).
    """
    results: dict[tuple[Any, ...], dict[str, Any]] = {}
    todo = []
    for task in tasks:
        hit = cache.get(task)
        if hit is not None:
            results[task.key] = hit
        else:
            todo.append(task)
    by_key = {task.key: task for task in todo}
    source = runner.unordered(todo)
    try:
        for result in source:
            key = tuple(result["key"])
            result = {**result, "key": list(key)}
            cache.put(by_key[key], result)
            results[key] = result
            if progress is not None:
                progress.advance(f"{key[0]} {key[1]} {key[2]}: {result['state']}")
            if interrupt is not None:
                interrupt.check()
    finally:
        source.close()
    return results


def reference_tasks(tune: Tune) -> list[EvalTask]:
    """Passive and every controller's default gains, on the training and the holdout roads."""
    tasks = []
    for name in ("passive", *tune.settings.controllers):
        for split, roads in (("train", tune.train), ("holdout", tune.holdout)):
            tasks.append(make_task(("default", name, split), tune.settings, {"name": name}, roads))
    return tasks


def _trial_task(tune: Tune, controller: str, trial: Any) -> EvalTask:
    table = tune.spaces[controller].table(trial.params)
    return make_task(("trial", controller, trial.number), tune.settings, table, tune.train)


def _tell(
    study: Any,
    trial_id: int,
    number: int,
    result: Mapping[str, Any],
    passive: Sequence[Any],
    tune: Tune,
) -> str:
    """Record one finished trial in the journal; returns its state."""
    import optuna

    from sim.tune.objective import score

    handle = optuna.trial.Trial(study, trial_id)
    handle.set_user_attr("wall_s", result["wall_s"])
    handle.set_user_attr("worker", result["worker"])
    handle.set_user_attr("software", result["software"])
    if result["state"] == "complete":
        try:
            s = score(result["metrics"], passive, max_travel=tune.settings.max_travel)
        except ValueError as exc:
            result = {**result, "state": "failed", "error": f"ValueError: {exc}"}
    if result["state"] != "complete":
        handle.set_user_attr("error", result["error"])
        study.tell(number, state=optuna.trial.TrialState.FAIL)
        return "failed"
    for key in ("travel", "constraint", "wk_rms", "tyre_rel"):
        handle.set_user_attr(key, getattr(s, key))
    handle.set_constraint("travel", s.constraint)  # m over max_travel; <= 0 feasible
    study.tell(number, values=[s.comfort, s.road_holding])
    return "complete"


def run_tune(
    tune: Tune,
    out_dir: str | Path,
    *,
    trials: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    force: bool = False,
    show_progress: bool = True,
    task_fn: TaskFn = run_task,
    stop_after: int | None = None,
) -> TuneReport:
    """Run (or continue) the study to ``trials`` per controller and write every output.

    Args:
        tune: what to tune (:func:`sim.tune.schema.load_tune`).
        out_dir: the study folder (created).
        trials: trials per controller (default the file's).
        workers: local Dask workers (default one per core; ``0``: in this process).
        scheduler: an existing Dask scheduler instead.
        client: an existing ``distributed.Client`` instead (tests, notebooks).
        force: delete the folder's study and outputs first.
        show_progress: a progress bar on stderr.
        task_fn: computes one evaluation (default :func:`sim.tune.objective.run_task`).
        stop_after: raise :class:`TuneInterrupted` after this many trials are
            told in this run, as a Ctrl-C would (tests).

    Returns:
        What ran and where it went.

    Raises:
        TuneInterrupted: on Ctrl-C, after the finished trials' table is written.
        UserError: the folder holds a study of another tune file, or is in use.
        ValueError, OSError: a bad worker count, an unreachable scheduler.
    """
    from sim.progress import Progress
    from sim.tune.report import write_outputs, write_trials

    optuna = _quiet_optuna()
    target = tune.settings.trials if trials is None else int(trials)
    if target < 1:
        raise UserError(f"--trials must be at least 1, got {target}")
    out = Path(out_dir)
    start = time.perf_counter()
    with _folder_lock(out), _Interrupt().installed() as interrupt, contextlib.ExitStack() as stack:
        if force:
            _clear(out)
        recover_journal(out)
        storage = journal_storage(out)
        controllers = tune.settings.controllers
        for name in controllers:
            open_study(storage, tune, name)  # refuses a foreign study before anything runs
        cache = EvaluationCache(out)
        runner = stack.enter_context(
            open_runner(workers=workers, scheduler=scheduler, client=client, task_fn=task_fn)
        )
        startup_s = time.perf_counter() - start
        n_workers = runner.workers
        told = 0
        run_start = time.perf_counter()
        try:
            refs = reference_tasks(tune)
            pending = sum(max(target - _finished(optuna, storage, tune, c), 0) for c in controllers)
            progress = Progress(len(refs) + pending, "tune", enabled=show_progress)
            references = evaluate_cached(runner, cache, refs, progress, interrupt)
            passive = references[("default", "passive", "train")]
            if passive["state"] != "complete":
                raise UserError(f"passive failed on the training roads: {passive['error']}")
            run_start = time.perf_counter()
            while True:
                interrupt.check()
                batch: dict[tuple[str, int], tuple[Any, Any, EvalTask]] = {}
                for name in controllers:
                    for study, trial in _next_batch(optuna, storage, tune, name, target):
                        task = _trial_task(tune, name, trial)
                        batch[(name, trial.number)] = (study, trial._trial_id, task)
                if not batch:
                    break
                source = runner.unordered([task for _, _, task in batch.values()])
                try:
                    for result in source:
                        _, name, number = result["key"]
                        study, trial_id, _ = batch[(name, number)]
                        state = _tell(study, trial_id, number, result, passive["metrics"], tune)
                        told += 1
                        progress.advance(f"{name} #{number}: {state}")
                        if stop_after is not None and told >= stop_after:
                            interrupt.requested = True
                        interrupt.check()
                finally:
                    source.close()
            wall_s = time.perf_counter() - run_start
            picks = write_outputs(tune, out, storage, references, runner, cache, interrupt)
        except KeyboardInterrupt:
            frame = write_trials(tune, out, storage)
            done = int((frame["state"] != "running").sum()) if len(frame) else 0
            raise TuneInterrupted(
                f"interrupted: {done} trials finished, kept in {out}/{JOURNAL}; "
                "rerun the same command to continue"
            ) from None
    frame = write_trials(tune, out, storage)
    return TuneReport(
        out_dir=out,
        target=target,
        ran=told,
        complete=int((frame["state"] == "complete").sum()),
        failed=int((frame["state"] == "failed").sum()),
        workers=n_workers,
        startup_s=startup_s,
        wall_s=wall_s if told else 0.0,
        total_s=time.perf_counter() - start,
        picks=picks,
    )


def _with_params(study: Any, tune: Tune, controller: str, trial: Any) -> Any:
    """A trial left in flight, with every parameter (a kill can fall between its creation
    and its last parameter: the missing ones are drawn now, by a sampler seeded from the
    trial number, so this one trial is not the one an uninterrupted run would have had)."""
    import optuna

    space = tune.spaces[controller]
    missing = [p for p in space.params if p.name not in trial.params]
    if not missing:
        return trial
    seeded = open_study(
        study._storage,
        tune,
        controller,
        sampler=make_sampler(batch_seed(tune.settings.seed, controller, trial.number)),
    )
    handle = optuna.trial.Trial(seeded, trial._trial_id)
    for p in missing:
        handle.suggest_float(p.name, p.low, p.high, log=p.log)
    return seeded._storage.get_trial(trial._trial_id)


def _finished(optuna: Any, storage: Any, tune: Tune, controller: str) -> int:
    study = open_study(storage, tune, controller)
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    return len(study.get_trials(deepcopy=False, states=states))


def _next_batch(
    optuna: Any, storage: Any, tune: Tune, controller: str, target: int
) -> list[tuple[Any, Any]]:
    """The trials of ``controller`` to evaluate next: those left in flight, or a new batch.

    Trials a previous run left ``RUNNING`` (interrupted or killed) are
    evaluated again with their parameters before anything new is asked, so
    the sampler sees exactly the history an uninterrupted run would.
    """
    from optuna.distributions import FloatDistribution

    study = open_study(storage, tune, controller)
    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]
    if running:
        return [(study, _with_params(study, tune, controller, t)) for t in running]
    n = len(trials)
    if n >= target:
        return []
    size = tune.settings.batch
    k = min(size - n % size, target - n)
    study = open_study(
        storage,
        tune,
        controller,
        sampler=make_sampler(batch_seed(tune.settings.seed, controller, n)),
    )
    space = tune.spaces[controller]
    if n == 0:  # the first trial is the default gains, where the space holds them
        point = default_point(controller)
        if space.contains(point):
            study.enqueue_trial(point)
    distributions = {p.name: FloatDistribution(p.low, p.high, log=p.log) for p in space.params}
    return [(study, study.ask(distributions)) for _ in range(k)]


__all__ = [
    "JOURNAL",
    "TuneInterrupted",
    "TuneReport",
    "batch_seed",
    "journal_storage",
    "make_sampler",
    "open_study",
    "run_tune",
]
