"""Sweeps: a grid of scenarios run on Dask, a results table and a controller league.

A sweep file names the settings every case shares, the grid (the cartesian
product of its lists) and optional vehicle overrides. Everything is checked
before any case runs (:mod:`sim.sweep.grid`, a pydantic schema): an unknown
key, a wrong type, an empty grid, an unknown controller, damper or road class,
or a case that is not a valid :class:`~sim.scenario.Scenario` is one
:class:`~models.errors.UserError` line naming the key.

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

Output folder (:mod:`sim.sweep.store`)::

    DIR/cases/<case_id>.json   one row per completed case, written atomically
                               as the case arrives (strict JSON)
    DIR/results.parquet        every row of this sweep, rewritten atomically
                               (at most every ``table_interval_s`` and at the end)
    DIR/league.md, league.png  controllers x road classes (:mod:`sim.sweep.league`)
    DIR/.sweep.lock            the lock of the sweep writing DIR (its PID)

A case id is a hash of the case's canonical scenario, so a rerun skips the
cases already ``ok``, retries the ``failed`` ones (a row file that is not a
row is recomputed), and ``force=True`` recomputes all. A case that raises is
recorded as ``failed`` with its message (:mod:`sim.sweep.case`); a worker that
dies mid-case is retried by Dask on another worker (the scheduler's
``distributed.scheduler.allowed-failures``, default 3). Ctrl-C always stops
the sweep with the finished rows kept (:mod:`sim.sweep.run`); the local
cluster is :func:`sim.sweep.cluster.local_client`.

Modules: ``grid`` (the file and its cases), ``case`` (one case's row),
``store`` (row files, table, lock), ``cluster`` (Dask), ``run`` (the sweep),
``league`` (the tables and heatmaps).
"""

from sim.sweep.case import failed_row, flatten_metrics, is_row, run_case
from sim.sweep.cluster import (
    SchedulerLost,
    check_scheduler,
    check_workers,
    dask_client,
    dask_setup,
    default_workers,
    local_client,
    max_workers,
)
from sim.sweep.grid import (
    GRID_KEYS,
    SWEEP_KEYS,
    Case,
    Sweep,
    actuators,
    case_id,
    case_label,
    load_sweep,
    sweep_from_mapping,
)
from sim.sweep.league import (
    league_figure,
    league_frame,
    league_markdown,
    overall_improvement,
    scored_cases,
    variant_label,
    write_league,
)
from sim.sweep.run import SweepInterrupted, SweepReport, run_sweep
from sim.sweep.store import ResultStore, folder_lock, rows_frame

__all__ = [
    "GRID_KEYS",
    "SWEEP_KEYS",
    "Case",
    "ResultStore",
    "SchedulerLost",
    "Sweep",
    "SweepInterrupted",
    "SweepReport",
    "actuators",
    "case_id",
    "case_label",
    "check_scheduler",
    "check_workers",
    "dask_client",
    "dask_setup",
    "default_workers",
    "failed_row",
    "flatten_metrics",
    "folder_lock",
    "is_row",
    "league_figure",
    "league_frame",
    "league_markdown",
    "load_sweep",
    "local_client",
    "max_workers",
    "overall_improvement",
    "rows_frame",
    "run_case",
    "run_sweep",
    "scored_cases",
    "sweep_from_mapping",
    "variant_label",
    "write_league",
]
