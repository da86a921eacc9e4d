"""The car as a Gymnasium environment: ``gymnasium.make("MRSuspension-v0", ...)``.

An episode is one scenario (:class:`sim.scenario.Scenario`: road, vehicle,
damper mode, engine, duration, timestep, control rate); a step is one control
period. The agent takes the controller's place in :func:`sim.runner.run`, and
nothing else changes: the environment steps the same plant objects (the
:class:`sim.runner.Plant` protocol) in the same order, so a project controller
acting through :meth:`MRSuspensionEnv.policy` reproduces :func:`sim.simulate`
(tested to 1e-9 on the body acceleration) while its demands stay within
``force_scale`` (the actions are clipped to [-1, 1]; groundhook asks for up
to about 1160 N on the paper's road: give a larger ``force_scale`` for it).

Observation
    What a controller sees (:class:`controllers.base.Observation`), its fields
    flattened in their order into one float64 vector (``Box(-inf, inf, (39,))``
    today): ``t`` (1, s), ``ext`` (4, m), ``ext_rate`` (4, m/s), ``body_vel``
    (4, m/s), ``wheel_vel`` (4, m/s), ``body_acc`` (4, m/s^2), ``x`` (7),
    ``xdot`` (7), ``road`` (4, m); corner order FL RL FR RR. The slices are
    :attr:`MRSuspensionEnv.layout` (read from the plant's observation, so they
    follow the :class:`~controllers.base.Observation` if it grows).

Action
    The desired corner forces over ``[-1, 1]`` per corner (``Box``, float64):
    ``force = clip(action, -1, 1) * force_scale``, N, positive pushing the body
    up and the wheel down. ``force_scale`` (N, a number or one per corner)
    defaults to :data:`DEFAULT_FORCE_SCALE`, the MR damper's largest force (its
    yield force at full current, 1000 N), which covers every demand of the
    paper's fuzzy controller (at most 400 N). The demand is held over the
    control period and realised every physics step by the scenario's damper
    mode (``ideal``, ``clipped``, ``mr``) exactly as in :func:`sim.simulate`.
    In topology ``replace`` an action is the whole damper force; with
    ``adds_to_passive=True`` it is a force added to the passive damper that the
    damper replaces, as the paper's fuzzy controller's is.

Reward
    Minus a weighted sum of three dimensionless costs, averaged over the
    physics steps of the period (:class:`Reward`): comfort, the mean square of
    the body-corner accelerations over ``acc_scale``; road holding, the mean
    square of the dynamic tyre loads over the static ones; travel, the mean
    square of the suspension extensions over ``travel_scale``. A diverged run
    ends the episode (``terminated``) with the reward ``-divergence_penalty``.

Info
    Every step: ``force_cmd`` (the unscaled desired forces, N, (4,)) and
    ``force`` (the delivered forces averaged over the period, N, (4,)), ``t``
    (s) and the three costs; at the episode's end (``truncated`` at the
    scenario's duration) ``metrics``, :func:`sim.metrics.trajectory_metrics`
    of the episode after the scenario's settle time. A diverged episode's
    info has ``diverged`` (the runner's message).

Seeding
    ``reset(seed=...)`` seeds the environment's generator, which draws the
    random (``iso8608``) road's seed each episode; ``reset(options={"road_seed":
    s})`` picks it directly (``s`` as in a scenario file). Other roads are
    deterministic.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pydantic

from controllers.base import Controller, Observation
from controllers.base import adds_to_passive as controller_adds
from models.conventions import WHEEL_COORDS
from models.damper import Damper
from models.errors import UserError
from models.linear import FullCarLinear
from models.mr_damper import MRDamperParams
from models.schema import Schema, read_toml, validate
from sim.road import RoadSamples, iso8608_road
from sim.runner import (
    CHECK_EVERY,
    Plant,
    Trajectory,
    _divergence,
    control_steps,
    log_arrays,
    runaway,
    step_count,
)
from sim.scenario import Scenario, make_plant

ENV_ID = "MRSuspension-v0"
"""The registered id (``import sim`` registers it)."""
DEFAULT_FORCE_SCALE = MRDamperParams().max_yield_force
"""Force of action 1, N: the MR damper's yield force at full current (1000 N)."""
DEFAULT_DIVERGENCE_PENALTY = 1000.0
"""Reward of the step on which a run diverges (negated): far below any settled step's."""


