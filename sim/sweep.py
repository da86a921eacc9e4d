"""Sweeps: a grid of scenarios run on Dask, a results table and a controller league.

A sweep file names the settings every case shares, the grid (the cartesian
product of its lists) and optional vehicle overrides. Everything is checked
before any case runs: an unknown key, an empty grid, an unknown controller,
damper or road class, or a case that is not a valid :class:`Scenario` is a
``ValueError`` naming the problem.

Example (``sweeps/iso_roads.toml``)::

    [sweep]
    duration = 10.0  # s
    engine = "mujoco"  # or "linear"
    # timestep = 0.001     # s
    # control_rate = 1000.0  # Hz
    # settle = 2.0         # s, metrics ignore t < settle
    # correlation = 0.0    # left/right ISO 8608 track coherence, 0..1

    [grid]  # lists; every combination is one case
    controller = ["passive", "fuzzy", "skyhook", "add", "lqr"]
    damper = ["ideal", "clipped", "mr"]  # default ["ideal"]
    road_class = ["A", "B", "C", "D"]
    speed = [20.0]  # m/s, default [20.0]
    seed = [0, 1]  # default [0]

    [vehicle]  # VehicleParams overrides; a list joins the grid
    m_body = [876.0, 1000.0]

Every case drives an ISO 8608 road (``dx`` = 0.05 m). ``passive`` and
``lqr`` ignore the damper axis and run once per road case: ``passive`` has no
controllable force (recorded damper ``none``; run with the ``ideal`` mode,
which passes its zero command through), ``lqr`` is an ideal actuator
(recorded damper ``ideal``).

Output folder::

    DIR/cases/<case_id>.json   one row per completed case, written atomically
                               as the case arrives
    DIR/results.parquet        every row of this sweep, rewritten atomically
                               (at most every ``table_interval_s`` and at the end)
    DIR/league.md, league.png  controllers x road classes

A case id is a hash of the case's canonical scenario, so a rerun skips the
cases already ``ok``, retries the ``failed`` ones, and ``force=True``
recomputes all. A case that raises is recorded as ``failed`` with its message;
a worker that dies mid-case is retried by Dask on another worker (the
scheduler's ``distributed.scheduler.allowed-failures``, default 3).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import logging
import math
import os
import signal
import socket
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from controllers.registry import CONTROLLER_NAMES
from models.conventions import CORNERS
from models.damper import DAMPER_MODES
from models.params import VehicleParams
from models.schema import read_toml
from sim.road import ISO8608_CLASSES
from sim.scenario import Scenario

SWEEP_KEYS: tuple[str, ...] = (
    "duration",
    "engine",
    "timestep",
    "control_rate",
    "settle",
    "correlation",
)
"""Keys of ``[sweep]``: the settings every case shares (``correlation`` goes to the road)."""

GRID_KEYS: tuple[str, ...] = ("controller", "damper", "road_class", "speed", "seed")
"""Keys of ``[grid]``; ``controller`` and ``road_class`` are required."""

GRID_DEFAULTS: dict[str, list[Any]] = {"damper": ["ideal"], "speed": [20.0], "seed": [0]}

FIXED_ACTUATOR: dict[str, tuple[str, str]] = {
    "passive": ("none", "ideal"),
    "lqr": ("ideal", "ideal"),
}
"""Controllers that ignore the damper axis: name -> (damper recorded, damper mode run)."""

ROAD_DX = 0.05  # m, ISO 8608 profile spacing

ROAD_COLUMNS: tuple[str, ...] = ("road_class", "speed", "seed")
INPUT_COLUMNS: tuple[str, ...] = ("controller", "damper", *ROAD_COLUMNS)

CaseFn = Callable[["Case"], dict[str, Any]]


# --------------------------------------------------------------------------- the grid


@dataclasses.dataclass(frozen=True)
class Case:
    """One point of the grid.

    Attributes:
        case_id: 16 hex digits, a hash of the canonical scenario (stable across runs).
        index: position in grid order.
        inputs: the grid point: ``controller``, ``damper`` (as recorded),
            ``road_class``, ``speed`` (m/s), ``seed`` and every ``[vehicle]`` key.
        scenario: the validated scenario the case runs.
    """

    case_id: str
    index: int
    inputs: Mapping[str, Any]
    scenario: Scenario

    @property
    def label(self) -> str:
        """Short human-readable name (:func:`case_label`)."""
        return case_label(self.inputs)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep.

    Attributes:
        source: where it came from (a file name or ``"<mapping>"``), for titles.
        settings: the ``[sweep]`` table with defaults filled in.
        vehicle_keys: the ``[vehicle]`` keys (input columns of every row).
        cases: every case, in grid order (road case major).
    """

    source: str
    settings: Mapping[str, Any]
    vehicle_keys: tuple[str, ...]
    cases: tuple[Case, ...]


