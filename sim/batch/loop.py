"""The lockstep loop and the public calls: simulate_batch, batch_metrics."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import adds_to_passive as controller_adds
from models.conventions import WHEEL_COORDS, Coord
from sim.batch.plants import _make_plant
from sim.batch.running import _RunningMetrics
from sim.batch.stacked import (
    _OBS,
    CHUNK_CAR_STEPS,
    CHUNK_STEPS,
    STACKED_OPTIONS,
    _controller_key,
    _damper_key,
    _groups,
    _index,
    _reads_body,
    _stacked_controller,
    _stacked_damper,
)
from sim.metrics import TrajectoryMetrics
from sim.resources import one_blas_thread
from sim.road import nonfinite_heights
from sim.runner import (
    CHECK_EVERY,
    RUNAWAY_ANGLE,
    RUNAWAY_EXTENSION,
    SimulationDiverged,
    Trajectory,
    _divergence,
    check_record_memory,
    check_timestep,
    control_steps,
    finished_trajectory,
    road_relative,
    runaway_problem,
    step_count,
)
from sim.scenario import Scenario

# --------------------------------------------------------------------------- the loop

FUSED_PART_STEPS = 1000
"""Most steps of one compiled call of a fused window: the kernels hold the GIL, so a
Ctrl-C or a SIGTERM waits for the call to return, about 25 ms a MuJoCo car (a 10
minute run in one call would not stop for 14 s). A part costs a Python call and,
in a trajectory's window, a copy of its logs: 2 % of a trajectory batch of 64
linear cars of 10 s (0.581 s against 0.570 in one call, best of 6), nothing
measurable on MuJoCo."""


def lockstep_groups(scenarios: Sequence[Scenario], engine: str | None = None) -> list[list[int]]:
    """Indices of the scenarios that can advance together (same engine, timestep,
    step count and control period), in first-seen order."""
    out: dict[tuple, list[int]] = {}
    for i, s in enumerate(scenarios):
        eng = s.engine if engine is None else engine
        n = step_count(s.duration, s.timestep)
        every = control_steps(s.timestep, 1.0 / s.control_rate)
        out.setdefault((eng, s.timestep, n, every), []).append(i)
    return list(out.values())


def _road_index(roads: Sequence[Any]) -> tuple[list[Any], np.ndarray]:
    """The distinct road objects, first-seen order, and each car's index into them."""
    first: dict[int, int] = {}
    index = np.array([first.setdefault(id(road), len(first)) for road in roads])
    return list({id(road): road for road in roads}.values()), index


def _heights(unique: Sequence[Any], index: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Road heights of every car at times ``t``, (len(t), N, 4): each distinct road
    (:func:`_road_index`) evaluated once, its cars' columns a gather (one road: a
    read-only broadcast view, no copy)."""
    if len(unique) == 1:
        return np.broadcast_to(unique[0].heights(t)[:, None], (len(t), len(index), 4))
    return np.take(np.stack([road.heights(t) for road in unique], axis=1), index, axis=1)


def _finite_cars(q: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Whether every height of each car in ``q`` (T, N, 4) is finite, (N,), tested once a road."""
    first = np.unique(index, return_index=True)[1]  # a car of each distinct road
    return np.isfinite(q[:, first]).all(axis=(0, 2))[index]


def _controllers(scenarios: Sequence[Scenario]) -> list[Any]:
    """One controller per scenario (:meth:`Scenario.make_controller`); a scenario object
    given several times shares one where the batch stacks it (its options are read,
    the object itself never steps: :class:`sim.batch.stacked._StackedController`)."""
    made: dict[int, Any] = {}
    out = []
    for s in scenarios:
        c = made.get(id(s))
        if c is None:
            c = s.make_controller()
            if type(c) in STACKED_OPTIONS:
                made[id(s)] = c
        out.append(c)
    return out