class Reward(Schema):
    """The reward's weights and scales: ``r = -(comfort c + road_holding h + travel s)``.

    ``c = mean(body_acc^2) / acc_scale^2`` over the four body corners,
    ``h = mean((k_t delta / F_static)^2)`` over the tyres (dynamic load over
    the static one: 1 means a wheel about to lift off), ``s = mean(ext^2) /
    travel_scale^2``; each averaged over the physics steps of a control period.

    Attributes:
        comfort: weight of ``c``.
        road_holding: weight of ``h``.
        travel: weight of ``s``.
        acc_scale: body acceleration costing 1, m/s^2 (1 m/s^2 is "fairly
            uncomfortable" in ISO 2631-1 Annex C).
        travel_scale: suspension extension costing 1, m.
    """

    comfort: float = pydantic.Field(1.0, ge=0.0)
    road_holding: float = pydantic.Field(1.0, ge=0.0)
    travel: float = pydantic.Field(1.0, ge=0.0)
    acc_scale: float = pydantic.Field(1.0, gt=0.0)
    travel_scale: float = pydantic.Field(0.05, gt=0.0)


@dataclasses.dataclass(frozen=True)
class ObservationLayout:
    """Where each :class:`~controllers.base.Observation` field lies in the flat vector.

    Attributes:
        slices: field name -> slice, in the namedtuple's order.
        size: length of the vector.
    """

    slices: Mapping[str, slice]
    size: int

    @classmethod
    def of(cls, obs: Observation) -> ObservationLayout:
        """The layout of ``obs`` (field sizes as they are: a scalar takes one slot)."""
        slices, start = {}, 0
        for name, value in zip(obs._fields, obs, strict=True):
            size = int(np.size(value))
            slices[name] = slice(start, start + size)
            start += size
        return cls(slices=slices, size=start)

    def flatten(self, obs: Observation, out: np.ndarray | None = None) -> np.ndarray:
        """``obs`` as one float64 vector, shape (:attr:`size`,)."""
        out = np.empty(self.size) if out is None else out
        for sl, value in zip(self.slices.values(), obs, strict=True):
            out[sl] = value
        return out

    def unflatten(self, vector: np.ndarray) -> Observation:
        """The :class:`~controllers.base.Observation` of a flat vector (copies its values)."""
        v = np.array(vector, dtype=float)
        fields = {
            name: (float(v[sl][0]) if sl.stop - sl.start == 1 else v[sl])
            for name, sl in self.slices.items()
        }
        return Observation(**fields)


# The one place the environments touch the plant: if the Plant protocol or the
# Trajectory change (H10: advance's signature; H11: tyre and stop forces in the
# record), only these three functions follow.
def plant_step(plant: Plant, k: int, force: np.ndarray) -> None:
    """Physics step ``k`` over the road given to ``begin_record``: the runner's ``advance``."""
    plant.advance(k, force)


def plant_observe(plant: Plant, t: float, road: np.ndarray) -> Observation:
    """What a controller sees at time ``t``: the runner's ``plant.observe`` call."""
    return plant.observe(t, road)


def build_trajectory(
    plant: Plant,
    n: int,
    *,
    times: np.ndarray,
    road: np.ndarray,
    force_cmd: list[np.ndarray],
    force: list[np.ndarray],
    current: list[np.ndarray | None],
    meta: dict[str, Any],
) -> Trajectory:
    """The :class:`~sim.runner.Trajectory` of the first ``n`` steps, as :func:`sim.runner.run`
    builds it; any further array the plant records under a field's name is passed on."""
    with np.errstate(all="ignore"):  # mid-episode, the record's tail is not written yet
        rec = {name: values[:n] for name, values in plant.recorded().items()}
    fields = {f.name for f in dataclasses.fields(Trajectory)}
    cmd, delivered, currents = log_arrays(force_cmd[:n], force[:n], current[:n])
    given = {"t": times[:n], "road": road[:n], "force_cmd": cmd, "force": delivered,
             "current": currents}  # fmt: skip
    extra = {k: v for k, v in rec.items() if k in fields and k not in given}
    return Trajectory(**extra, **given, params=plant.params, meta=meta)