def case_id(scenario: Scenario) -> str:
    """Stable id of a scenario: 16 hex digits of the SHA-256 of its canonical JSON.

    The label (``name``) is left out; vehicle parameters enter only where they
    differ from the paper's, so an override equal to the default changes nothing.
    """
    canonical = scenario.describe()
    canonical.pop("name")
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _table(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ValueError(f"[{key}] must be a table, got {value!r}")
    return value


def _unknown(section: str, table: Mapping[str, Any], known: Sequence[str]) -> None:
    for key in table:
        if key not in known:
            raise ValueError(f"unknown key {key!r} in [{section}] (known: {', '.join(known)})")


def _axis(section: str, key: str, value: Any) -> list[Any]:
    if not isinstance(value, list):
        raise ValueError(f"[{section}] {key} must be a list, got {value!r}")
    if not value:
        raise ValueError(f"[{section}] {key} is an empty list")
    return value


def _check_names(key: str, values: list[Any], valid: Sequence[str]) -> None:
    for v in values:
        if v not in valid:
            raise ValueError(f"[grid] {key}: unknown {v!r} (valid: {', '.join(valid)})")


def _settings(table: Mapping[str, Any]) -> dict[str, Any]:
    """The ``[sweep]`` table, checked by a probe scenario, with defaults filled in."""
    _unknown("sweep", table, SWEEP_KEYS)
    top = {k: v for k, v in table.items() if k != "correlation"}
    road: dict[str, Any] = {"type": "iso8608"}
    if "correlation" in table:
        road["correlation"] = table["correlation"]
    try:
        probe = Scenario.from_mapping({**top, "road": road})
    except ValueError as exc:
        raise ValueError(f"[sweep] {str(exc).removeprefix('[road] ')}") from None
    return {
        "engine": probe.engine,
        "duration": probe.duration,
        "timestep": probe.timestep,
        "control_rate": probe.control_rate,
        "settle": probe.settle,
        "correlation": probe.road["correlation"],
    }


def sweep_from_mapping(data: Mapping[str, Any], *, source: str = "<mapping>") -> Sweep:
    """Validate a parsed sweep file and expand its grid.

    Args:
        data: the parsed TOML (tables ``sweep``, ``grid``, ``vehicle``).
        source: a name for titles and messages.

    Returns:
        The sweep with every case validated.

    Raises:
        ValueError: naming the problem (unknown key, empty grid or list, a list
            that is not a list, unknown name, a repeated case, an invalid case).
    """
    _unknown("top level", data, ("sweep", "grid", "vehicle"))
    settings = _settings(_table(data, "sweep"))

    grid = _table(data, "grid")
    if not grid:
        raise ValueError("the [grid] is empty: it needs at least controller and road_class lists")
    _unknown("grid", grid, GRID_KEYS)
    for key in ("controller", "road_class"):
        if key not in grid:
            raise ValueError(f"[grid] needs a {key} list")
    axes = {key: _axis("grid", key, grid[key]) for key in grid}
    axes = {**{k: list(v) for k, v in GRID_DEFAULTS.items()}, **axes}
    _check_names("controller", axes["controller"], CONTROLLER_NAMES)
    _check_names("damper", axes["damper"], DAMPER_MODES)
    _check_names("road_class", axes["road_class"], tuple(ISO8608_CLASSES))

    vehicle = _table(data, "vehicle")
    _unknown("vehicle", vehicle, VehicleParams.field_names())
    vehicle_fixed = {k: v for k, v in vehicle.items() if not isinstance(v, list)}
    vehicle_axes = {k: _axis("vehicle", k, v) for k, v in vehicle.items() if isinstance(v, list)}

    road_axes = {k: axes[k] for k in ROAD_COLUMNS} | vehicle_axes
    cases: list[Case] = []
    seen: set[str] = set()
    with one_blas_thread():  # validating builds controllers, some cached per process
        for point in itertools.product(*road_axes.values()):
            road_point = dict(zip(road_axes, point, strict=True))
            overrides = vehicle_fixed | {k: road_point.pop(k) for k in vehicle_axes}
            for controller in axes["controller"]:
                fixed = FIXED_ACTUATOR.get(controller)
                for recorded, mode in [fixed] if fixed else [(d, d) for d in axes["damper"]]:
                    case = _make_case(settings, controller, recorded, mode, road_point, overrides)
                    if case.case_id in seen:
                        raise ValueError(f"the grid repeats case {case.label}")
                    seen.add(case.case_id)
                    cases.append(dataclasses.replace(case, index=len(cases)))
    return Sweep(source=source, settings=settings, vehicle_keys=tuple(vehicle), cases=tuple(cases))


def one_blas_thread():
    """A context in which BLAS runs on one thread.

    Every case is computed this way, wherever it runs (Dask workers have one
    BLAS thread anyway; this process may not), so that a case's metrics are
    the same bits in-process and on any worker: a multi-threaded BLAS sums in
    another order. The cases' matrices are tiny, so nothing is lost.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def case_label(inputs: Mapping[str, Any]) -> str:
    """Short human-readable name of a grid point, e.g. ``fuzzy/mr C 20m/s s0 m_body=900``."""
    extra = "".join(f" {k}={inputs[k]}" for k in inputs if k not in INPUT_COLUMNS)
    return (
        f"{inputs['controller']}/{inputs['damper']} {inputs['road_class']} "
        f"{inputs['speed']:g}m/s s{inputs['seed']}{extra}"
    )


def _make_case(
    settings: Mapping[str, Any],
    controller: str,
    recorded: str,
    mode: str,
    road_point: Mapping[str, Any],
    overrides: Mapping[str, Any],
) -> Case:
    """One validated case (``index`` 0; the caller numbers it)."""
    raw = {"controller": controller, "damper": recorded, **road_point, **overrides}
    top = {k: v for k, v in settings.items() if k != "correlation"}
    road = {"type": "iso8608", **road_point, "correlation": settings["correlation"], "dx": ROAD_DX}
    mapping = {**top, "name": "", "controller": controller, "damper": mode, "road": road}
    try:
        scenario = Scenario.from_mapping({**mapping, "vehicle": dict(overrides)})
    except ValueError as exc:
        raise ValueError(f"case {case_label(raw)}: {exc}") from None
    inputs = {
        "controller": controller,
        "damper": recorded,
        **{k: scenario.road[k] for k in ROAD_COLUMNS},
        **{k: getattr(scenario.vehicle, k) for k in overrides},
    }
    label = case_label(inputs)
    return Case(case_id(scenario), 0, inputs, dataclasses.replace(scenario, name=label))


def load_sweep(path: str | Path) -> Sweep:
    """Read, validate and expand a sweep file.

    Raises:
        ValueError: missing file, bad TOML or a bad sweep (the file is named).
    """
    data = read_toml(path, kind="sweep")
    try:
        return sweep_from_mapping(data, source=str(path))
    except ValueError as exc:
        raise ValueError(f"sweep file {str(path)!r}: {exc}") from None


# --------------------------------------------------------------------------- one case


def flatten_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Metrics as one flat row: per-corner dicts become ``<metric>_<corner>`` columns.

    ``{"susp_defl_rms": {"FL": x, ...}}`` gives ``susp_defl_rms_FL`` = x, corners
    in :data:`models.conventions.CORNERS` order.
    """
    flat: dict[str, Any] = {}
    for key, value in metrics.items():
        if isinstance(value, Mapping):
            flat.update({f"{key}_{corner}": value[corner] for corner in CORNERS})
        else:
            flat[key] = value
    return flat


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _row(
    case: Case, status: str, error: str | None, wall_s: float, worker: str | None
) -> dict[str, Any]:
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
    }


