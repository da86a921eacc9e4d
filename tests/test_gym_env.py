"""MRSuspension-v0: registration, Gymnasium's checker, the runner's trajectory, reward, seeds."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim  # noqa: F401  (registers the environment)
from controllers.passive import PassiveController
from models.conventions import WHEEL_COORDS
from models.errors import UserError
from models.linear import FullCarLinear, body_corner_matrix
from sim.gym_env import DEFAULT_FORCE_SCALE, ENV_ID, MRSuspensionEnv
from sim.metrics import trajectory_metrics
from sim.scenario import Scenario, simulate

SHORT = {"duration": 1.0, "settle": 0.2}


def _rollout(env, policy) -> tuple[list[np.ndarray], list[float], dict]:
    obs, _ = env.reset(seed=0)
    observations, rewards, done, info = [obs], [], False, {}
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        observations.append(obs)
        rewards.append(reward)
        done = terminated or truncated
    return observations, rewards, info


def test_registered_by_import_sim_with_a_vector_entry_point():
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "sim.gym_env:MRSuspensionEnv"
    assert spec.vector_entry_point == "sim.gym_vector:MRSuspensionVectorEnv"
    env = gymnasium.make(ENV_ID, **SHORT)
    assert isinstance(env.unwrapped, MRSuspensionEnv)
    # 39 = t + six corner signals + X and X' (the Observation's fields today)
    assert env.observation_space.shape == (env.unwrapped.layout.size,) == (39,)
    assert env.action_space.shape == (4,)


@pytest.mark.parametrize(
    "options",
    [
        {"engine": "mujoco", **SHORT},
        {"engine": "linear", "damper": "mr", "road": {"type": "iso8608"}, **SHORT},
    ],
    ids=["mujoco-sine-ideal", "linear-iso-mr"],
)
def test_gymnasium_env_checker_passes(options):
    env = gymnasium.make(ENV_ID, **options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # The only warnings allowed: the observation Box is unbounded (velocities and
    # accelerations have no physical bound short of divergence).
    messages = [str(w.message) for w in caught]
    assert all("infinity" in m for m in messages), messages


@pytest.mark.parametrize(
    ("engine", "changes"),
    [
        ("mujoco", {}),  # the paper's scenario: sine road, ideal force, 1 kHz control
        ("linear", {"damper": "mr", "control_rate": 250.0, "road": {"type": "iso8608"}}),
    ],
    ids=["mujoco-paper", "linear-mr-iso-250Hz"],
)
def test_fuzzy_policy_through_the_env_is_simulate(engine, changes):
    """The paper's fuzzy controller acting through the env gives ``simulate``'s run.

    Tolerance 1e-9 m/s^2 on the body acceleration (the issue's): the only
    difference is the action's round trip ``(u / scale) * scale``, one rounding
    of the force (~1e-13 N), which the plant carries to ~1e-14 m/s^2.
    """
    scenario = Scenario.from_mapping(
        {"controller": "fuzzy", "engine": engine, "duration": 1.5, "settle": 0.5, **changes}
    )
    env = gymnasium.make(ENV_ID, scenario=scenario)
    policy = env.unwrapped.policy()
    obs, _ = env.reset(options={"road_seed": 0})  # the scenario's own road seed
    done, info = False, {}
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        done = terminated or truncated
    assert truncated and not terminated
    got = env.unwrapped.trajectory()
    ref = simulate(scenario)
    assert got.t.shape == ref.t.shape
    np.testing.assert_allclose(got.body_acc, ref.body_acc, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.force, ref.force, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.road, ref.road)
    metrics = info["metrics"]
    expected = trajectory_metrics(ref, settle=scenario.settle)
    assert metrics["body_acc_wk_rms"] == pytest.approx(expected["body_acc_wk_rms"], rel=1e-9)
    assert metrics["tyre_load_rms"]["FL"] == pytest.approx(expected["tyre_load_rms"]["FL"], 1e-9)


@pytest.mark.parametrize(
    ("controller", "adds"), [("skyhook", False), ("fuzzy", True), ("lqr", True)]
)
def test_in_replace_an_action_means_what_the_env_says_whatever_the_scenario(controller, adds):
    """Topology ``replace``: an action is the whole damper force, or with
    ``adds_to_passive=True`` a force on top of the passive damper it replaces; the
    scenario's own controller (which does not act) changes nothing. A controller of
    the kind the env takes, through :meth:`policy`, is ``simulate``'s run but for
    the action's round trip ``(u / scale) * scale``, a rounding of the force: body
    acceleration to 3e-15 m/s^2 (measured 8.9e-16, 4 ulp of 1.4 m/s^2), force to
    1e-12 N (measured 4.0e-13 of a few hundred N, 2.5x); one of the other kind is
    refused in one line."""
    base = {"engine": "linear", "duration": 1.0, "settle": 0.2,
            "damper": {"mode": "ideal", "topology": "replace"}}  # fmt: skip
    zero = []
    for acting_for in ("passive", "skyhook"):  # the scenario's controller: not the agent
        env = MRSuspensionEnv(base | {"controller": acting_for})
        _rollout(env, lambda obs: np.zeros(4))
        zero.append(env.trajectory().force)
    np.testing.assert_array_equal(zero[0], 0.0)  # the whole force: zero
    np.testing.assert_array_equal(zero[1], 0.0)
    scenario = Scenario.from_mapping(base | {"controller": controller})
    env = MRSuspensionEnv(scenario, adds_to_passive=adds)
    _rollout(env, env.policy())
    got, ref = env.trajectory(), simulate(scenario)
    np.testing.assert_allclose(got.body_acc, ref.body_acc, rtol=0, atol=3e-15)
    np.testing.assert_allclose(got.force, ref.force, rtol=0, atol=1e-12)
    with pytest.raises(UserError, match=f"{controller}'s force .* adds_to_passive={adds}"):
        MRSuspensionEnv(scenario, adds_to_passive=not adds).policy()


def test_action_is_scaled_and_clipped_and_info_has_forces():
    scale = np.array([100.0, 200.0, 300.0, 400.0])
    env = MRSuspensionEnv(engine="linear", force_scale=scale, **SHORT)
    env.reset()
    _, _, _, _, info = env.step(np.array([0.5, -0.5, 2.0, -3.0]))
    np.testing.assert_array_equal(info["force_cmd"], [50.0, -100.0, 300.0, -400.0])
    np.testing.assert_array_equal(info["force"], info["force_cmd"])  # ideal damper
    assert MRSuspensionEnv(**SHORT).scale.tolist() == [DEFAULT_FORCE_SCALE] * 4 == [1000.0] * 4


def test_reward_is_the_documented_weighted_cost():
    """The rewards against the costs recomputed from the episode's trajectory."""
    weights = {"comfort": 0.7, "road_holding": 3.0, "travel": 0.2, "travel_scale": 0.02}
    env = MRSuspensionEnv(
        engine="linear", damper="clipped", reward=weights, road={"type": "bump"}, **SHORT
    )
    rng = np.random.default_rng(1)
    _, rewards, _ = _rollout(env, lambda obs: rng.uniform(-1, 1, 4))
    traj = env.unwrapped.trajectory()
    p = traj.params
    # sample k + 1 is the state after step k; the episode's last one is not recorded
    acc = traj.xddot[:-1] @ body_corner_matrix(p).T  # accelerations of steps 0..n-2
    load = traj.tyre_defl[1:] * p.k_tyres / FullCarLinear(p).static_loads()[1]
    ext = traj.ext[1:]
    expected = -(
        0.7 * np.mean(acc**2, axis=1)
        + 3.0 * np.mean(load**2, axis=1)
        + 0.2 * np.mean((ext / 0.02) ** 2, axis=1)
    )
    np.testing.assert_allclose(rewards[:-1], expected, rtol=1e-12)


def test_reset_seed_picks_the_random_road():
    env = MRSuspensionEnv(engine="linear", road={"type": "iso8608"}, **SHORT)
    zero = np.zeros(4)

    def episode(**reset):
        obs, info = env.reset(**reset)
        out = [obs]
        for _ in range(50):
            out.append(env.step(zero)[0])
        return np.array(out), info["road_seed"]

    a, seed_a = episode(seed=3)
    b, seed_b = episode(seed=3)
    c, _ = episode(seed=4)
    d, _ = episode()  # the generator goes on: another road
    np.testing.assert_array_equal(a, b)
    assert seed_a == seed_b
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, d)
    # options={"road_seed": s} is the road of a scenario file with seed = s
    e, seed_e = episode(options={"road_seed": 11})
    road = Scenario.from_mapping({"road": {"type": "iso8608", "seed": 11}, **SHORT}).make_road()
    np.testing.assert_array_equal(e[:, env.layout.slices["road"]], road.heights(env.times[:51]))
    assert seed_e == 11