def load_scenario(scenario: str | Path | Scenario | Mapping[str, Any] | None, **options: Any):
    """The episode's scenario from what ``gymnasium.make`` was given.

    Args:
        scenario: a scenario file (``.toml``), a :class:`~sim.scenario.Scenario`,
            a mapping of scenario keys, or ``None`` (the defaults).
        options: scenario keys (``road={...}``, ``damper="mr"``, ...); over a
            file's or a mapping's values (not with a ``Scenario`` object).

    Raises:
        UserError: a bad file or key (one line).
    """
    if isinstance(scenario, Scenario):
        if options:
            raise UserError(
                f"{ENV_ID}: scenario options {sorted(options)} given with a Scenario object; "
                "use scenario.replace(...)"
            )
        return scenario
    source = "scenario"
    if scenario is None:
        data: dict[str, Any] = {}
    elif isinstance(scenario, (str, Path)):
        data = read_toml(scenario, kind="scenario")
        source = f"scenario file {str(scenario)!r}"
    elif isinstance(scenario, Mapping):
        data = dict(scenario)
    else:
        raise UserError(
            f"{ENV_ID}: scenario must be a file path, a Scenario or a mapping, got {scenario!r}"
        )
    data.update(options)
    return Scenario.from_mapping(data, source=source)


def episode_options(
    scenario: Scenario,
    engine: str | None,
    force_scale: float | np.ndarray | None,
    reward: Reward | Mapping[str, Any] | None,
    divergence_penalty: float,
) -> tuple[str, np.ndarray, Reward, float]:
    """The checked options of an environment (single or vector): engine, force
    scales (4,), reward weights and divergence penalty.

    Raises:
        UserError: a bad scale, reward field or penalty (one line).
    """
    if not (math.isfinite(divergence_penalty) and divergence_penalty >= 0):
        raise UserError(
            f"{ENV_ID}: divergence_penalty must be finite and >= 0, got {divergence_penalty}"
        )
    chosen = scenario.engine if engine is None else engine
    return chosen, force_scales(force_scale), reward_config(reward), float(divergence_penalty)


# The two functions that read the scenario's road table (the scenario schema's seam).
def has_random_road(scenario: Scenario) -> bool:
    """Whether the scenario's road is random (``iso8608``: a seed draws it)."""
    return dict(scenario.road)["type"] == "iso8608"


def episode_road(scenario: Scenario, seed: int | None) -> Any:
    """The scenario's road, with ``seed`` for a random road (``None``: the scenario's)."""
    road = dict(scenario.road)
    if not has_random_road(scenario) or seed is None:
        return scenario.make_road()
    return iso8608_road(
        scenario.vehicle,
        road["road_class"],
        speed=road["speed"],
        duration=scenario.duration,
        seed=seed,
        dx=road["dx"],
        correlation=road["correlation"],
    )


def force_scales(force_scale: float | np.ndarray | None) -> np.ndarray:
    """The action-to-force scale per corner, shape (4,), N.

    Raises:
        UserError: not one positive finite number or four.
    """
    scale = DEFAULT_FORCE_SCALE if force_scale is None else force_scale
    out = np.broadcast_to(np.asarray(scale, dtype=float), (4,)).copy()
    if not (np.isfinite(out).all() and (out > 0).all()):
        raise UserError(f"{ENV_ID}: force_scale must be positive and finite, got {force_scale!r}")
    return out


