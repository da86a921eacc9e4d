"""N cars in lockstep: ``gymnasium.make_vec("MRSuspension-v0", num_envs=N,
vectorization_mode="vector_entry_point")``.

Every car runs the same scenario (each a random road of its own where the road
is random); spaces, action scale, reward and info are those of
:class:`sim.gym_env.MRSuspensionEnv`, batched over a leading axis of ``N``.
A car diverges when its extensions, coordinates or forces leave the runner's
bounds (checked every physics step, on arrays) or its engine warns. A car that
diverges or reaches the scenario's duration is reset on the next
step (Gymnasium's ``NEXT_STEP`` autoreset: that step ignores its action and
returns its first observation with reward 0).

The stepping sits behind one small seam, :class:`BatchPlant` (``reset``,
``step``, ``observe``, ``diverged`` over arrays of N cars), chosen by
:func:`make_batch_plant`; the batch engine (sim/batch/) replaces it there. Today:

* ``linear``: :class:`LinearBatch`, the linear plant's exact step as one
  stacked matrix product over the N cars (the same matrix as
  :class:`sim.linear_engine.LinearCar`, so each car equals a single one to
  rounding; tested);
* ``mujoco``: :class:`PlantLoop`, N :class:`sim.mujoco_engine.MujocoCar`
  stepped one after the other (the same plant objects as the runner).

The damper modes act on (N, 4) arrays (:class:`BatchDamper`): ``ideal`` and
``clipped`` are the single modes' arithmetic, ``mr`` is
:meth:`models.damper.MRDamperMode.deliver_reference`'s (equal to the single
``deliver`` to rounding). No trajectory is recorded: the episode's end carries
the mean costs (``episode_cost_*``), not the full metrics.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from models.damper import make_damper
from models.errors import UserError
from models.mr_damper import MRDamper
from sim.gym_env import (
    DEFAULT_DIVERGENCE_PENALTY,
    ENV_ID,
    CostTerms,
    ObservationLayout,
    Reward,
    episode_options,
    episode_road,
    has_random_road,
    load_scenario,
    plant_observe,
    plant_step,
)
from sim.road import RoadSamples
from sim.runner import (
    RUNAWAY_ANGLE,
    RUNAWAY_EXTENSION,
    control_steps,
    road_relative,
    step_count,
)
from sim.scenario import Scenario, make_plant


class BatchPlant(Protocol):
    """N cars stepped together (the seam the batch engine replaces).

    Attributes:
        n: number of cars.
        layout: the flat observation's layout (as the single environment's).
    """

    n: int
    layout: ObservationLayout

    def reset(self, mask: np.ndarray) -> None:
        """Cars where ``mask`` (N,) is true back to rest."""

    def step(self, force: np.ndarray, start: np.ndarray, mid: np.ndarray, end: np.ndarray) -> None:
        """One physics step of every car: forces and road heights, each (N, 4)."""

    def observe(self, t: np.ndarray, road: np.ndarray) -> np.ndarray:
        """Flat observations, (N, size), at times ``t`` (N,) over road heights (N, 4)."""

    def diverged(self) -> np.ndarray:
        """Cars whose engine reported an instability, (N,) bool."""


class PlantLoop:
    """N plants of the :class:`sim.runner.Plant` protocol, stepped one after the other.

    Each plant keeps a record of one step (``begin_record(1, ...)``, always step 0):
    the batch keeps no trajectory.

    Args:
        plants: the N plants (same vehicle and timestep).
    """

    def __init__(self, plants: list[Any]) -> None:
        self.plants = plants
        self.n = len(plants)
        self.timestep = plants[0].timestep
        # Each plant reads a one-step road from these buffers (begin_record keeps
        # a reference), refilled in place before every step.
        self._ends = np.zeros((self.n, 2, 4))
        self._mid = np.zeros((self.n, 1, 4))
        self.reset(np.ones(self.n, dtype=bool))
        self.layout = ObservationLayout.of(plant_observe(plants[0], 0.0, np.zeros(4)))
        self._obs = np.empty((self.n, self.layout.size))

    def reset(self, mask: np.ndarray) -> None:
        for i in np.flatnonzero(mask):
            self.plants[i].reset()
            self.plants[i].begin_record(1, RoadSamples(ends=self._ends[i], mid=self._mid[i]))

    def step(self, force: np.ndarray, start: np.ndarray, mid: np.ndarray, end: np.ndarray) -> None:
        self._ends[:, 0], self._ends[:, 1], self._mid[:, 0] = start, end, mid
        for i, plant in enumerate(self.plants):
            plant_step(plant, 0, force[i])

    def observe(self, t: np.ndarray, road: np.ndarray) -> np.ndarray:
        times = t.tolist()
        for i, plant in enumerate(self.plants):
            self.layout.flatten(plant_observe(plant, times[i], road[i]), out=self._obs[i])
        return self._obs.copy()

    def diverged(self) -> np.ndarray:
        return np.array([bool(plant.diverged()) for plant in self.plants])


class LinearBatch:
    """N linear plants as one stacked matrix product per step.

    The state of car ``i`` is row ``i`` of ``S`` (N, 14); a step is
    ``[S'; X''] = [S, U, Q_k, Q_k+1] W^T`` with the single plant's ``W``
    (:class:`sim.linear_engine.LinearCar`), and the observation one more
    product of ``[S, X'']`` with the maps of :meth:`LinearCar.observed_fields`
    (the single car takes ``ext`` and ``ext_rate`` from its step's product: equal
    to rounding).

    Args:
        params: the vehicle.
        timestep: s.
        n: number of cars.
    """

    def __init__(self, params: Any, *, timestep: float, n: int) -> None:
        from sim.linear_engine import LinearCar

        car = LinearCar(params, timestep=timestep)
        self.n = n
        self.timestep = car.timestep
        # the single car's step to a record row [S', X''], (26, 21)
        self._w_t = np.ascontiguousarray(car._step_ext_map[: car.row_width].T)
        self.layout = ObservationLayout.of(car.observe(0.0, np.zeros(4)))
        # Rows of the observation from a record row [X, X', X''], by field name.
        obs_map = np.zeros((self.layout.size, car.row_width))
        for name, (rows, part) in car.observed_fields().items():
            obs_map[self.layout.slices[name], part] = rows
        self._obs_map_t = obs_map.T
        self._t_col = self.layout.slices["t"].start
        self._road_cols = self.layout.slices["road"]
        self._state = np.zeros((n, 21))  # [X, X', X''] per car
        self._inputs = np.zeros((n, 26))  # [S, U, Q_k, Q_k+1] per car

    def reset(self, mask: np.ndarray) -> None:
        self._state[mask] = 0.0

    def step(self, force: np.ndarray, start: np.ndarray, mid: np.ndarray, end: np.ndarray) -> None:
        u = self._inputs
        u[:, :14] = self._state[:, :14]
        u[:, 14:18] = force
        u[:, 18:22] = start
        u[:, 22:26] = end
        np.matmul(u, self._w_t, out=self._state)

    def observe(self, t: np.ndarray, road: np.ndarray) -> np.ndarray:
        obs = self._state @ self._obs_map_t
        obs[:, self._t_col] = t
        obs[:, self._road_cols] = road
        return obs

    def diverged(self) -> np.ndarray:
        return np.zeros(self.n, dtype=bool)


def make_batch_plant(scenario: Scenario, engine: str, n: int) -> BatchPlant:
    """The fastest batch of ``n`` cars for ``engine`` (the seam the batch engine fills)."""
    if engine == "linear":
        return LinearBatch(scenario.vehicle, timestep=scenario.timestep, n=n)
    return PlantLoop([make_plant(scenario, engine) for _ in range(n)])


class BatchDamper:
    """A damper mode over (N, 4) arrays (see the module docstring).

    Args:
        mode: ``ideal``, ``clipped`` or ``mr``.
        n: number of cars.
    """

    def __init__(self, mode: str, n: int) -> None:
        single = make_damper(mode)  # validates the name; the MR device's defaults
        self.mode = mode
        self.device: MRDamper | None = getattr(single, "device", None)
        self.current = np.zeros((n, 4))

    def reset(self, mask: np.ndarray) -> None:
        self.current[mask] = 0.0

    def deliver(self, u_cmd: np.ndarray, ext_rate: np.ndarray, dt: float) -> np.ndarray:
        """Delivered forces, (N, 4), N."""
        if self.mode == "ideal":
            return u_cmd.copy()
        if self.mode == "clipped":
            return u_cmd * (u_cmd * ext_rate <= 0.0)
        assert self.device is not None
        command = self.device.current_for(u_cmd, ext_rate)
        self.current = self.device.lag(self.current, command, dt)
        return self.device.force(self.current, ext_rate)


class MRSuspensionVectorEnv(VectorEnv):
    """``num_envs`` cars of :class:`sim.gym_env.MRSuspensionEnv` in lockstep.

    Args:
        num_envs: number of cars N.
        scenario, engine, force_scale, reward, divergence_penalty, options:
            as :class:`~sim.gym_env.MRSuspensionEnv`.

    Raises:
        UserError: as the single environment, or ``num_envs < 1``.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Path | Scenario | Mapping[str, Any] | None = None,
        *,
        engine: str | None = None,
        force_scale: float | np.ndarray | None = None,
        reward: Reward | Mapping[str, Any] | None = None,
        divergence_penalty: float = DEFAULT_DIVERGENCE_PENALTY,
        **options: Any,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise UserError(f"{ENV_ID}: num_envs must be a positive integer, got {num_envs!r}")
        self.scenario = load_scenario(scenario, **options)
        s = self.scenario
        self.num_envs = num_envs
        self.engine, self.scale, self.reward_config, self.divergence_penalty = episode_options(
            s, engine, force_scale, reward, divergence_penalty
        )
        if self.engine not in ("mujoco", "linear"):
            raise UserError(f"{ENV_ID}: unknown engine {self.engine!r} (valid: mujoco, linear)")
        if s.topology != "parallel" or s.damper_device is not None:
            raise UserError(
                f"{ENV_ID} vector environment: topology {s.topology!r} and MR device files run "
                "in the single environment only (gymnasium.make); the vector one steps the "
                "paper's parallel car with the built-in device"
            )
        self.batch = make_batch_plant(s, self.engine, num_envs)
        self.damper = BatchDamper(s.damper, num_envs)
        self.dt = self.batch.timestep
        self.n_steps = step_count(s.duration, self.dt)
        self.every = control_steps(self.dt, 1.0 / s.control_rate)
        self.times = np.arange(self.n_steps + 1) * self.dt
        self.layout = self.batch.layout
        self.costs = CostTerms(self.layout, s.vehicle, self.reward_config)
        self.single_observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, shape=(self.layout.size,), dtype=np.float64
        )
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float64)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._random_road = has_random_road(s)
        q, q_mid = self._heights(None)
        self._q = np.repeat(q[None], num_envs, axis=0)  # (N, n + 1, 4)
        self._q_mid = np.repeat(q_mid[None], num_envs, axis=0)
        self._k = np.zeros(num_envs, dtype=int)
        self._rows = np.arange(num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._ext = self.layout.slices["ext"]
        self._ext_rate = self.layout.slices["ext_rate"]
        self._x = self.layout.slices["x"]
        self._obs = np.zeros((num_envs, self.layout.size))
        self._sums = np.zeros((num_envs, 3))
        self.road_seeds = np.full(num_envs, -1)

    def _heights(self, seed: int | None) -> tuple[np.ndarray, np.ndarray]:
        road = episode_road(self.scenario, seed)
        return road.heights(self.times), road.heights(self.times[:-1] + self.dt / 2)

    def _restart(self, mask: np.ndarray, road_seeds: Any = None) -> None:
        """Cars where ``mask`` back to rest at t = 0 on a new road (random roads only)."""
        idx = np.flatnonzero(mask)
        if self._random_road:
            for j, i in enumerate(idx):
                seed = (
                    int(self.np_random.integers(0, 2**31 - 1))
                    if road_seeds is None
                    else int(road_seeds[j])
                )
                self._q[i], self._q_mid[i] = self._heights(seed)
                self.road_seeds[i] = seed
        self.batch.reset(mask)
        self.damper.reset(mask)
        self._k[mask] = 0
        self._sums[mask] = 0.0
        obs = self.batch.observe(self.times[self._k], self._q[self._rows, self._k])
        self._obs[mask] = obs[mask]

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Every car at rest on a new road.

        Args:
            seed: seeds the generator that draws the random roads' seeds.
            options: ``{"road_seed": [N ints]}`` picks them.

        Returns:
            ``(observations (N, size), info)``; ``info["road_seed"]`` (N,) for random roads.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        seeds = options.pop("road_seed", None)
        if options:
            raise UserError(f"{ENV_ID}: unknown reset options {sorted(options)} (known: road_seed)")
        if seeds is not None and len(seeds) != self.num_envs:
            raise UserError(f"{ENV_ID}: road_seed needs {self.num_envs} seeds, got {len(seeds)}")
        self._restart(np.ones(self.num_envs, dtype=bool), seeds)
        self._autoreset[:] = False
        info: dict[str, Any] = {}
        if self._random_road:
            info["road_seed"] = self.road_seeds.copy()
        return self._obs.copy(), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control period of every car (see :meth:`MRSuspensionEnv.step`).

        Args:
            actions: normalised corner forces, (N, 4), clipped to [-1, 1].

        Returns:
            ``(observations, rewards, terminations, truncations, info)``;
            ``info`` holds ``force_cmd``, ``force`` (N, 4) and, for the cars
            whose episode ended, ``episode_cost_comfort`` (and road holding,
            travel): the mean costs over the episode.
        """
        a = np.asarray(actions, dtype=float)
        if a.shape != (self.num_envs, 4):
            raise ValueError(
                f"{ENV_ID}: actions must have shape ({self.num_envs}, 4), got {a.shape}"
            )
        u_cmd = np.clip(a, -1.0, 1.0) * self.scale
        batch, damper, dt, rows = self.batch, self.damper, self.dt, self._rows
        q, q_mid, times, n = self._q, self._q_mid, self.times, self.n_steps
        obs = self._obs
        cost = np.zeros((self.num_envs, 3))
        force_sum = np.zeros((self.num_envs, 4))
        bad = np.zeros(self.num_envs, dtype=bool)
        # In lockstep (every car at the same step: the usual case) one step index
        # and plain slices; otherwise one index per car.
        lockstep = bool((self._k == self._k[0]).all())
        k: Any = int(self._k[0]) if lockstep else self._k
        cars: Any = slice(None) if lockstep else rows
        for _ in range(self.every):
            force = damper.deliver(u_cmd, obs[:, self._ext_rate], dt)
            kk = np.minimum(k, n - 1)  # a car past its end idles until its reset
            batch.step(force, q[cars, kk], q_mid[cars, kk], q[cars, kk + 1])
            k = np.minimum(k + 1, n)
            obs = batch.observe(np.broadcast_to(times[k], (self.num_envs,)), q[cars, k])
            cost += self.costs.terms(obs)
            force_sum += force
            bad |= ~(  # the runner's limits, the heave and the wheels from the road
                (np.abs(obs[:, self._ext]).max(axis=1) < RUNAWAY_EXTENSION)
                & (np.abs(road_relative(obs[:, self._x], q[cars, k])).max(axis=1) < RUNAWAY_ANGLE)
                & np.isfinite(force).all(axis=1)
            )
        bad |= batch.diverged()
        cost /= self.every
        rewards = -(cost @ self.costs.weights)
        bad |= ~np.isfinite(rewards)
        self._k, self._obs = np.broadcast_to(k, (self.num_envs,)).copy(), obs
        k = self._k
        self._sums += cost
        was = self._autoreset  # ended last step: restarted below, this step ignored
        terminated = bad & ~was
        truncated = (k >= n) & ~bad & ~was
        rewards = np.where(bad, -self.divergence_penalty, rewards)
        info: dict[str, Any] = {"force_cmd": u_cmd, "force": force_sum / self.every}
        ended = terminated | truncated
        if ended.any():
            periods = np.maximum(np.ceil(k / self.every), 1)[:, None]
            mean = self._sums / periods
            for j, name in enumerate(("comfort", "road_holding", "travel")):
                info[f"episode_cost_{name}"] = np.where(ended, mean[:, j], np.nan)
                info[f"_episode_cost_{name}"] = ended.copy()
        # NEXT_STEP autoreset: cars that ended last step restart now, their action ignored.
        if was.any():
            self._restart(was)
            rewards = np.where(was, 0.0, rewards)
        self._autoreset = terminated | truncated
        observations = self._obs.copy()
        if bad.any():
            observations = np.nan_to_num(observations, nan=0.0, posinf=0.0, neginf=0.0)
        return observations, rewards, terminated, truncated, info

    def policy(self, controller: Any = None):
        """A project controller acting for every car: (N, size) -> (N, 4) actions.

        Args:
            controller: one object for every car (a stateless controller); by
                default one of the scenario's per car (controllers may keep state).
        """
        from sim.gym_env import ControllerPolicy

        make = self.scenario.make_controller
        policies = [
            ControllerPolicy(make() if controller is None else controller, self.layout, self.scale)
            for _ in range(self.num_envs)
        ]

        def act(observations: np.ndarray) -> np.ndarray:
            return np.stack([p(o) for p, o in zip(policies, observations, strict=True)])

        return act
