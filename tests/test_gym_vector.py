"""The vector MRSuspension-v0: each car is the single environment's, autoreset, seeds."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import sim  # noqa: F401  (registers the environment)
from helpers import HILL
from models.errors import UserError
from sim.gym_env import ENV_ID, MRSuspensionEnv
from sim.gym_vector import LinearBatch, MRSuspensionVectorEnv, PlantLoop

RANDOM_ROAD = {"road": {"type": "iso8608"}, "duration": 0.4, "settle": 0.1}


def _make_vec(n: int, **options):
    return gymnasium.make_vec(
        ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **options
    )


@pytest.mark.parametrize(
    ("engine", "damper", "rtol"),
    [
        # the stacked product sums in another order than one car's: rounding only
        ("linear", "ideal", 1e-12),
        # the batch MR damper is the single one's vectorised reference: rounding
        ("linear", "mr", 1e-9),
        ("mujoco", "clipped", 0.0),  # the same plant objects, the same calls: identical
    ],
)
def test_each_car_is_the_single_environment(engine, damper, rtol):
    options = {"engine": engine, "damper": damper, **RANDOM_ROAD}
    n, steps = 3, 150
    venv = _make_vec(n, **options)
    assert isinstance(venv, MRSuspensionVectorEnv)
    assert isinstance(venv.batch, LinearBatch if engine == "linear" else PlantLoop)
    assert venv.observation_space.shape == (n, 39)
    assert venv.action_space.shape == (n, 4)
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, (steps, n, 4))
    obs, info = venv.reset(seed=5)
    batch_obs, batch_rewards = [obs], []
    for a in actions:
        obs, rewards, terminated, truncated, _ = venv.step(a)
        assert not (terminated.any() or truncated.any())
        batch_obs.append(obs)
        batch_rewards.append(rewards)
    batch_obs, batch_rewards = np.array(batch_obs), np.array(batch_rewards)
    assert len(set(info["road_seed"].tolist())) == n  # a road of its own per car
    single = MRSuspensionEnv(**options)
    for i in range(n):
        o, _ = single.reset(options={"road_seed": int(info["road_seed"][i])})
        got, rewards = [o], []
        for a in actions:
            o, r, *_ = single.step(a[i])
            got.append(o)
            rewards.append(r)
        scale = np.abs(got).max()
        np.testing.assert_allclose(batch_obs[:, i], got, rtol=0, atol=rtol * scale)
        np.testing.assert_allclose(batch_rewards[:, i], rewards, rtol=max(rtol, 1e-15) * 10)


def test_next_step_autoreset_and_episode_costs():
    venv = _make_vec(2, engine="linear", duration=0.05, settle=0.0)  # 50 steps
    t_col = venv.unwrapped.layout.slices["t"].start
    venv.reset(seed=0)
    zero = np.zeros((2, 4))
    for _ in range(49):
        obs, _, terminated, truncated, info = venv.step(zero)
        assert not (terminated.any() or truncated.any())
    obs, rewards, terminated, truncated, info = venv.step(zero)
    assert truncated.all() and not terminated.any()
    np.testing.assert_allclose(obs[:, t_col], 0.05)
    assert (info["episode_cost_comfort"] > 0).all() and info["_episode_cost_comfort"].all()
    obs, rewards, terminated, truncated, _ = venv.step(np.ones((2, 4)))  # ignored: reset
    np.testing.assert_array_equal(obs[:, t_col], 0.0)
    np.testing.assert_array_equal(rewards, 0.0)
    np.testing.assert_array_equal(obs[:, venv.unwrapped.layout.slices["x"]], 0.0)


def test_same_seed_same_roads():
    def first_obs(seed):
        venv = _make_vec(4, engine="linear", **RANDOM_ROAD)
        _, info = venv.reset(seed=seed)
        return info["road_seed"]

    np.testing.assert_array_equal(first_obs(1), first_obs(1))
    assert not np.array_equal(first_obs(1), first_obs(2))


def test_a_diverged_car_restarts_alone_and_the_others_go_on():
    """Car 0 is driven to a runaway; after its reset the cars are out of step."""
    options = {"engine": "linear", "force_scale": 1e6, "duration": 0.3, "settle": 0.0}
    venv = _make_vec(2, **options)
    layout = venv.unwrapped.layout
    t_col = layout.slices["t"].start
    venv.reset(seed=0)
    push = np.array([[1.0] * 4, [0.0] * 4])
    single = MRSuspensionEnv(**options)
    single.reset()
    steps = 0
    for _ in range(200):
        obs, rewards, terminated, _, info = venv.step(push)
        steps += 1
        expected, *_ = single.step(push[1])
        np.testing.assert_allclose(obs[1], expected, rtol=0, atol=1e-12 * np.abs(expected).max())
        if terminated[0]:
            break
    assert not terminated[1] and rewards[0] == -venv.unwrapped.divergence_penalty
    assert np.isfinite(info["episode_cost_comfort"][0]) and np.isnan(
        info["episode_cost_comfort"][1]
    )
    obs, rewards, terminated, _, _ = venv.step(push)  # car 0 restarts, car 1 goes on
    expected, *_ = single.step(push[1])
    assert obs[0, t_col] == 0.0 and rewards[0] == 0.0
    assert obs[1, t_col] == pytest.approx((steps + 1) * 0.001)
    for _ in range(5):  # out of step now: one step index per car
        obs, *_ = venv.step(np.zeros((2, 4)))
        expected, *_ = single.step(np.zeros(4))
        np.testing.assert_allclose(obs[1], expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    assert obs[0, t_col] == pytest.approx(0.005)


@pytest.mark.parametrize("engine", ["linear", "mujoco"])
def test_a_car_over_a_hill_runs_on_in_both_environments(engine):
    """A 0.6 m hill lifts body and wheels past 0.5 m from their static heights: both
    environments measure them from the road, as the runner does, and run on."""
    options = {"engine": engine, "road": HILL, "duration": 1.2, "settle": 0.0}
    venv, single = _make_vec(2, **options), MRSuspensionEnv(**options)
    venv.reset(seed=0)
    single.reset(seed=0)
    x = venv.unwrapped.layout.slices["x"]
    highest = 0.0
    for _ in range(1199):
        obs, _, terminated, truncated, _ = venv.step(np.zeros((2, 4)))
        _, _, ended, _, _ = single.step(np.zeros(4))
        assert not (terminated.any() or ended or truncated.any())
        highest = max(highest, float(obs[0, x.start]))
    assert highest > 0.5


def test_the_vector_env_refuses_what_it_does_not_model() -> None:
    """The stacked damper has no ``replace`` topology or device files: refused in one line,
    not silently run as the parallel car."""
    for damper in ({"mode": "mr", "topology": "replace"},):
        with pytest.raises(UserError, match="single environment only"):
            gymnasium.make_vec(
                "MRSuspension-v0", num_envs=2, vectorization_mode="vector_entry_point",
                damper=damper, engine="linear", duration=1.0, settle=0.2,
            )  # fmt: skip
