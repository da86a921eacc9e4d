"""``suspension reproduce``: the paper's experiment end to end.

Runs the paper's road (``docs/paper.md``, item 6) in MuJoCo for the passive car, the
fuzzy controller as an ideal force (the paper's idealisation) and the same
controller through the MR damper; runs each again on the linear model as a
cross-check; writes Figures 6-8, ``metrics.json`` and ``metrics.md``.

On two cores a forked worker (:mod:`sim.forked`) runs the fuzzy MuJoCo runs
and the linear runs while this process runs the passive car, imports
matplotlib and draws the figures (:func:`plan_runs`); the outputs
are those of the serial run, bit for bit.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from models.conventions import CORNERS
from models.errors import UserError
from sim.forked import Forked, can_fork, signals_held
from sim.metrics import TrajectoryMetrics, crosscheck, improvement, trajectory_metrics
from sim.outputs import (
    adopt,
    output_set,
    remove_stale_temporaries,
    staged_writes,
    write_json,
    write_text,
)
from sim.progress import Progress
from sim.resources import cores, gc_frozen, software_versions
from sim.runner import Trajectory
from sim.scenario import Scenario, simulate
from sim.variants import VARIANTS

# matplotlib (sim.plots) is imported late: with --jobs 2 this process imports it while
# a worker runs simulations. The metrics need no SciPy filters (sim.metrics writes out
# the Wk weighting).

CROSSCHECK_FLOOR = {"passive": 0.01, "fuzzy_ideal": 0.03, "fuzzy_mr": 0.03}
"""Largest NRMSE (MuJoCo vs linear) each variant may show on any signal."""

ENGINES = ("mujoco", "linear")
"""Each variant runs on both, in this order; figures and trajectories are MuJoCo's."""

Run = tuple[str, str]
"""``(variant name, engine)``."""


def _column(name: str) -> tuple[str, str, float]:
    """``(metric name, table label with unit, display scale)``; lengths shown in mm."""
    info = TrajectoryMetrics.info(name)
    unit, scale = ("mm", 1e3) if info["unit"] == "m" else (info["unit"], 1.0)
    return name, f"{info['label']} [{unit}]", scale


TABLE_METRICS = ("body_acc_rms", "body_acc_wk_rms", "body_acc_vdv", "pitch_acc_rms",
                 "roll_acc_rms")  # fmt: skip
"""The whole-car rows of ``metrics.md``."""
CORNER_METRICS = ("susp_defl_rms", "susp_travel_peak", "tyre_defl_rms", "tyre_load_rms",
                  "force_rms")  # fmt: skip
"""The per-corner rows of ``metrics.md``."""


def paper_scenario(*, duration: float = 10.0, settle: float = 2.0) -> Scenario:
    """The paper's experiment: 0.02 m at 13 rad/s, 20 m/s, rear delayed by (a+b)/v."""
    return Scenario(
        name="paper",
        road={"type": "sine", "amplitude": 0.02, "omega": 13.0, "speed": 20.0,
              "antisymmetric": False},
        duration=duration,
        settle=min(settle, duration / 2),
    )  # fmt: skip


def run_one(base: Scenario, run: Run) -> Trajectory:
    """One variant of :data:`VARIANTS` on one engine: ``base`` with its controller and damper."""
    name, engine = run
    variant = VARIANTS[name]
    scenario = base.replace(name=name, controller=variant.controller, damper=variant.damper)
    return simulate(scenario, engine=engine)