def reward_config(reward: Reward | Mapping[str, Any] | None) -> Reward:
    """A :class:`Reward` from a mapping of its fields (one-line ``UserError`` if bad)."""
    if isinstance(reward, Reward):
        return reward
    return validate(Reward, reward or {}, source=f"{ENV_ID} reward")


class CostTerms:
    """The reward's three costs from a flat observation (one or a batch).

    Args:
        layout: the observation layout.
        params: the vehicle (static tyre loads, tyre stiffness).
        reward: the weights and scales.
    """

    def __init__(self, layout: ObservationLayout, params: Any, reward: Reward) -> None:
        s = layout.slices
        self._acc, self._ext, self._road = s["body_acc"], s["ext"], s["road"]
        wheels = s["x"]
        self._wheel = slice(wheels.start + WHEEL_COORDS.start, wheels.start + WHEEL_COORDS.stop)
        static = FullCarLinear(params).static_loads()[1]
        self._load = np.asarray(params.k_tyres, dtype=float) / static  # per metre of deflection
        n = self._acc.stop - self._acc.start  # corners: the means below are sums over n
        self._load = self._load / np.sqrt(n)
        self._inv_acc2 = 1.0 / (n * reward.acc_scale**2)
        self._inv_ext2 = 1.0 / (n * reward.travel_scale**2)
        self.weights = np.array([reward.comfort, reward.road_holding, reward.travel])

    def terms(self, vector: np.ndarray) -> np.ndarray:
        """``(comfort, road_holding, travel)`` costs, shape (3,) or (N, 3) for (N, size)."""
        v = np.asarray(vector)
        acc = v[..., self._acc]
        load = (v[..., self._road] - v[..., self._wheel]) * self._load
        ext = v[..., self._ext]
        out = np.empty((*v.shape[:-1], 3))
        out[..., 0] = (acc * acc).sum(axis=-1) * self._inv_acc2
        out[..., 1] = (load * load).sum(axis=-1)
        out[..., 2] = (ext * ext).sum(axis=-1) * self._inv_ext2
        return out


