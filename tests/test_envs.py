"""The four environments through Gymnasium: API checks, determinism, episode ends, bad input."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env

import spacegc_envs
from spacegc_envs.envs import SpacecraftGuidanceEnv
from spacegc_envs.scenarios import GTOC11, SCENARIOS, SphereEvent

IDS = spacegc_envs.env_ids()
INTERPLANETARY = ["SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0"]


def random_actions(env, n, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(n, *env.action_space.shape)).astype(np.float32)


def rollout(env, actions, seed=0):
    """Observations, rewards and final info of one episode, resetting with ``seed``."""
    obs, info = env.reset(seed=seed)
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), info


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gymnasium_check_env(env, skip_render_check=True)


@pytest.mark.parametrize("env_id", IDS)
def test_stable_baselines3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(env_id).unwrapped, warn=True)


@pytest.mark.parametrize("env_id", IDS)
def test_whole_random_episode_has_no_warning_and_finite_values(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        observations, rewards, info = rollout(env, random_actions(env, 10_000))
    assert np.all(np.isfinite(observations)) and np.all(np.isfinite(rewards))
    assert observations.dtype == np.float32
    assert info["outcome"] in {"target_event", "crash", "escape", "time_limit", "step_limit"}
    for key in ("position_error_m", "velocity_error_m_s", "time_of_flight_s", "mass_used_kg"):
        assert math.isfinite(info[key])


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_actions_same_episode_bit_for_bit(env_id):
    env_a, env_b = gym.make(env_id), gym.make(env_id)
    actions = random_actions(env_a, 400)
    obs_a, rew_a, info_a = rollout(env_a, actions)
    obs_b, rew_b, info_b = rollout(env_b, actions)
    # And the same environment again, after an episode: reset restores everything.
    obs_c, rew_c, _ = rollout(env_a, actions)
    assert obs_a.tobytes() == obs_b.tobytes() == obs_c.tobytes()
    assert rew_a.tobytes() == rew_b.tobytes() == rew_c.tobytes()
    assert info_a == info_b


EPISODE_DIGEST = """
import hashlib, sys
import gymnasium as gym
import numpy as np
import spacegc_envs
env = gym.make(sys.argv[1])
rng = np.random.default_rng(1)
obs, _ = env.reset(seed=0)
digest = hashlib.sha256(obs.tobytes())
for _ in range(400):
    obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    digest.update(obs.tobytes()); digest.update(np.float64(reward).tobytes())
    if terminated or truncated:
        break
print(digest.hexdigest())
"""


@pytest.mark.parametrize("env_id", [*INTERPLANETARY, "SpaceGC/Psyche-v0"])
def test_episode_is_identical_across_processes(env_id):
    digests = {
        subprocess.run(
            [sys.executable, "-c", EPISODE_DIGEST, env_id],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "PYTHONHASHSEED": str(k)},
        ).stdout.strip()
        for k in range(2)
    }
    env = gym.make(env_id)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=0)
    digest = hashlib.sha256(obs.tobytes())
    for _ in range(400):
        obs, reward, terminated, truncated, _ = env.step(
            rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        )
        digest.update(obs.tobytes())
        digest.update(np.float64(reward).tobytes())
        if terminated or truncated:
            break
    assert digests == {digest.hexdigest()}


@pytest.mark.parametrize("env_id", IDS)
def test_step_rewards_sum_to_the_papers_total(env_id):
    env = gym.make(env_id)
    _, rewards, info = rollout(env, random_actions(env, 10_000))
    scenario = env.unwrapped.scenario
    if scenario.objective == "time":
        r_o = -info["time_of_flight_s"] / scenario.objective_time_scale_s
    else:
        r_o = scenario.exhaust_velocity_m_s * math.log(info["final_mass_fraction"])
    assert rewards.sum() == pytest.approx(r_o + info["terminal_reward"], rel=1e-12, abs=1e-12)
    assert info["terminal_reward"] <= 0.0


def coasting_scenario(hit_after_s: float):
    """GTOC11 with the target moved onto the spacecraft's own coasting path."""
    env = gym.make("SpaceGC/GTOC11-v0").unwrapped
    env.reset()
    env.step(np.zeros(3))  # a coast of exactly one step
    ta = env._integrator
    ta.propagate_until(hit_after_s / env.units.time_s)
    target_m = tuple(float(c) * env.units.length_m for c in ta.state[:3])
    return GTOC11.replace(target_position_m=target_m)


def test_target_event_is_located_inside_the_step_not_at_its_boundary():
    hit_after_s = 100.5 * 86400.0
    scenario = coasting_scenario(hit_after_s)
    env = gym.make("SpaceGC/GTOC11-v0", **{"target_position_m": scenario.target_position_m})
    env.reset(seed=0)
    for _ in range(20):
        _, _, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and info["outcome"] == "target_event"
    # The event lies on the sphere to round-off, and before the coast reaches the target point.
    radius = scenario.event.radius_m
    assert isinstance(scenario.event, SphereEvent)
    assert info["position_error_m"] == pytest.approx(radius, rel=1e-12)
    assert info["time_of_flight_s"] < hit_after_s
    steps_s = info["time_of_flight_s"] / scenario.action_interval_s
    assert abs(steps_s - round(steps_s)) > 1e-3
    assert info["converged_position"]