def _run(
    scenarios: Sequence[Scenario],
    engine: str,
    *,
    metrics: bool,
    settle: Sequence[float] | None,
    shared: dict,
    fused_only: bool = False,
    report: Callable[[int, int], None] | None = None,
) -> list[Any] | None:
    """One lockstep group; a list of Trajectory (or metrics dict) or an exception per car.

    ``shared`` holds what the blocks of one group reuse, one block after the
    other: MuJoCo models, their ``MjData`` and the roads. With ``fused_only``,
    ``None`` (nothing run) where the group's windows are not compiled calls.
    ``report`` is called as ``report(step, steps)`` after each compiled call, about
    200 times a run, more for one past 200,000 steps (the command line's progress;
    a group that is not fused reports nothing: only :func:`simulate_compiled` asks).
    """
    first = scenarios[0]
    dt = first.timestep
    n = step_count(first.duration, dt)
    every = control_steps(dt, 1.0 / first.control_rate)
    vehicles = [s.vehicle for s in scenarios]
    for v in set(vehicles):
        check_timestep(v, dt)
    count = len(scenarios)
    plants = [(s.vehicle, s.topology == "parallel") for s in scenarios]
    plant = _make_plant(engine, plants, dt, shared["templates"], shared["datas"])
    controllers = _controllers(scenarios)
    dampers = [  # as sim.scenario.simulate makes them (topology, device, demand)
        s.make_damper(adds_to_passive=controller_adds(c))
        for s, c in zip(scenarios, controllers, strict=True)
    ]
    if hasattr(plant, "observe_body"):
        plant.observe_body = _reads_body(controllers)
    ctl_groups = [
        (_index(idx, count), _stacked_controller([controllers[i] for i in idx]))
        for idx in _groups(controllers, _controller_key)
    ]
    dmp_groups = [
        (_index(idx, count), _stacked_damper([dampers[i] for i in idx]))
        for idx in _groups(dampers, _damper_key)
    ]
    modes = [  # the divergence message's cause, as the single runner words it
        "passive" if s.controller == "passive" else str(getattr(d, "mode", ""))
        for s, d in zip(scenarios, dampers, strict=True)
    ]
    made = shared["roads"]  # cars on the same road share one road object
    roads = []
    for s in scenarios:
        key = (repr(sorted(s.road.items())), s.vehicle, s.duration)
        if key not in made:
            made[key] = s.make_road()
        roads.append(made[key])
    distinct = _road_index(roads)
    times = np.arange(n + 1) * dt
    t_list = times.tolist()
    # Metrics only: a window of steps small enough that the record stays in cache.
    window = max(1, min(CHUNK_STEPS, CHUNK_CAR_STEPS // count)) if metrics else n
    errors: list[Exception | None] = [None] * count
    alive = plant.alive

    def kill(i: int, error: Exception) -> None:
        errors[i] = error
        alive[i] = False

    # One controller group and one damper group of all cars, of a law and a mode the
    # compiled windows run (plant.fusable: the paper's fuzzy + MR loop, skyhook through
    # a clipped damper, ...): each window in compiled calls (the plants' run_window:
    # MuJoCo car after car, the linear plant step after step).
    fused = (
        len(ctl_groups) == 1 and len(dmp_groups) == 1
        and isinstance(ctl_groups[0][0], slice) and isinstance(dmp_groups[0][0], slice)
        and plant.fusable(ctl_groups[0][1], dmp_groups[0][1])
    )  # fmt: skip
    if fused_only and not fused:
        return None
    plant.reset(window)
    for _, c in ctl_groups:
        c.reset()
    for _, d in dmp_groups:
        d.reset()
    u_cmd = np.zeros((count, 4))
    logs = np.empty((3, window, count, 4))  # force_cmd, force, current
    roads_full = None
    acc = None
    if metrics:
        fs = 1.0 / float(times[1] - times[0])
        settles = np.array([s.settle for s in scenarios] if settle is None else settle, float)
        acc = _RunningMetrics(vehicles, fs, settles)
        element_groups = [_index(idx, count) for idx in _groups(plant.cars, id)]

    with one_blas_thread(), np.errstate(all="ignore"):
        for lo in range(0, n, window):
            hi = min(n, lo + window)
            if lo:
                plant.restart()
            q = _heights(*distinct, times[lo : hi + 1])
            q_mid = _heights(*distinct, times[lo:hi] + dt / 2)
            if roads_full is None and not metrics:
                roads_full = q
            suspect = ~(_finite_cars(q, distinct[1]) & _finite_cars(q_mid, distinct[1]))
            for i in np.flatnonzero(alive & suspect):
                error = nonfinite_heights(q[:, i], q_mid[:, i], times[lo : hi + 1])
                if error is not None:
                    kill(i, error)
            obs = plant.obs
            # The window in compiled calls of FUSED_PART_STEPS, or about 200 parts of
            # the run where progress is reported (no longer than that either).
            part = FUSED_PART_STEPS if report is None else min(FUSED_PART_STEPS, max(n // 200, 1))
            if fused:
                for a in range(lo, hi, part):
                    b = min(hi, a + part)
                    r0 = a - lo  # the part's first row in the window
                    # A part of the logs is not contiguous: the kernel, compiled for
                    # contiguous logs, writes a buffer (compiling for both would take 7 s).
                    part_logs = logs[:, r0 : b - lo]
                    contiguous = part_logs.flags.c_contiguous
                    written = part_logs if contiguous else np.empty(part_logs.shape)
                    stopped, before = plant.run_window(
                        ctl_groups[0][1], dmp_groups[0][1], first=a, every=every, check=CHECK_EVERY,
                        limits=(RUNAWAY_EXTENSION, RUNAWAY_ANGLE), dt=dt, q=q[r0 : b - lo + 1],
                        q_mid=q_mid[r0 : b - lo], u_cmd=u_cmd, logs=written,
                        rows=plant.rows[r0 : b - lo + 1],
                    )  # fmt: skip
                    if written is not part_logs:
                        part_logs[...] = written
                    for i in np.flatnonzero(stopped[:, 1]):
                        j, why = stopped[i]
                        j += r0
                        o = obs[i] if why == 1 else before[i]
                        x, ext = o[_OBS["x"]], o[_OBS["ext"]]
                        if why == 1:  # not finite at a control step, as below
                            problem = _divergence(t_list[lo + j], x, ext, q[j, i], u_cmd[i],
                                                  modes[i])  # fmt: skip
                            kill(i, SimulationDiverged(problem or "the state became NaN"))
                            continue
                        problem = runaway_problem(times[lo + j], x, ext, q[j, i], logs[1, j, i],
                                                  modes[i], plant.warnings(i))  # fmt: skip
                        kill(i, SimulationDiverged(problem))
                    if report is not None:
                        report(b, n)
                    if not alive.any():
                        break
            for k in range(lo, hi if not fused else lo):
                j = k - lo
                if k % every == 0:
                    if not alive.all():
                        obs[~alive] = 0.0  # a failed car's row never reaches a controller
                    if not math.isfinite(obs.sum()):  # one sum: the common case is cheap
                        for i in np.flatnonzero(~np.isfinite(obs).all(axis=1)):
                            o = obs[i]
                            problem = _divergence(t_list[k], o[_OBS["x"]], o[_OBS["ext"]],
                                                  q[j, i], u_cmd[i], modes[i])  # fmt: skip
                            kill(i, SimulationDiverged(problem or "the state became NaN"))
                        obs[~alive] = 0.0
                    for idx, c in ctl_groups:
                        u_cmd[idx] = c.command(t_list[k], obs[idx], q[j][idx])
                force, current = logs[1, j], logs[2, j]  # written in place: the step's log
                logs[0, j] = u_cmd
                for idx, d in dmp_groups:
                    f, cur = d.deliver(u_cmd[idx], obs[idx, 4:8], dt)
                    force[idx] = f
                    current[idx] = np.nan if cur is None else cur
                check = k % CHECK_EVERY == 0
                if check:  # as the single runner: the state before the step, warnings after
                    # One test of all cars first (NaN fails it too); car by car only if it
                    # trips, or always where the plant may warn (MuJoCo: its state is kept).
                    # The heave and the wheels from the road under them (road_relative).
                    ok = ext = x = None
                    rel = road_relative(obs[:, _OBS["x"]], q[j])
                    if not plant.quiet or not (
                        np.abs(obs[:, _OBS["ext"]]).max() < RUNAWAY_EXTENSION
                        and np.abs(rel).max() < RUNAWAY_ANGLE
                        and np.abs(force).max() < math.inf
                    ):
                        ext, x = obs[:, _OBS["ext"]].copy(), obs[:, _OBS["x"]].copy()
                        ok = (
                            (np.abs(ext).max(axis=1) < RUNAWAY_EXTENSION)
                            & (np.abs(rel).max(axis=1) < RUNAWAY_ANGLE)
                            & (np.abs(force).max(axis=1) < math.inf)
                        )
                plant.advance(j, force, q[j], q_mid[j], q[j + 1])
                if check and ok is not None:
                    suspects = ~ok if plant.quiet else ~ok | plant.warned()
                    for i in np.flatnonzero(alive & suspects):
                        warned = plant.warnings(i)
                        if ok[i] and not warned:
                            continue
                        problem = runaway_problem(times[k], x[i], ext[i], q[j, i], force[i],
                                                  modes[i], warned)  # fmt: skip
                        kill(i, SimulationDiverged(problem))
            if metrics:
                m = hi - lo
                r = plant.signals(m)  # (m, N, ...) arrays
                xddot, x = r["xddot"], r["x"]
                sig = {
                    "acc": xddot[:, :, Coord.HEAVE],
                    "pitch": xddot[:, :, Coord.PITCH],
                    "roll": xddot[:, :, Coord.ROLL],
                    "ext": r["ext"],
                    "ext_rate": r["ext_rate"],
                    "tyre": q[:m] - x[:, :, WHEEL_COORDS],
                    "force": logs[1, :m],
                }
                sig["tyre_force"] = (
                    plant.tyre_forces(sig["tyre"]) if hasattr(plant, "tyre_forces")
                    else _tyre_forces(plant, element_groups, r, q, m, dt)
                )  # fmt: skip
                if not alive.all():  # a failed car's numbers are not summed into anything
                    for value in sig.values():
                        value[:, ~alive] = 0.0
                acc.add(times[lo:hi], sig)
                last = (x[-1].copy(), r["ext"][-1].copy(), q[m - 1].copy())
                last_force = logs[1, m - 1].copy()

    results: list[Any] = []
    for i, s in enumerate(scenarios):
        if errors[i] is not None:
            results.append(errors[i])
            continue
        if metrics:
            x_end, ext_end, q_end = last[0][i], last[1][i], last[2][i]
            final = _divergence(times[n - 1], x_end, ext_end, q_end, last_force[i], modes[i])
            if final:
                results.append(SimulationDiverged(final))
                continue
            try:
                results.append(acc.result(i, float(times[n - 1])))
            except ValueError as exc:
                results.append(exc)
            continue
        meta = s.describe() | {"engine": engine}
        meta.update(timestep=dt, control_period=every * dt, duration=n * dt)
        try:
            results.append(
                finished_trajectory(
                    plant.cars[i],
                    plant.recorded(i, n),
                    np.ascontiguousarray(roads_full[:, i]),
                    *(np.ascontiguousarray(log[:, i]) for log in logs),
                    times=times,
                    params=s.vehicle,
                    meta=meta,
                    road_speed=getattr(roads[i], "speed", None),
                    damper_mode=modes[i],
                )
            )
        except SimulationDiverged as exc:
            results.append(exc)
    return results


def _tyre_forces(
    plant: Any, groups: list[Any], r: dict[str, np.ndarray], q: np.ndarray, m: int, dt: float
) -> np.ndarray:
    """The window's total tyre forces, (m, N, 4), N: each plant's ``element_forces`` on
    all its cars' rows at once (elementwise: the single run's numbers).

    The tyre force is a function of the wheels and the road only; the extension
    enters the stop force, which the metrics do not read (they read the
    extension itself): one row of it stands in, and its stop force is dropped.
    """
    n = q.shape[1]
    rate = (q[1 : m + 1] - q[:m]) / dt
    ext_row = r["ext"][:1, 0]
    if len(groups) == 1:  # one plant for all cars: its forces are the window's
        x, xdot = r["x"].reshape(-1, 7), r["xdot"].reshape(-1, 7)
        road, road_rate = q[:m].reshape(-1, 4), rate.reshape(-1, 4)
        return plant.cars[0].element_forces(x, xdot, ext_row, road, road_rate)[0].reshape(m, n, 4)
    out = np.empty((m, n, 4))
    for sel in groups:
        car = plant.cars[np.arange(n)[sel][0]]

        def flat(a: np.ndarray, sel: Any = sel) -> np.ndarray:
            return a[:, sel].reshape(-1, a.shape[-1])

        tyre = car.element_forces(flat(r["x"]), flat(r["xdot"]), ext_row, flat(q[:m]),
                                  flat(rate))[0]  # fmt: skip
        out[:, sel] = tyre.reshape(m, -1, 4)
    return out


BATCH_ENGINES = ("mujoco", "linear")
"""Engines with a lockstep batch plant; any other (``lumped``) runs car by car."""

MUJOCO_BLOCK = 64
"""MuJoCo cars stepped together: one after another, blocks of this many cars run
their whole duration (each car's ``MjData`` stays in cache; 1024 cars in lockstep
step about 20 % slower than one)."""


def _new_shared() -> dict[str, dict]:
    """What the blocks of one lockstep group share (:func:`_run`): the MuJoCo templates
    and their ``MjData``, and the roads, each by key."""
    return {"templates": {}, "datas": {}, "roads": {}}


def _single(
    scenario: Scenario, engine: str, *, metrics: bool, settle: float | None, plants: dict
) -> Any:
    """One car as :func:`sim.scenario.simulate` runs it (and its metrics), or its exception.

    The plant is shared by the cars of one vehicle, topology and timestep
    (``plants``, a cache): :func:`sim.runner.run` resets it and begins a new
    record, so each run is the single run's; building a plant (a matrix
    exponential) costs more than a short run.
    """
    from sim.metrics import trajectory_metrics
    from sim.runner import run
    from sim.scenario import make_plant

    try:
        key = (engine, scenario.vehicle, scenario.topology, scenario.timestep)
        if key not in plants:
            plants[key] = make_plant(scenario, engine)
        controller = scenario.make_controller()
        damper = scenario.make_damper(adds_to_passive=controller_adds(controller))
        traj = run(
            plants[key],
            controller,
            damper,
            scenario.make_road(),
            duration=scenario.duration,
            control_period=1.0 / scenario.control_rate,
            meta=scenario.describe() | {"engine": engine},
        )
        if not metrics:
            return traj
        return trajectory_metrics(traj, settle=scenario.settle if settle is None else settle)
    except Exception as exc:  # a failed car is a result, the others run on
        return exc


def _dispatch(
    scenarios: Sequence[Scenario], engine: str | None, *, metrics: bool, settle: Any
) -> list[Any]:
    scenarios = list(scenarios)
    results: list[Any] = [None] * len(scenarios)
    plants: dict[tuple, Any] = {}  # the single plants of the car-by-car engines
    for idx in lockstep_groups(scenarios, engine):
        group = [scenarios[i] for i in idx]
        eng = group[0].engine if engine is None else engine
        group_settle = None if settle is None else [settle[i] for i in idx]
        if eng not in BATCH_ENGINES:  # lumped: car by car through its own plant
            out = [
                _single(s, eng, metrics=metrics, plants=plants,
                        settle=None if group_settle is None else group_settle[k])
                for k, s in enumerate(group)
            ]  # fmt: skip
            for i, r in zip(idx, out, strict=True):
                results[i] = r
            continue
        try:
            out = []
            block = MUJOCO_BLOCK if eng == "mujoco" else len(group)
            shared = _new_shared()
            for lo in range(0, len(group), block):
                part = None if group_settle is None else group_settle[lo : lo + block]
                out += _run(group[lo : lo + block], eng, metrics=metrics, settle=part,
                            shared=shared)  # fmt: skip
        except Exception as exc:  # a group-wide failure (e.g. a bad timestep): each its own
            if not metrics or len(group) == 1:
                out = [exc] * len(group)
            else:
                out = [_dispatch([s], engine, metrics=True,
                                 settle=None if group_settle is None else [group_settle[k]])[0]
                       for k, s in enumerate(group)]  # fmt: skip
        for i, r in zip(idx, out, strict=True):
            results[i] = r
    return results


def compiled_loop_cached(engine: str) -> bool:
    """Whether the machine code of ``engine``'s compiled window is cached beside the
    kernels for this Python and this ``kernels.py``: loading it then costs 0.5-0.8 s
    a process; compiling it where it is not, 2-7 s, once a machine.

    numba's index file (``sim/batch/__pycache__/kernels.<window>-<line>.py<XY>.nbi``)
    is rewritten whenever it compiles; one older than ``kernels.py`` is of an earlier
    source, which numba discards (an edit, a pull). Where numba caches elsewhere
    (``NUMBA_CACHE_DIR``, a read-only install) this says no, and only a batch, an
    earlier run or ``compiled=True`` takes the compiled loop.
    """
    source = Path(__file__).with_name("kernels.py")
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    stamp = source.stat().st_mtime
    return any(
        index.stat().st_mtime >= stamp
        for index in source.with_name("__pycache__").glob(f"kernels.{engine}_window-*.{tag}.nbi")
    )


def simulate_compiled(
    scenario: Scenario, engine: str, *, report: Callable[[int, int], None] | None = None
) -> Trajectory | None:
    """One scenario as :func:`sim.scenario.simulate` runs it, through the batch's compiled
    window (a batch of one): its trajectory, or ``None`` (nothing run) where its
    loop is not the compiled one (:meth:`_MujocoBatch.fusable`: a law and a damper
    mode of the windows, without tyre damping, where the kernels found numpy's
    ``dgemv``; :func:`sim.scenario.simulate` asks it of the fuzzy controller
    through the MR damper only).

    The same steps in the same order with the same arithmetic as the interpreted
    loop (:func:`sim.runner.run`): the same trajectory bit for bit, and a run that
    fails raises the same error with the same words (tested).

    Args:
        scenario: what to run.
        engine: ``"mujoco"`` or ``"linear"``.
        report: called as ``report(step, steps)`` about 200 times (progress).

    Raises:
        UserError: a record too large for the memory available.
        SimulationDiverged: the run blew up.
    """
    # The scenario checked its timestep, duration and control rate when it was made;
    # what the interpreted run checks beyond them is the memory its record needs.
    check_record_memory(step_count(scenario.duration, scenario.timestep))
    out = _run([scenario], engine, metrics=False, settle=None, shared=_new_shared(),
               fused_only=True, report=report)  # fmt: skip
    if out is None:
        return None
    if isinstance(out[0], Exception):
        raise out[0]
    return out[0]


def simulate_batch(
    scenarios: Sequence[Scenario], *, engine: str | None = None, errors: str = "raise"
) -> list[Trajectory | Exception]:
    """Run N scenarios in lockstep; each result equals :func:`sim.scenario.simulate` of it alone.

    Holds every car's full record (about 4 kB per car-step with the logs);
    for many cars use :func:`batch_metrics`.

    Args:
        scenarios: what to run; they may differ in road, vehicle, controller,
            options and damper mode (see the module docstring for the grouping).
        engine: ``"mujoco"``, ``"linear"`` or ``"lumped"`` (car by car) for all;
            default each scenario's.
        errors: ``"raise"`` (the first failed car's error, its scenario named)
            or ``"return"`` (the exception object in that car's place).

    Returns:
        One :class:`sim.runner.Trajectory` (or exception) per scenario, in order.

    Raises:
        SimulationDiverged or ValueError: a car failed and ``errors="raise"``.
    """
    if errors not in ("raise", "return"):
        raise ValueError(f"errors must be 'raise' or 'return', got {errors!r}")
    results = _dispatch(scenarios, engine, metrics=False, settle=None)
    return _raise_first(scenarios, results) if errors == "raise" else results


def batch_metrics(
    scenarios: Sequence[Scenario],
    *,
    engine: str | None = None,
    settle: Sequence[float] | float | None = None,
) -> list[TrajectoryMetrics | Exception]:
    """Metrics only of N scenarios in lockstep, without holding their trajectories.

    Keeps :data:`CHUNK_STEPS` steps of each car at a time (fewer for many
    cars: at most ``CHUNK_CAR_STEPS`` car-steps) and reduces them
    into running sums: what a sweep or a tuning study needs. Each car's
    :class:`~sim.metrics.TrajectoryMetrics` (the same type, names and order)
    equals :func:`sim.metrics.trajectory_metrics` of its single run to about
    1e-15 relative (summation order; tested at 1e-12), its validity shares
    exactly.

    Args:
        scenarios: what to run.
        engine: ``"mujoco"``, ``"linear"`` or ``"lumped"`` (car by car) for all;
            default each scenario's.
        settle: start of each metric window, s (one number for all, or one
            per scenario); default each scenario's ``settle``.

    Returns:
        Per scenario, in order, its :class:`~sim.metrics.TrajectoryMetrics`
        (``.as_dict()`` for JSON, ``.flat()`` for a table row), or the exception
        its car ended with (:class:`sim.runner.SimulationDiverged`,
        :class:`models.errors.UserError`): a failed car is a result, the others
        run on.
    """
    if settle is not None and np.ndim(settle) == 0:
        settle = [float(settle)] * len(scenarios)
    return _dispatch(scenarios, engine, metrics=True, settle=settle)


def _raise_first(scenarios: Sequence[Scenario], results: list[Any]) -> list[Any]:
    for s, r in zip(scenarios, results, strict=True):
        if isinstance(r, Exception):
            raise type(r)(f"scenario {s.name!r}: {r}") from r
    return results


__all__ = [
    "BATCH_ENGINES",
    "batch_metrics",
    "compiled_loop_cached",
    "lockstep_groups",
    "simulate_batch",
    "simulate_compiled",
]