def failed_row(
    case: Case, error: str, *, wall_s: float = math.nan, worker: str | None = None
) -> dict[str, Any]:
    """The row of a case that did not complete, with its one-line ``error``.

    Args:
        case: the case.
        error: ``"ExceptionType: message"``.
        wall_s: time it ran, s (NaN when unknown, e.g. its workers died).
        worker: ``host:pid`` where it failed (``None``: not on a worker).
    """
    return _row(case, "failed", error, wall_s, worker)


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
        message = " ".join(str(exc).split()) or "(no message)"
        error = f"{type(exc).__name__}: {message}"
        return failed_row(case, error, wall_s=_since(start), worker=_worker_name())
    return _row(case, "ok", None, _since(start), _worker_name()) | flatten_metrics(metrics)


def _since(start: float) -> float:
    return time.perf_counter() - start


# --------------------------------------------------------------------------- the store


class ResultStore:
    """Rows of one output folder: ``DIR/cases/<id>.json`` and ``DIR/results.parquet``.

    Each row file is written atomically as its case completes, so an
    interrupted sweep keeps every completed case; the parquet table is rebuilt
    from the rows in memory (atomically) whenever :meth:`write_table` runs.
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.case_dir = self.out_dir / "cases"
        self.table_path = self.out_dir / "results.parquet"

    def row_path(self, cid: str) -> Path:
        """The row file of case ``cid``."""
        return self.case_dir / f"{cid}.json"

    def load(self, case_ids: Sequence[str]) -> dict[str, dict[str, Any]]:
        """Rows already on disk for ``case_ids`` (an unreadable row file counts as absent)."""
        rows = {}
        for cid in case_ids:
            try:
                rows[cid] = json.loads(self.row_path(cid).read_text("utf-8"))
            except (OSError, ValueError):
                continue
        return rows

    def put(self, row: Mapping[str, Any]) -> Path:
        """Write one row file atomically."""
        from sim.outputs import write_text

        return write_text(self.row_path(row["case_id"]), json.dumps(row) + "\n")

    def write_table(self, rows: Sequence[Mapping[str, Any]]) -> Path:
        """Rewrite ``results.parquet`` atomically from ``rows``."""
        from sim.outputs import write_atomic

        frame = rows_frame(rows)
        return write_atomic(
            self.table_path, lambda f: frame.to_parquet(f, index=False), binary=True
        )


def rows_frame(rows: Sequence[Mapping[str, Any]]):
    """A ``pandas.DataFrame`` of rows: inputs, status columns, then metrics (first-seen order)."""
    import pandas as pd

    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    return pd.DataFrame.from_records(list(rows), columns=list(columns))


# --------------------------------------------------------------------------- running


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

    def summary(self) -> str:
        """One paragraph for the end of the command."""
        head = f"{self.total} cases: {self.ok} ok, {self.failed} failed; "
        tail = f"; wrote {self.out_dir}/results.parquet, league.md, league.png"
        if self.ran == 0:
            return f"{head}nothing to run ({self.skipped} already done){tail}"
        where = "in-process" if self.workers == 0 else f"on {self.workers} workers"
        return (
            f"{head}ran {self.ran} ({self.skipped} already done) {where} in {self.wall_s:.1f} s "
            f"+ {self.startup_s:.1f} s start-up ({self.ran / self.wall_s:.2f} cases/s){tail}"
        )


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def dask_client(*, workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: an embedded local cluster, or an existing scheduler.

    Args:
        workers: local worker processes (one thread each); default one per core.
        scheduler: address of a running scheduler (``tcp://HOST:8786``); then
            ``workers`` must be ``None``.

    Raises:
        ValueError: both given, or fewer than one worker.
        OSError: the scheduler cannot be reached or has no worker within 60 s.
    """
    import dask
    from distributed import Client, LocalCluster  # before dask.config.set: loads its defaults

    if scheduler is not None:
        if workers is not None:
            raise ValueError("give either workers or a scheduler, not both")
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
            client.close()
        return
    n = default_workers() if workers is None else workers
    if n < 1:
        raise ValueError(f"workers must be at least 1, got {n}")
    settings = dask.config.set(
        {
            # The workers' statistical profiler feeds only the dashboard (off here)
            # and samples the case's Python stack every 10 ms: a few per cent.
            "distributed.worker.profile.enabled": False,
            # Fork: a worker starts in ~0.1 s with the simulator already imported
            # instead of ~1.5-2.5 s for a fresh interpreter (spawn), which on two
            # cores is most of a short sweep's overhead. Local clusters only;
            # set DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD=spawn to opt out.
            "distributed.worker.multiprocessing-method": dask.config.get(
                "distributed.worker.multiprocessing-method", "spawn"
            )
            if os.environ.get("DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD")
            else "fork",
        }
    )
    with (
        settings,
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            # no dashboard; the scheduler's small HTTP server takes a free port
            # (not 8787, which a second sweep or the user's own cluster may hold)
            dashboard_address=":0",
            scheduler_kwargs={"dashboard": False},
            # Workers report failures through their tasks (recorded as failed rows);
            # their own log lines would break the one-line output, e.g. a
            # heartbeat error while the cluster closes after Ctrl-C.
            silence_logs=logging.CRITICAL,
            preload=["sim.sweep"],  # imports the simulator at start; runs dask_setup
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def dask_setup(worker: Any) -> None:
    """Dask's preload hook, run in each local worker process at start: ignore Ctrl-C.

    The client owns an interrupt: it keeps the completed rows and closes the
    cluster. The local workers share the terminal's process group, so without
    this each would also get the SIGINT and print a traceback of its own.
    """
    del worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dask_rows(client: Any, cases: Sequence[Case], case_fn: CaseFn) -> Iterator[dict[str, Any]]:
    """Rows of ``cases`` computed on ``client``'s workers, as they complete."""
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]  # a rerun in the same client never meets an old key
    futures = {
        client.submit(case_fn, case, key=f"case-{case.case_id}-{token}", retries=0): case
        for case in cases
    }
    try:
        for future in as_completed(futures):
            case = futures.pop(future)
            try:
                row = future.result()
            except Exception as exc:  # e.g. KilledWorker: the case killed every worker it met
                row = failed_row(case, f"{type(exc).__name__}: {' '.join(str(exc).split())}")
            future.release()
            yield row
    finally:
        if futures:
            client.cancel(list(futures))