def test_time_limit_truncates_with_the_last_step_shortened():
    env = gym.make("SpaceGC/EarthMars-v0", time_of_flight_limit_s=100.5 * 86400.0)
    _, _, info = rollout(env, np.tile([-1.0, 1.0, 0.0, 0.0], (100, 1)).astype(np.float32))
    assert info["outcome"] == "time_limit"
    assert info["time_of_flight_s"] == pytest.approx(100.5 * 86400.0, rel=1e-15)
    assert info["mass_used_kg"] == 0.0


def test_step_limit_truncates():
    env = gym.make("SpaceGC/GTOC11-v0", episode_step_limit=3)
    observations, _, info = rollout(env, random_actions(env, 10))
    assert len(observations) == 4 and info["outcome"] == "step_limit"


def test_escape_terminates():
    env = gym.make("SpaceGC/GTOC11-v0", escape_radius_m=3.4 * 1.495978707e11)
    _, _, info = rollout(env, np.tile([-1.0, 0.0, 0.0], (200, 1)).astype(np.float32))
    assert info["outcome"] == "escape"


@pytest.mark.parametrize(
    "action, message",
    [
        ([np.nan, 0.0, 0.0, 0.0], "outside"),
        ([0.0, np.inf, 0.0, 0.0], "outside"),
        ([0.0, 1.5, 0.0, 0.0], "outside"),
        ([0.0, 1.0, 0.0], "shape"),
        ([[0.0, 1.0, 0.0, 0.0]], "shape"),
    ],
)
def test_bad_actions_raise_a_clear_error(action, message):
    env = gym.make("SpaceGC/EarthMars-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(np.array(action))


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"thrust_newton": -1.0}, ValueError, "thrust_newton"),
        ({"thrust_newton": float("nan")}, ValueError, "thrust_newton"),
        ({"action_interval_s": 0.0}, ValueError, "action_interval_s"),
        ({"warp_drive": True}, TypeError, "warp_drive"),
        ({"control_mode": "telepathy"}, ValueError, "telepathy"),
        ({"time_of_flight_limit_s": 2000 * 86400.0}, ValueError, "mass would fall"),
    ],
)
def test_invalid_keywords_raise_a_clear_error(kwargs, error, message):
    with pytest.raises(error, match=message):
        gym.make("SpaceGC/EarthMars-v0", **kwargs)


def test_unsupported_render_mode_raises():
    with pytest.raises(ValueError, match="human"):
        SpacecraftGuidanceEnv("earth_mars", render_mode="human")


def test_step_after_termination_raises():
    env = gym.make("SpaceGC/GTOC11-v0", episode_step_limit=1)
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.zeros(3, dtype=np.float32))


def test_reset_options_set_the_initial_state_and_are_validated():
    env = gym.make("SpaceGC/EarthMars-v0")
    scenario = SCENARIOS["earth_mars"]
    position = np.array(scenario.initial_position_m) + 1e9
    obs, _ = env.reset(options={"initial_position_m": position, "initial_mass_kg": 900.0})
    np.testing.assert_allclose(obs[:3], position / scenario.units.length_m, rtol=1e-7)
    assert obs[6] == pytest.approx(0.9)
    with pytest.raises(ValueError, match="initial_velocity_m_s"):
        env.reset(options={"initial_velocity_m_s": [np.nan, 0.0, 0.0]})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"initial_spin": 1.0})


def test_zero_direction_means_no_thrust():
    env = gym.make("SpaceGC/EarthMars-v0")
    env.reset(seed=0)
    _, reward, *_ = env.step(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32))
    assert reward == 0.0


@pytest.mark.parametrize("env_id", INTERPLANETARY)
def test_render_returns_an_rgb_image(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    rollout(env, random_actions(env, 5))
    image = env.render()
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    # Background, bodies and the trajectory: several colours, and the picture follows the state.
    assert len(np.unique(image.reshape(-1, 3), axis=0)) >= 3
    for action in random_actions(env, 30, seed=1):
        if env.step(action)[2]:
            break
    assert np.any(env.render() != image)  # the path drawn has grown


@pytest.mark.parametrize("vector", [[1.8e5, 0.0, 0.0], np.array([1.8e5, 0.0, 0.0], np.float32)])
def test_scenario_vectors_given_as_lists_or_arrays(vector):
    env = gym.make("SpaceGC/Psyche-v0", initial_position_m=vector)
    scenario = env.unwrapped.scenario
    assert scenario.initial_position_m == (1.8e5, 0.0, 0.0)
    hash(scenario)  # an immutable record: environments key their integrators on it
    observation, _ = env.reset(seed=0)
    assert observation[0] == pytest.approx(1.8)
