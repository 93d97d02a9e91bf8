"""What every step reports: the errors to the target at every step, and the Taylor-step cap."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import spacegc_envs
from spacegc_envs.envs.spacecraft_env import INTEGRATION_STEP_LIMIT, STEP_INFO_KEYS


def _two_body(t, y):
    r = np.linalg.norm(y[:3])
    return [*y[3:], *(-y[:3] / r**3)]


@pytest.mark.parametrize("env_id", spacegc_envs.env_ids())
def test_every_step_reports_the_errors_to_the_target(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    scenario = env.unwrapped.scenario
    u = scenario.units
    target_r = np.array(scenario.target_position_m) / u.length_m
    target_v = np.array(scenario.target_velocity_m_s) / u.velocity_m_s
    state = env.unwrapped._state
    for action in np.random.default_rng(1).uniform(-1, 1, (3, *env.action_space.shape)):
        _, _, terminated, truncated, info = env.step(action)
        assert set(STEP_INFO_KEYS) <= info.keys()
        t = info["time_of_flight_s"] / u.time_s
        if scenario.target_motion == "kepler":
            # Mars on its orbit, propagated here by scipy from its state at t = 0 (mu = 1).
            y = solve_ivp(_two_body, (0.0, t), [*target_r, *target_v], rtol=1e-12, atol=1e-13).y[
                :, -1
            ]
            r_t, v_t = y[:3], y[3:]
        else:
            r_t, v_t = target_r, target_v
        expected_e_r = np.linalg.norm(state[:3] - r_t) * u.length_m
        expected_e_v = np.linalg.norm(state[3:6] - v_t) * u.velocity_m_s
        assert info["position_error_m"] == pytest.approx(expected_e_r, rel=1e-9)
        assert info["velocity_error_m_s"] == pytest.approx(expected_e_v, rel=1e-9)
        mass = state[6] if scenario.has_mass else 1.0
        assert info["mass_kg"] == pytest.approx(mass * u.mass_kg, rel=1e-15)
        assert info["final_mass_fraction"] == pytest.approx(mass * u.mass_kg / scenario.mass_kg)
        assert not (terminated or truncated)


def test_an_externally_truncated_episode_can_be_scored():
    env = gym.make("SpaceGC/Psyche-v0", max_episode_steps=2)
    env.reset(seed=0)
    action = np.array([1.0, 0.0, 0.0, -1.0])
    env.step(action)
    *_, truncated, info = env.step(action)
    assert truncated and "outcome" not in info  # TimeLimit's truncation, not the env's
    assert info["position_error_m"] > 0.0 and info["velocity_error_m_s"] > 0.0


def test_the_taylor_step_cap_truncates_the_episode():
    # Some 1148 s steps of 67P take two Taylor steps in integrated mode: one is not enough.
    env = gym.make("SpaceGC/67P-v0", integrator_step_limit=1, control_mode="integrated")
    env.reset(seed=0)
    for _ in range(50):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0, 0.0, 1.0]))
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert info["outcome"] == INTEGRATION_STEP_LIMIT
    assert np.isfinite(info["terminal_reward"]) and info["position_error_m"] > 0


def test_the_taylor_step_cap_applies_per_lane_in_the_batched_env():
    kwargs = {"integrator_step_limit": 1, "control_mode": "integrated"}
    scalar = gym.make("SpaceGC/67P-v0", **kwargs)
    envs = gym.make_vec("SpaceGC/67P-v0", num_envs=2, **kwargs)
    scalar.reset(seed=0)
    envs.reset(seed=0)
    for _ in range(300):
        action = np.array([1.0, 0.0, 0.0, 1.0])
        *_, terminated, truncated, info = scalar.step(action)
        _, _, vec_terminated, vec_truncated, vec_info = envs.step(np.stack([action, action]))
        assert vec_truncated[0] == truncated and vec_terminated[0] == terminated
        if terminated or truncated:
            break
    assert info["outcome"] == INTEGRATION_STEP_LIMIT
    assert vec_info["outcome"][0] == INTEGRATION_STEP_LIMIT


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "10"])
def test_a_bad_taylor_step_cap_is_refused(bad):
    with pytest.raises(ValueError, match="integrator_step_limit"):
        gym.make("SpaceGC/Psyche-v0", integrator_step_limit=bad)