def _serial_rows(cases: Sequence[Case], case_fn: CaseFn) -> Iterator[dict[str, Any]]:
    for case in cases:
        yield case_fn(case)


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    force: bool = False,
    case_fn: CaseFn = run_case,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    show_progress: bool = True,
    table_interval_s: float = 1.0,
    league_md: str | Path | None = None,
) -> SweepReport:
    """Run every case not yet done and write the results and the league table.

    Args:
        sweep: what to run (:func:`load_sweep`).
        out_dir: output folder (created).
        workers: local Dask worker processes (default one per core); ``0``
            runs the cases in this process without Dask.
        scheduler: address of an existing Dask scheduler instead.
        client: an existing ``distributed.Client`` instead (for tests and notebooks).
        force: recompute cases already ``ok``.
        case_fn: computes one row (a picklable top-level function; default :func:`run_case`).
        on_row: called with each new row after it is stored.
        show_progress: draw a progress bar on stderr.
        table_interval_s: rewrite ``results.parquet`` at most this often while
            running, s (always at the end and on interrupt).
        league_md: also write the league table to this path.

    Returns:
        What ran and where it went.

    Raises:
        SweepInterrupted: on KeyboardInterrupt, after the table is written.
        ValueError, OSError: a bad worker count, an unreachable scheduler.
    """
    from sim.progress import Progress

    if workers is not None and workers < 0:
        raise ValueError(f"workers must be 0 (in-process) or more, got {workers}")
    store = ResultStore(out_dir)
    ids = [case.case_id for case in sweep.cases]
    rows = {} if force else store.load(ids)
    pending = [case for case in sweep.cases if rows.get(case.case_id, {}).get("status") != "ok"]
    skipped = len(sweep.cases) - len(pending)
    store.out_dir.mkdir(parents=True, exist_ok=True)

    def ordered() -> list[dict[str, Any]]:
        return [rows[cid] for cid in ids if cid in rows]

    if rows:
        store.write_table(ordered())

    labels = {case.case_id: case.label for case in pending}
    start = time.perf_counter()
    startup_s = 0.0
    n_workers = 0
    last_table = start
    with contextlib.ExitStack() as stack:
        if not pending or (client is None and workers == 0 and scheduler is None):
            source = _serial_rows(pending, case_fn)
        else:
            if client is None:
                client = stack.enter_context(dask_client(workers=workers, scheduler=scheduler))
            n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
            source = _dask_rows(client, pending, case_fn)
            startup_s = _since(start)
        run_start = time.perf_counter()
        progress = Progress(len(pending), "sweep", enabled=show_progress and bool(pending))
        in_flight: dict[str, Any] | None = None
        try:
            for row in source:
                in_flight = row
                store.put(row)
                rows[row["case_id"]] = row
                in_flight = None
                if time.perf_counter() - last_table >= table_interval_s:
                    store.write_table(ordered())
                    last_table = time.perf_counter()
                progress.advance(f"{labels[row['case_id']]}: {row['status']}")
                if on_row is not None:
                    on_row(row)
        except KeyboardInterrupt:
            source.close()  # cancels what is still queued on the cluster
            if in_flight is not None and store.row_path(in_flight["case_id"]).exists():
                rows[in_flight["case_id"]] = in_flight  # interrupted just after its rename
            store.write_table(ordered())
            done = sum(1 for r in rows.values() if r["status"] == "ok")
            raise SweepInterrupted(
                f"interrupted: {done} of {len(ids)} cases done, kept in {store.out_dir}/; "
                "rerun the same command to finish"
            ) from None
        wall_s = _since(run_start)

    final = ordered()
    store.write_table(final)
    markdown = write_league(final, store.out_dir, title=sweep.source, league_md=league_md)
    n_ok = sum(1 for r in final if r["status"] == "ok")
    return SweepReport(
        out_dir=store.out_dir,
        total=len(ids),
        ran=len(pending),
        skipped=skipped,
        ok=n_ok,
        failed=len(final) - n_ok,
        workers=n_workers,
        startup_s=startup_s,
        wall_s=wall_s,
        league_markdown=markdown,
    )