def collect_metrics(
    mujoco_runs: Mapping[str, Trajectory],
    linear_runs: Mapping[str, Trajectory],
    *,
    settle: float,
    scenario: Scenario,
) -> dict[str, Any]:
    """The ``metrics.json`` document.

    Returns:
        ``scenario``, ``metric_window_s``, ``variants`` (name -> the metrics of
        :func:`sim.metrics.trajectory_metrics`), ``crosscheck`` (name ->
        signal -> NRMSE of MuJoCo against the linear model over the whole
        run), ``crosscheck_floor``, ``improvement_vs_passive`` and ``software``
        (:func:`sim.resources.software_versions`).
    """
    variants = {
        name: trajectory_metrics(t, settle=settle).as_dict() for name, t in mujoco_runs.items()
    }
    checks = {
        name: crosscheck(mujoco_runs[name], linear_runs[name], settle=0.0) for name in mujoco_runs
    }
    passive = variants.get("passive")
    return {
        "scenario": scenario.describe(),
        "metric_window_s": [settle, scenario.duration],
        "variants": variants,
        "crosscheck": checks,
        "crosscheck_floor": {name: CROSSCHECK_FLOOR.get(name, 0.03) for name in checks},
        "improvement_vs_passive": {
            name: improvement(m, passive) for name, m in variants.items() if name != "passive"
        }
        if passive
        else {},
        "software": software_versions(),
    }


