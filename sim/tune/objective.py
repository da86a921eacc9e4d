"""One trial's evaluation: a controller on every road, and its two objectives.

The objectives (both minimised, both relative to passive on the same road,
so that every road weighs the same whatever its class):

* ``comfort``: the mean over the roads of the ISO 2631-1 Wk-weighted body
  acceleration RMS divided by passive's (1 is passive, 0.9 is 10 % better);
* ``road_holding``: the mean over the roads of the largest corner's dynamic
  tyre load RMS over its static load, divided by passive's.

The constraint is the peak suspension travel over every corner and road:
``travel - max_travel <= 0`` is feasible (Optuna's convention).

:func:`evaluate_scenarios` is the one place a trial's roads are simulated: it
runs each scenario on its own today; the batch engine (issue 12) replaces its
body with one ``simulate_batch`` call and nothing else changes.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from models.conventions import CORNERS
from sim.resources import one_blas_thread, software_label
from sim.scenario import Scenario
from sim.sweep import actuators, flatten_metrics
from sim.sweep.grid import ROAD_DX
from sim.tune.schema import Road, TuneSettings

WK = "body_acc_wk_rms"
TYRE = tuple(f"tyre_load_rel_rms_{c}" for c in CORNERS)
TRAVEL = tuple(f"susp_travel_peak_{c}" for c in CORNERS)


def damper_of(controller: str, damper: str, topology: str = "parallel") -> tuple[str, str, str]:
    """``(recorded, run, topology)`` of ``controller`` (as the sweep records it:
    :func:`sim.sweep.actuators`).

    ``passive`` has no controllable force (recorded ``none``, run ``ideal``);
    ``lqr`` is an ideal actuator; both on the paper's ``parallel`` car; every
    other law drives ``damper`` in ``topology``.
    """
    return actuators(controller, [damper], [topology])[0]


def road_scenario(settings: TuneSettings, table: Mapping[str, Any], road: Road) -> Scenario:
    """The scenario of one controller table on one road.

    Args:
        settings: the study's ``[tune]``.
        table: a scenario ``[controller]`` table, ``{"name": ..., **options}``.
        road: the ISO 8608 road.

    Raises:
        ValueError: a setting or option a scenario refuses.
    """
    name = table["name"]
    return Scenario.from_mapping(
        {
            "name": f"{name} {road.label}",
            "engine": settings.engine,
            "duration": settings.duration,
            "settle": settings.settle,
            "timestep": settings.timestep,
            "control_rate": settings.control_rate,
            "damper": _damper_table(name, settings),
            "controller": dict(table),
            "road": {
                "type": "iso8608",
                "road_class": road.road_class,
                "speed": road.speed,
                "seed": road.seed,
                "correlation": road.correlation,
                "dx": ROAD_DX,
            },
        }
    )


def _damper_table(controller: str, settings: TuneSettings) -> dict[str, Any]:
    _, mode, topology = damper_of(controller, settings.damper, settings.topology)
    table: dict[str, Any] = {"mode": mode, "topology": topology}
    if mode == "mr" and settings.device is not None:
        table["device"] = settings.device
    return table


def evaluate_scenarios(scenarios: Sequence[Scenario]) -> list[dict[str, Any]]:
    """Simulate the scenarios in one batch and return their flattened metrics.

    Args:
        scenarios: the runs of one evaluation (one controller, several roads).

    Returns:
        One flat metrics row per scenario (:func:`sim.sweep.flatten_metrics` of
        the :class:`~sim.metrics.TrajectoryMetrics` over ``t >= settle``), from
        :func:`sim.batch.batch_metrics`: the same numbers as a single run each
        (bit for bit on MuJoCo, to rounding on the linear engine).

    Raises:
        SimulationDiverged, ValueError: a run failed (the whole evaluation fails).
    """
    from sim.batch import batch_metrics

    with one_blas_thread():  # the same bits in this process and on any worker
        results = batch_metrics(list(scenarios))
    for result in results:
        if isinstance(result, BaseException):
            raise result
    return [flatten_metrics(m) for m in results]


@dataclasses.dataclass(frozen=True)
class EvalTask:
    """One evaluation to run (on a Dask worker or in this process).

    Attributes:
        key: what it is, e.g. ``("trial", "skyhook", 12)`` or ``("default", "fuzzy", "holdout")``.
        table: the scenario ``[controller]`` table.
        scenarios: one per road, in road order.
    """

    key: tuple[Any, ...]
    table: Mapping[str, Any]
    scenarios: tuple[Scenario, ...]


def make_task(
    key: tuple[Any, ...], settings: TuneSettings, table: Mapping[str, Any], roads: Sequence[Road]
) -> EvalTask:
    """The task of ``table`` on ``roads``."""
    return EvalTask(key, dict(table), tuple(road_scenario(settings, table, r) for r in roads))


def run_task(task: EvalTask) -> dict[str, Any]:
    """Run one evaluation; a run that raises makes a ``failed`` result, never an exception.

    Returns:
        ``key``, ``state`` (``complete`` or ``failed``), ``error`` (``None`` or
        ``"ExceptionType: message"``), ``metrics`` (one flat row per road, or
        ``None``), ``wall_s`` (s), ``worker`` (``host:pid``) and ``software``
        (:func:`sim.resources.software_label` of this process).
    """
    start = time.perf_counter()
    try:
        metrics = evaluate_scenarios(task.scenarios)
        state, error = "complete", None
    except Exception as exc:  # a diverging trial is a result, not the end of the study
        metrics, state = None, "failed"
        error = f"{type(exc).__name__}: {' '.join(str(exc).split()) or '(no message)'}"
    return {
        "key": task.key,
        "state": state,
        "error": error,
        "metrics": metrics,
        "wall_s": time.perf_counter() - start,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "software": software_label(),  # where it ran: a cluster may mix releases
    }


@dataclasses.dataclass(frozen=True)
class Scores:
    """What one evaluation scored (see the module docstring).

    Attributes:
        comfort: mean Wk RMS ratio to passive (objective 1).
        road_holding: mean worst-corner tyre load ratio to passive (objective 2).
        travel: peak suspension travel over corners and roads, m.
        constraint: ``travel - max_travel``, m (<= 0 feasible).
        wk_rms: mean Wk-weighted body acceleration RMS, m/s^2.
        tyre_rel: mean worst-corner dynamic tyre load RMS / static.
    """

    comfort: float
    road_holding: float
    travel: float
    constraint: float
    wk_rms: float
    tyre_rel: float

    @property
    def feasible(self) -> bool:
        """Within the travel limit."""
        return self.constraint <= 0.0


def road_summary(row: Mapping[str, Any]) -> tuple[float, float, float]:
    """``(Wk RMS m/s^2, worst-corner tyre load ratio, worst-corner travel peak m)`` of one road."""
    return (
        float(row[WK]),
        max(float(row[k]) for k in TYRE),
        max(float(row[k]) for k in TRAVEL),
    )


def score(
    metrics: Sequence[Mapping[str, Any]],
    passive: Sequence[Mapping[str, Any]],
    *,
    max_travel: float,
) -> Scores:
    """The objectives and constraint of one evaluation against passive on the same roads.

    Args:
        metrics: flat metrics per road (:func:`evaluate_scenarios`).
        passive: passive's, same roads in the same order.
        max_travel: the travel limit, m.

    Raises:
        ValueError: the two lists differ in length, or a value is not finite.
    """
    if len(metrics) != len(passive) or not metrics:
        raise ValueError(f"{len(metrics)} roads scored against {len(passive)} passive roads")
    mine = np.array([road_summary(r) for r in metrics])
    ref = np.array([road_summary(r) for r in passive])
    if not np.all(np.isfinite(mine)):
        raise ValueError("a metric is not finite")
    travel = float(mine[:, 2].max())
    return Scores(
        comfort=float(np.mean(mine[:, 0] / ref[:, 0])),
        road_holding=float(np.mean(mine[:, 1] / ref[:, 1])),
        travel=travel,
        constraint=travel - max_travel,
        wk_rms=float(np.mean(mine[:, 0])),
        tyre_rel=float(np.mean(mine[:, 1])),
    )


NAN_SCORES = Scores(*(math.nan,) * 6)

__all__ = [
    "NAN_SCORES",
    "EvalTask",
    "Scores",
    "damper_of",
    "evaluate_scenarios",
    "make_task",
    "road_scenario",
    "run_task",
    "score",
]