# --------------------------------------------------------------------------- the league


def variant_label(controller: str, damper: str) -> str:
    """Row name of the league: ``passive``, ``fuzzy (mr)``, ``lqr (ideal)``."""
    return controller if damper == "none" else f"{controller} ({damper})"


def scored_cases(rows: Sequence[Mapping[str, Any]] | Any):
    """The ``ok`` cases with the league's per-case scores.

    Args:
        rows: result rows (or their DataFrame, as in ``results.parquet``).

    Returns:
        A DataFrame, one row per ``ok`` case: the inputs and ``variant``
        (:func:`variant_label`), ``wk_rms`` (ISO 2631 weighted body
        acceleration RMS, m/s^2), ``improvement_pct`` (``100 (passive -
        variant) / passive`` of ``wk_rms`` against passive on the same road
        case: class, speed, seed and vehicle; NaN where passive is missing),
        ``travel_mm`` (the largest corner's suspension travel peak, mm) and
        ``tyre_pct`` (the largest corner's dynamic tyre load RMS, % of static).
    """
    import pandas as pd

    frame = rows if isinstance(rows, pd.DataFrame) else rows_frame(rows)
    if frame.empty:
        return pd.DataFrame(columns=[*INPUT_COLUMNS, "variant", *_SCORES])
    ok = frame[frame["status"] == "ok"].copy()
    if ok.empty:
        return pd.DataFrame(columns=[*frame.columns, "variant", *_SCORES])
    road_keys = [*ROAD_COLUMNS, *(c for c in frame.columns if c in VehicleParams.field_names())]
    ok["variant"] = [
        variant_label(c, d) for c, d in zip(ok["controller"], ok["damper"], strict=True)
    ]
    ok["travel_mm"] = 1e3 * ok[[f"susp_travel_peak_{c}" for c in CORNERS]].max(axis=1)
    ok["tyre_pct"] = 1e2 * ok[[f"tyre_load_rel_rms_{c}" for c in CORNERS]].max(axis=1)
    passive = ok.loc[ok["controller"] == "passive", [*road_keys, "body_acc_wk_rms"]]
    ok = ok.merge(passive.rename(columns={"body_acc_wk_rms": "_passive"}), on=road_keys, how="left")
    ok["wk_rms"] = ok["body_acc_wk_rms"]
    ok["improvement_pct"] = 1e2 * (ok["_passive"] - ok["wk_rms"]) / ok["_passive"]
    return ok.drop(columns="_passive")