def metrics_markdown(doc: Mapping[str, Any]) -> str:
    """``metrics.md``: the same numbers as tables."""
    table = [_column(name) for name in TABLE_METRICS]
    corner_table = [_column(name) for name in CORNER_METRICS]
    names = list(doc["variants"])
    lines = [
        "# Paper scenario: metrics",
        "",
        f"Window {doc['metric_window_s'][0]:g}-{doc['metric_window_s'][1]:g} s, MuJoCo engine. "
        "Improvement = (passive - variant) / passive.",
        "",
        "| metric | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, label, scale in table:
        cells = [f"{scale * doc['variants'][n][key]:.4g}" for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append(
        "| ISO 2631 comfort | " + " | ".join(doc["variants"][n]["comfort"] for n in names) + " |"
    )
    for key, label, scale in corner_table:
        for corner in CORNERS:
            cells = [f"{scale * doc['variants'][n][key][corner]:.4g}" for n in names]
            lines.append(f"| {label} {corner} | " + " | ".join(cells) + " |")
    lines += ["", "## Change from passive", ""]
    others = [n for n in names if n != "passive"]
    lines += ["| metric | " + " | ".join(others) + " |", "|---|" + "---|" * len(others)]
    imp = doc["improvement_vs_passive"]
    for key, label, _ in table:
        lines.append(f"| {label} | " + " | ".join(_pct(imp[n].get(key)) for n in others) + " |")
    for key, label, _ in corner_table:
        if not TrajectoryMetrics.info(key)["baseline"]:
            continue
        for corner in CORNERS:
            cells = [_pct(imp[n][key][corner]) for n in others]
            lines.append(f"| {label} {corner} | " + " | ".join(cells) + " |")
    lines += ["", "## Cross-check: MuJoCo against the linear model (NRMSE)", ""]
    signals = list(next(iter(doc["crosscheck"].values())))
    lines += ["| signal | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for signal in signals:
        cells = [f"{doc['crosscheck'][n][signal]:.2e}" for n in names]
        lines.append(f"| {signal} | " + " | ".join(cells) + " |")
    floors = " | ".join(f"{doc['crosscheck_floor'][n]:.0%}" for n in names)
    lines.append(f"| floor | {floors} |")
    return "\n".join(lines) + "\n"


def _pct(value: float | None) -> str:
    if value is None:
        return "n/a"
    return "same" if value == 0.0 else f"{abs(value):.1f} % {'lower' if value > 0 else 'higher'}"


MIN_DURATION = 1.0
"""Shortest ``reproduce`` run, s: its metric window (the second half at least)
must hold a period of the body modes (~1 Hz) and ~500 samples at 1 kHz."""


def check_duration(duration: float) -> None:
    """Refuse a run too short for its metric window.

    Raises:
        UserError: naming the minimum.
    """
    if not duration >= MIN_DURATION:
        raise UserError(
            f"--duration {duration:g} s is too short for the metric window: use at least "
            f"{MIN_DURATION:g} s (the window is the run after the first min(2 s, half))"
        )


def default_jobs() -> int:
    """``min(2, the cores this process may run on)``: more buys little (see :func:`plan_runs`)."""
    return min(2, cores())


def check_jobs(jobs: int | None) -> int:
    """``jobs``, or :func:`default_jobs` for ``None``.

    Raises:
        UserError: ``jobs`` below 1.
    """
    if jobs is None:
        return default_jobs()
    if not jobs >= 1:
        raise UserError(f"--jobs {jobs}: use at least 1 (1 runs everything in one process)")
    return int(jobs)


def plan_runs(names: Sequence[str], jobs: int) -> list[list[Run]]:
    """Which process runs which ``(variant, engine)``: the first list is this process's.

    With one job, every run in the serial order (each variant on MuJoCo, then
    on the linear model). With more, this process keeps only the first
    variant's MuJoCo run, because it also imports matplotlib, draws the
    figures and computes the metrics; the other MuJoCo
    runs, which the figures wait for, are dealt to the workers first, then
    every linear run. There are never more workers than runs to give them.

    Returns:
        One list of runs per process, each in the order it runs them.
    """
    serial = [(name, engine) for name in names for engine in ENGINES]
    workers = min(jobs - 1, len(serial) - 1)
    if workers < 1:
        return [serial]
    dealt = [(name, "mujoco") for name in names[1:]] + [(name, "linear") for name in names]
    plans: list[list[Run]] = [[(names[0], "mujoco")]] + [[] for _ in range(workers)]
    for i, run in enumerate(dealt):
        plans[1 + i % workers].append(run)
    return plans


def reproduce(
    out_dir: str | Path,
    *,
    duration: float = 10.0,
    settle: float = 2.0,
    show_progress: bool = True,
    jobs: int | None = None,
) -> tuple[dict[str, Any], dict[str, Trajectory]]:
    """Run the paper's experiment and write its figures, metrics and trajectories.

    Args:
        out_dir: output folder (created).
        duration: s.
        settle: metrics window start, s.
        show_progress: draw a progress bar on stderr.
        jobs: processes (default :func:`default_jobs`); 1 runs everything in
            this one. Others are forked from this one (:mod:`sim.forked`) and
            run their share of the simulations (:func:`plan_runs`) while this
            one imports the plotting libraries; the results are the same bit
            for bit. Without ``fork`` (not POSIX) it is 1.

    Returns:
        ``(metrics document, MuJoCo trajectories by variant)``. The
        document's ``wall_time_s`` is the time of all of it but writing
        ``metrics.json`` and ``metrics.md``.

    Raises:
        UserError: ``duration`` below :data:`MIN_DURATION`, ``jobs`` below 1.
        SimulationDiverged: a run blew up (in whichever process ran it).
    """
    check_duration(duration)
    jobs = check_jobs(jobs)  # refuses jobs < 1 with or without fork
    if not can_fork():
        jobs = 1  # not POSIX: everything in this process
    out = Path(out_dir)
    base = paper_scenario(duration=duration, settle=settle)
    progress = Progress(2 * len(VARIANTS) + 1, "reproduce", enabled=show_progress)
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_runs(list(VARIANTS), jobs)
    with output_set():  # every file of this run, or the earlier run's: never a mix
        mujoco_runs, linear_runs = _run_plans(base, plans, out, progress=progress)
        doc = collect_metrics(mujoco_runs, linear_runs, settle=base.settle, scenario=base)
        doc["wall_time_s"] = round(time.perf_counter() - started, 3)
        write_json(out / "metrics.json", doc)
        write_text(out / "metrics.md", metrics_markdown(doc))
    progress.advance("figures and metrics")
    return doc, mujoco_runs


def _run_plans(
    base: Scenario, plans: Sequence[Sequence[Run]], out: Path, *, progress: Progress
) -> tuple[dict[str, Trajectory], dict[str, Trajectory]]:
    """:func:`plan_runs`'s runs over this process and forked workers (none for one job);
    figures and trajectories written. Any error stops every worker."""
    _import_engines()  # once, before the fork: the workers inherit them
    names = list(VARIANTS)
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(gc_frozen())  # the workers fork inside
            workers = [
                stack.enter_context(Forked(functools.partial(_worker_runs, base, plan, out)))
                for plan in plans[1:]
            ]
            owner = {
                run: worker for worker, plan in zip(workers, plans[1:], strict=True) for run in plan
            }
            mine = {}
            for run in plans[0]:
                mine[run] = run_one(base, run)
                progress.advance(f"{run[0]} on {run[1]}")
            _save_mujoco_runs(mine, out)
            _import_readers()  # while the workers run (if any: --jobs 1 has none)

            def fetch(run: Run) -> Trajectory:
                if run in mine:
                    return mine[run]
                traj = owner[run].get(run)
                progress.advance(f"{run[0]} on {run[1]}")
                return traj

            mujoco_runs = {name: fetch((name, "mujoco")) for name in names}
            from sim.plots import paper_figures  # imported above, with the readers

            paper_figures(mujoco_runs, out)
            linear_runs = {name: fetch((name, "linear")) for name in names}
            for worker in workers:
                adopt(worker.get(STAGED))  # its trajectories, written, renamed with the set
                worker.wait()
    except BaseException:
        # A worker that staged its trajectories before this process failed (they are
        # adopted only at the end) has been reaped by now: its temporaries are a dead
        # process's, removed here rather than at the next write of those files.
        for name in names:
            remove_stale_temporaries(out / f"{name}.npz")
        raise
    return mujoco_runs, linear_runs


def _worker_runs(
    base: Scenario, runs: Sequence[Run], out: Path
) -> Iterator[tuple[Run, Trajectory]]:
    """A worker's share: each run as it finishes, then its MuJoCo trajectories written
    to their temporary files, whose names it yields last (under :data:`STAGED`) for the
    parent's output set to rename."""
    done = {}
    for run in runs:
        done[run] = run_one(base, run)
        yield run, done[run]
    with staged_writes() as staged:
        _save_mujoco_runs(done, out)
    yield STAGED, [(str(tmp), str(path)) for tmp, path in staged]


STAGED = ("staged", "files")
"""The key under which a worker yields its staged trajectory files."""


def _save_mujoco_runs(runs: Mapping[Run, Trajectory], out: Path) -> None:
    """The MuJoCo trajectories among ``runs``, as ``<variant>.npz`` in ``out``."""
    for (name, engine), traj in runs.items():
        if engine == "mujoco":
            traj.save(out / f"{name}.npz")


def _import_engines() -> None:
    """The engines and SciPy's linear algebra (the linear model's discretisation):
    imported here, before the fork, so that no worker imports while it may be
    signalled (:func:`sim.forked.signals_held`)."""
    with signals_held():
        for module in ("sim.mujoco_engine", "sim.linear_engine", "scipy.linalg"):
            importlib.import_module(module)


def _import_readers() -> None:
    """sim.plots and matplotlib's Agg canvas."""
    with signals_held():  # a Ctrl-C meanwhile arrives after the imports, not inside one
        for module in ("sim.plots", "matplotlib.backends.backend_agg"):
            importlib.import_module(module)


def vs_passive(improvement_pct: float) -> str:
    """An improvement over passive (positive = lower) as ``"72.5 % lower than passive"``."""
    if improvement_pct == 0.0:
        return "same as passive"
    word = "lower" if improvement_pct > 0 else "higher"
    return f"{abs(improvement_pct):.1f} % {word} than passive"


def summary(doc: Mapping[str, Any]) -> str:
    """A few lines for the terminal: comfort and cross-check of each variant."""
    lines = []
    for name, m in doc["variants"].items():
        worst = max(doc["crosscheck"][name].values())
        ok = "ok" if worst <= doc["crosscheck_floor"][name] else "ABOVE FLOOR"
        imp = doc["improvement_vs_passive"].get(name, {}).get("body_acc_rms")
        gain = "" if imp is None else f" ({vs_passive(imp)})"
        lines.append(
            f"{name:<12} body acc RMS {m['body_acc_rms']:.3f} m/s²{gain}, "
            f"Wk {m['body_acc_wk_rms']:.3f} m/s² ({m['comfort']}); "
            f"MuJoCo vs linear worst NRMSE {worst:.1e} [{ok}]"
        )
    return "\n".join(lines)