def test_divergence_ends_the_episode_with_the_penalty():
    env = MRSuspensionEnv(engine="linear", force_scale=1e6, divergence_penalty=50.0, **SHORT)
    env.reset()
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(np.ones(4))
        if terminated:
            break
    assert terminated and not truncated
    assert reward == -50.0
    assert "simulation diverged" in info["diverged"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))


def test_policy_takes_any_project_controller():
    env = MRSuspensionEnv(engine="linear", **SHORT)
    policy = env.policy(PassiveController())
    obs, _ = env.reset()
    np.testing.assert_array_equal(policy(obs), np.zeros(4))
    # the flat observation round-trips into the Observation the controller sees
    back = env.layout.unflatten(obs)
    assert back.t == 0.0
    np.testing.assert_array_equal(back.x[WHEEL_COORDS], obs[env.layout.slices["x"]][3:])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dampr": "mr"}, "dampr: unknown key"),
        ({"reward": {"comfort": -1.0}}, "reward: comfort"),
        ({"reward": {"smoothness": 1.0}}, "smoothness: unknown key"),
        ({"force_scale": 0.0}, "force_scale must be positive"),
        ({"scenario": "no/such/file.toml"}, "not found"),
    ],
)
def test_bad_options_are_one_line_user_errors(kwargs, match):
    with pytest.raises(UserError, match=match):
        MRSuspensionEnv(**kwargs)