_SCORES = ("wk_rms", "improvement_pct", "travel_mm", "tyre_pct")


def league_frame(rows: Sequence[Mapping[str, Any]] | Any):
    """Medians per controller variant and road class over the ``ok`` cases.

    Args:
        rows: result rows (or their DataFrame).

    Returns:
        A DataFrame indexed by (``variant``, ``road_class``) with the medians
        of the scores of :func:`scored_cases` (``wk_rms`` m/s^2,
        ``improvement_pct`` %, ``travel_mm`` mm, ``tyre_pct`` %) and
        ``cases``. Variants are ranked by their median improvement over all
        road cases (:func:`overall_improvement`), best first; classes in ISO order.
    """
    scored = scored_cases(rows)
    table = scored.groupby(["variant", "road_class"]).agg(
        **{k: (k, "median") for k in _SCORES}, cases=("wk_rms", "size")
    )
    if scored.empty:
        return table
    overall = overall_improvement(scored)
    ranking = sorted(overall, key=lambda v: (-_finite_or(overall[v], -math.inf), v))
    classes = [c for c in ISO8608_CLASSES if c in set(scored["road_class"])]
    return table.loc[[(v, c) for v in ranking for c in classes if (v, c) in table.index]]


def overall_improvement(scored: Any) -> dict[str, float]:
    """Median comfort improvement over every road case, per variant, % (of :func:`scored_cases`)."""
    medians = scored.groupby("variant")["improvement_pct"].median()
    return {str(v): float(x) for v, x in medians.items()}