class ControllerPolicy:
    """A project controller as a policy: flat observation in, normalised action out.

    Args:
        controller: any :class:`controllers.base.Controller`.
        layout: the environment's observation layout.
        scale: the environment's force scale per corner, (4,), N.
    """

    def __init__(self, controller: Controller, layout: ObservationLayout, scale: np.ndarray):
        self.controller = controller
        self._layout = layout
        self._scale = scale

    def reset(self) -> None:
        """Reset the controller (call at each episode's start)."""
        self.controller.reset()

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action for one flat observation, shape (4,), float64 (not clipped)."""
        return self.controller.command(self._layout.unflatten(observation)) / self._scale


class MRSuspensionEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One car over one scenario; see the module docstring for spaces, reward and info.

    Args:
        scenario: a scenario file, a :class:`~sim.scenario.Scenario`, a mapping
            of its keys, or ``None``; ``**options`` are scenario keys on top
            (``gymnasium.make(ENV_ID, road={"type": "iso8608"}, damper="mr")``).
            The scenario's controller is not used to act, only by
            :meth:`policy` when none is given.
        engine: ``"mujoco"`` or ``"linear"`` (default the scenario's).
        adds_to_passive: in topology ``replace`` only: whether an action is a
            force added to the passive damper the damper replaces (the damper then
            adds its ``-c_s d'``, as for the paper's fuzzy controller) or, by
            default, the whole damper force. :meth:`policy` refuses a controller
            of the other kind.
        force_scale: force of action 1 per corner, N (a number or four).
        reward: a :class:`Reward` or a mapping of its fields.
        divergence_penalty: minus the reward of a step on which the run diverged.

    Raises:
        UserError: a bad scenario, scale or reward field (one line).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's interface)

    def __init__(
        self,
        scenario: str | Path | Scenario | Mapping[str, Any] | None = None,
        *,
        engine: str | None = None,
        adds_to_passive: bool = False,
        force_scale: float | np.ndarray | None = None,
        reward: Reward | Mapping[str, Any] | None = None,
        divergence_penalty: float = DEFAULT_DIVERGENCE_PENALTY,
        **options: Any,
    ) -> None:
        self.scenario = load_scenario(scenario, **options)
        s = self.scenario
        self.engine, self.scale, self.reward_config, self.divergence_penalty = episode_options(
            s, engine, force_scale, reward, divergence_penalty
        )
        try:
            self.plant: Plant = make_plant(s, self.engine)
        except ValueError as exc:
            raise UserError(f"{ENV_ID}: {exc}") from None
        # What an action is does not depend on the scenario's controller (which does
        # not act): the whole damper force unless asked otherwise.
        self.adds_to_passive = bool(adds_to_passive)
        self.damper: Damper = s.make_damper(adds_to_passive=self.adds_to_passive)
        self.dt = self.plant.timestep
        self.n_steps = step_count(s.duration, self.dt)
        self.every = control_steps(self.dt, 1.0 / s.control_rate)
        self.times = np.arange(self.n_steps + 1) * self.dt
        self._t_list = self.times.tolist()
        self.plant.reset()
        self.layout = ObservationLayout.of(plant_observe(self.plant, 0.0, np.zeros(4)))
        self.costs = CostTerms(self.layout, s.vehicle, self.reward_config)
        self.observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, shape=(self.layout.size,), dtype=np.float64
        )
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float64)
        self._fixed_road = None if has_random_road(s) else self._road_heights(None)
        self._done = True

    # -- episode ---------------------------------------------------------
    def _road_heights(self, seed: int | None) -> RoadSamples:
        try:
            return RoadSamples.of(episode_road(self.scenario, seed), self.times)
        except UserError as exc:
            raise UserError(f"{ENV_ID}: {exc}") from None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: the car at rest, a new random road (see the module docstring).

        Args:
            seed: seeds the generator that draws random roads.
            options: ``{"road_seed": int}`` to pick the random road's seed.

        Returns:
            ``(observation, info)``; ``info`` has ``t`` and, for a random
            road, ``road_seed``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        road_seed = options.pop("road_seed", None)
        if options:
            raise UserError(f"{ENV_ID}: unknown reset options {sorted(options)} (known: road_seed)")
        info: dict[str, Any] = {"t": 0.0}
        if self._fixed_road is not None:
            self._road = self._fixed_road
        else:
            if road_seed is None:
                road_seed = int(self.np_random.integers(0, 2**31 - 1))
            self._road = self._road_heights(int(road_seed))
            info["road_seed"] = int(road_seed)
        self.road_seed = road_seed
        self.plant.reset()
        self.damper.reset()
        self._q = self._road.ends
        self.plant.begin_record(self.n_steps, self._road)
        self._k = 0
        self._cmd_log: list[np.ndarray] = []
        self._force_log: list[np.ndarray] = []
        self._current_log: list[np.ndarray | None] = []
        self._obs = plant_observe(self.plant, 0.0, self._q[0])
        self._done = False
        return self.layout.flatten(self._obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period: the demand held, the damper and the plant stepped as in ``run``.

        Args:
            action: normalised corner forces, shape (4,), clipped to [-1, 1].

        Returns:
            ``(observation, reward, terminated, truncated, info)``: terminated
            when the run diverged, truncated at the scenario's duration.

        Raises:
            RuntimeError: the episode is over (call :meth:`reset`).
        """
        if self._done:
            raise RuntimeError(f"{ENV_ID}: the episode is over; call reset() first")
        a = np.asarray(action, dtype=float)
        if a.shape != (4,):
            raise ValueError(f"{ENV_ID}: action must have shape (4,), got {a.shape}")
        u_cmd = np.clip(a, -1.0, 1.0) * self.scale
        plant, damper, dt, q, t = self.plant, self.damper, self.dt, self._q, self._t_list
        obs, k = self._obs, self._k
        damper_mode = self.scenario.damper
        cost = np.zeros(3)
        force_sum = np.zeros(4)
        steps = 0
        problem = ""
        for _ in range(self.every):
            force, current = damper.deliver(u_cmd, obs.ext_rate, dt)
            # The runner's divergence test, at its cadence, on the same values.
            if k % CHECK_EVERY == 0:
                problem = runaway(plant, obs, force, q[k], t[k], damper_mode)
                if problem:
                    break
            plant_step(plant, k, force)
            self._cmd_log.append(u_cmd)
            self._force_log.append(force)
            self._current_log.append(current)
            k += 1
            obs = plant_observe(plant, t[k], q[k])
            cost += self.costs.terms(self.layout.flatten(obs))
            force_sum += force
            steps += 1
            if k == self.n_steps:
                break
        self._obs, self._k = obs, k
        truncated = k == self.n_steps and not problem
        if truncated:  # the runner's last check, on the last recorded sample
            rec = plant.recorded()
            problem = _divergence(
                t[k - 1], rec["x"][-1], rec["ext"][-1], q[k - 1], self._force_log[-1], damper_mode
            )
            truncated = not problem
        cost /= max(steps, 1)
        reward = -float(self.costs.weights @ cost)
        info: dict[str, Any] = {
            "t": t[k],
            "force_cmd": u_cmd,
            "force": force_sum / max(steps, 1),
            "cost_comfort": float(cost[0]),
            "cost_road_holding": float(cost[1]),
            "cost_travel": float(cost[2]),
        }
        terminated = bool(problem) or not math.isfinite(reward)
        if terminated:
            info["diverged"] = problem or f"simulation diverged at t = {t[k]:.3f} s"
            reward = -self.divergence_penalty
        if truncated:
            from sim.metrics import trajectory_metrics

            info["metrics"] = trajectory_metrics(self.trajectory(), settle=self.scenario.settle)
        self._done = terminated or truncated
        observation = self.layout.flatten(obs)
        if terminated:
            observation = np.nan_to_num(observation, nan=0.0, posinf=0.0, neginf=0.0)
        return observation, reward, terminated, truncated, info

    def trajectory(self) -> Trajectory:
        """The episode so far as a :class:`~sim.runner.Trajectory` (as ``simulate`` returns).

        Raises:
            RuntimeError: no step taken yet.
        """
        if not self._k:
            raise RuntimeError(f"{ENV_ID}: no step taken in this episode yet")
        s = self.scenario
        meta = s.describe() | {"engine": self.engine, "controller": "gymnasium policy"}
        meta.update(
            timestep=self.dt, control_period=self.every * self.dt, duration=self._k * self.dt
        )
        if self.road_seed is not None:
            meta["road"] = {**meta["road"], "seed": int(self.road_seed)}
        return build_trajectory(
            self.plant,
            self._k,
            times=self.times,
            road=self._q,
            force_cmd=self._cmd_log,
            force=self._force_log,
            current=self._current_log,
            meta=meta,
        )

    def policy(self, controller: Controller | None = None) -> Callable[[np.ndarray], np.ndarray]:
        """A project controller as a policy for this environment (:class:`ControllerPolicy`).

        Args:
            controller: default the scenario's (``scenario.make_controller()``).

        Raises:
            UserError: in topology ``replace``, a controller whose force adds to the
                passive damper (fuzzy, passive, LQR) on an environment whose actions
                are whole damper forces, or the other way round: its runs would not
                be :func:`sim.simulate`'s.
        """
        controller = self.scenario.make_controller() if controller is None else controller
        adds = controller_adds(controller)
        if self.scenario.topology == "replace" and adds != self.adds_to_passive:
            kind = "adds to the passive damper" if adds else "is the whole damper force"
            raise UserError(
                f"{ENV_ID}: {getattr(controller, 'name', type(controller).__name__)}'s force "
                f"{kind}: in topology replace make the environment with "
                f"adds_to_passive={adds} to act for it"
            )
        return ControllerPolicy(controller, self.layout, self.scale)


def register_envs() -> None:
    """Register :data:`ENV_ID` (single and vector entry points) once per process."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="sim.gym_env:MRSuspensionEnv",
        vector_entry_point="sim.gym_vector:MRSuspensionVectorEnv",
    )