def _finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


def _fmt(value: float, spec: str) -> str:
    return "–" if value is None or not math.isfinite(value) else format(value, spec)


def league_markdown(rows: Sequence[Mapping[str, Any]], *, title: str) -> str:
    """The league as Markdown: an overview, then one table per road class.

    Args:
        rows: result rows of one sweep.
        title: the sweep's name (its file).
    """
    frame = rows_frame(rows)
    scored = scored_cases(frame)
    table = league_frame(frame)
    ok = scored
    lines = [f"# Controller league: `{title}`", ""]
    if ok.empty:
        return "\n".join([*lines, f"No completed case among {len(frame)}.", ""])
    variants = list(dict.fromkeys(table.index.get_level_values(0)))
    classes = list(dict.fromkeys(table.index.get_level_values(1)))
    n_failed = len(frame) - len(ok)
    speeds = ", ".join(f"{s:g}" for s in sorted(set(ok["speed"])))
    seeds = ", ".join(str(s) for s in sorted(set(ok["seed"])))
    lines += [
        f"{len(frame)} cases ({len(ok)} ok, {n_failed} failed), engine "
        f"{', '.join(sorted(set(ok['engine'])))}, {_fmt(ok['duration'].max(), 'g')} s each; "
        f"ISO 8608 roads, classes {', '.join(classes)}, speed {speeds} m/s, seeds {seeds}. "
        "Each cell is a median over the road cases of that class.",
        "",
        "## Comfort improvement over passive [%]",
        "",
        "ISO 2631-1 Wk-weighted body acceleration RMS, `100 (passive - controller) / passive`, "
        "each case against passive on the same road; positive is better. Ranked by the median "
        "over all road cases.",
        "",
        "| rank | controller (damper) | " + " | ".join(classes) + " | all |",
        "|---:|---|" + "---:|" * (len(classes) + 1),
    ]
    overall = overall_improvement(scored)
    for rank, variant in enumerate(variants, start=1):
        cells = [
            _fmt(table.loc[(variant, c), "improvement_pct"], "+.1f")
            if (variant, c) in table.index
            else "–"
            for c in classes
        ]
        total = _fmt(overall.get(variant, math.nan), "+.1f")
        lines.append(f"| {rank} | {variant} | " + " | ".join(cells) + f" | {total} |")
    for road_class in classes:
        lines += [
            "",
            f"## Road class {road_class}",
            "",
            "| controller (damper) | Wk RMS [m/s²] | vs passive [%] | susp. travel peak [mm] "
            "| tyre load RMS [% static] | cases |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for variant in variants:
            if (variant, road_class) not in table.index:
                continue
            r = table.loc[(variant, road_class)]
            lines.append(
                f"| {variant} | {_fmt(r['wk_rms'], '.3f')} | {_fmt(r['improvement_pct'], '+.1f')} "
                f"| {_fmt(r['travel_mm'], '.1f')} | {_fmt(r['tyre_pct'], '.1f')} "
                f"| {int(r['cases'])} |"
            )
    lines += [
        "",
        "Suspension travel: the largest corner's peak extension or compression over the "
        "metric window; tyre load: the largest corner's dynamic tyre load RMS over its "
        "static load. A controller that wins comfort by using more travel or by unloading "
        "the tyres shows it here. A tyre load RMS near or above 100 % means a real tyre "
        "would leave the road part of the time; the model's tyre is a spring that also "
        "pulls (no lift-off), so such cells are beyond what the model can say.",
        "",
    ]
    return "\n".join(lines)


def league_figure(rows: Sequence[Mapping[str, Any]], path: str | Path, *, title: str) -> Path:
    """Three heatmaps, variants x road classes: comfort gain, travel, tyre load.

    Saved atomically to ``path`` (PNG); returns ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from sim.outputs import save_figure

    table = league_frame(rows)
    variants = list(dict.fromkeys(table.index.get_level_values(0)))
    classes = list(dict.fromkeys(table.index.get_level_values(1)))
    panels = (
        ("improvement_pct", "comfort gain over passive [%]", "RdYlGn", "+.0f"),
        ("travel_mm", "susp. travel peak [mm]", "viridis", ".0f"),
        ("tyre_pct", "tyre load RMS [% static]", "viridis", ".1f"),
    )
    fig, axes = plt.subplots(
        1, 3, figsize=(12, 1.2 + 0.38 * max(len(variants), 1)), sharey=True, squeeze=False
    )
    for ax, (column, label, cmap, spec) in zip(axes[0], panels, strict=True):
        grid = np.full((len(variants), len(classes)), np.nan)
        for i, v in enumerate(variants):
            for j, c in enumerate(classes):
                if (v, c) in table.index:
                    grid[i, j] = table.loc[(v, c), column]
        finite = grid[np.isfinite(grid)]
        kwargs: dict[str, Any] = {}
        if column == "improvement_pct" and finite.size:
            span = max(float(np.abs(finite).max()), 1.0)
            kwargs = {"vmin": -span, "vmax": span}
        image = ax.imshow(grid, cmap=cmap, aspect="auto", **kwargs)
        for (i, j), value in np.ndenumerate(grid):
            r, g, b, _ = image.cmap(image.norm(value)) if np.isfinite(value) else (1, 1, 1, 1)
            dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5  # white text on dark cells
            color = "white" if dark else "black"
            ax.text(j, i, _fmt(value, spec), ha="center", va="center", fontsize=7, color=color)
        ax.set_xticks(range(len(classes)), classes)
        ax.set_yticks(range(len(variants)), variants)
        ax.set_xlabel("ISO 8608 road class")
        ax.set_title(label, fontsize=10)
    fig.suptitle(f"Controller league: {title} (medians)", fontsize=11)
    fig.tight_layout()
    try:
        return save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)


def write_league(
    rows: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
    *,
    title: str,
    league_md: str | Path | None = None,
) -> str:
    """Write ``league.md`` and ``league.png`` into ``out_dir`` (and ``league_md``).

    Returns:
        The Markdown text.
    """
    from sim.outputs import write_text

    out_dir = Path(out_dir)
    markdown = league_markdown(rows, title=title)
    write_text(out_dir / "league.md", markdown)
    if league_md is not None:
        write_text(league_md, markdown)
    league_figure(rows, out_dir / "league.png", title=title)
    return markdown


__all__ = [
    "FIXED_ACTUATOR",
    "GRID_KEYS",
    "SWEEP_KEYS",
    "Case",
    "ResultStore",
    "Sweep",
    "SweepInterrupted",
    "SweepReport",
    "case_id",
    "dask_client",
    "failed_row",
    "flatten_metrics",
    "league_figure",
    "league_frame",
    "league_markdown",
    "load_sweep",
    "run_case",
    "run_sweep",
    "sweep_from_mapping",
    "write_league",
]
