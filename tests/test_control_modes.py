"""Integrated-policy and impulsive modes: the network in the equations of motion, weight updates."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import spacegc_envs  # noqa: F401
from spacegc_envs.dynamics import integrator_build_count
from spacegc_envs.gcnet import GCNet

INTERPLANETARY = ["SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0"]


# The coast rule as documented in spacegc_envs.control (eps = 0.05), written out here.
COAST_EPS = 0.05


def documented_coast_rule(d):
    """(fraction of the commanded throttle, thrust direction vector) of a direction part d."""
    q = float(np.dot(d, d))
    return q**2 / (q**2 + COAST_EPS**4), np.asarray(d) / (q**2 + COAST_EPS**4) ** 0.25


def deterministic_episode(env, n_steps=10_000):
    """States after each step when the action is the network's own mean (no exploration)."""
    env.reset(seed=0)
    states = [env.unwrapped._state.copy()]
    times = [0.0]
    for _ in range(n_steps):
        action = env.unwrapped.network_action()
        *_, terminated, truncated, info = env.step(action)
        states.append(env.unwrapped._state.copy())
        times.append(env.unwrapped._integrator.time)
        if terminated or truncated:
            break
    return np.array(times), np.array(states), info


def numpy_closed_loop_rhs(env):
    """The same closed loop, written independently: numpy network, textbook vector dynamics."""
    u = env.unwrapped
    net, flat, c = u._control.network, u.network_parameters(), u.constants
    fuel = u._fuel_optimal
    w = np.array([0.0, 0.0, c.omega])

    def rhs(t, s):
        out = net.numpy_forward(s[: c.dimension], flat)
        throttle = (out[0] + 1) / 2 if fuel else 1.0
        fraction, direction = documented_coast_rule(out[1:] if fuel else out)
        r, v = s[:3], s[3:6]
        mass = s[6] if fuel else 1.0
        a = -r / np.linalg.norm(r) ** 3 - 2 * np.cross(w, v) - np.cross(w, np.cross(w, r))
        a = a + c.thrust_acceleration * throttle * fraction / mass * direction
        result = [*v, *a]
        if fuel:
            result.append(-c.mass_flow * throttle * fraction)
        return result

    return rhs


@pytest.mark.parametrize("env_id", INTERPLANETARY)
def test_integrated_mode_matches_scipy_with_a_numpy_network(env_id):
    env = gym.make(env_id, control_mode="integrated", episode_step_limit=12)
    times, states, _ = deterministic_episode(env)
    assert len(times) >= 10
    solution = solve_ivp(
        numpy_closed_loop_rhs(env),
        (0.0, times[-1]),
        states[0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        t_eval=times,
    )
    scale = np.abs(states).max(axis=0)
    np.testing.assert_allclose(solution.y.T / scale, states / scale, rtol=0, atol=1e-8)
    # The network steers: the run differs from a coast by far more than the tolerance.
    assert np.abs(states[-1] - states[0]).max() > 1e-3 * scale.max()


def test_zoh_with_the_network_mean_converges_to_integrated_mode():
    horizon_s = 240 * 86400.0
    integrated = gym.make(
        "SpaceGC/EarthMars-v0", control_mode="integrated", time_of_flight_limit_s=horizon_s
    )
    _, reference, _ = deterministic_episode(integrated)
    flat = integrated.unwrapped.network_parameters()
    errors = []
    for interval_days in (16.0, 8.0, 4.0, 2.0, 1.0):
        env = gym.make(
            "SpaceGC/EarthMars-v0",
            time_of_flight_limit_s=horizon_s,
            action_interval_s=interval_days * 86400.0,
        )
        net = GCNet.for_rl(7, 4)
        env.reset(seed=0)
        while True:
            state = env.unwrapped._state.copy()
            *_, terminated, truncated, _ = env.step(net.numpy_forward(state, flat))
            if terminated or truncated:
                break
        errors.append(np.abs(env.unwrapped._state[:3] - reference[-1][:3]).max())
    # First-order convergence: halving the interval roughly halves the error.
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 1.6), (errors, ratios)
    assert errors[-1] < errors[0] / 10


def test_weight_updates_take_effect_without_recompiling_and_match_a_fresh_env():
    env = gym.make("SpaceGC/EarthMars-v0", control_mode="integrated")
    net = GCNet.for_rl(7, 4)
    new_weights = net.initial_parameters(seed=42)
    _, before, _ = deterministic_episode(env, 5)

    builds = integrator_build_count()
    env.unwrapped.set_network_parameters(new_weights)
    # The build counter, not a timing: no new integrator, hence no compilation.
    assert integrator_build_count() == builds

    _, after, _ = deterministic_episode(env, 5)
    fresh = gym.make(
        "SpaceGC/EarthMars-v0", control_mode="integrated", network_parameters=new_weights
    )
    _, expected, _ = deterministic_episode(fresh, 5)
    assert after.tobytes() == expected.tobytes()
    assert np.abs(after - before).max() > 1e-6  # the update changed the trajectory


def test_weights_from_a_torch_module():
    torch = pytest.importorskip("torch")
    net = GCNet.for_rl(6, 3)
    module = net.torch_module()
    with torch.no_grad():
        for p in module.parameters():
            p.mul_(1.1)
    env = gym.make("SpaceGC/GTOC11-v0", control_mode="integrated")
    env.unwrapped.set_network_parameters(module)
    obs, _ = env.reset(seed=0)
    with torch.no_grad():
        expected = module(torch.as_tensor(obs, dtype=torch.float64)).numpy()
    np.testing.assert_allclose(env.unwrapped.network_action(), expected, rtol=0, atol=1e-6)


def test_weight_updates_through_gymnasium_and_sb3_vector_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv

    net = GCNet.for_rl(6, 3)
    weights = net.initial_parameters(seed=7)
    vector = gym.make_vec(
        "SpaceGC/GTOC11-v0", num_envs=2, vectorization_mode="sync", control_mode="integrated"
    )
    vector.call("set_network_parameters", weights)
    for flat in vector.call("network_parameters"):
        np.testing.assert_array_equal(flat, weights)

    sb3 = DummyVecEnv([lambda: gym.make("SpaceGC/GTOC11-v0", control_mode="integrated")] * 2)
    sb3.env_method("set_network_parameters", weights)
    for flat in sb3.env_method("network_parameters"):
        np.testing.assert_array_equal(flat, weights)


@pytest.mark.parametrize(
    "bad, message", [(np.zeros(3), "2500 parameters"), (np.full(2500, np.inf), "not finite")]
)
def test_bad_network_parameters_get_a_clear_error(bad, message):
    env = gym.make("SpaceGC/EarthMars-v0", control_mode="integrated")
    with pytest.raises(ValueError, match=message):
        env.unwrapped.set_network_parameters(bad)
    with pytest.raises(ValueError, match=message):
        gym.make("SpaceGC/EarthMars-v0", control_mode="integrated", network_parameters=bad)


def test_network_options_are_refused_outside_integrated_mode():
    with pytest.raises(ValueError, match="integrated"):
        gym.make("SpaceGC/EarthMars-v0", network_parameters=np.zeros(2500))
    with pytest.raises(RuntimeError, match="integrated"):
        gym.make("SpaceGC/EarthMars-v0").unwrapped.set_network_parameters(np.zeros(2500))


def test_integrated_control_stays_in_bounds_for_extreme_actions():
    env = gym.make("SpaceGC/EarthMars-v0", control_mode="integrated", episode_step_limit=3)
    env.reset(seed=0)
    for action in ([1.0, 1.0, -1.0, 1.0], [-1.0, 0.0, 0.0, 1.0]):
        _, reward, *_ = env.step(np.array(action, dtype=np.float32))
        assert math.isfinite(reward)
    mass_fraction = env.unwrapped._state[6]
    assert 0 < mass_fraction < 1


def test_impulsive_step_applies_the_bounded_delta_v_and_the_rocket_equation():
    env = gym.make("SpaceGC/EarthMars-v0", control_mode="impulsive")
    env.reset(seed=0)
    u = env.unwrapped
    v0 = u._state[3:6].copy()
    _, reward, *_ = env.step(np.array([1.0, 0.0, 1.0, 0.0], dtype=np.float32))
    s = u.scenario
    # A unit direction runs the engine at 1 / (1 + eps^4) of the throttle (the coast rule).
    fraction, _ = documented_coast_rule([0.0, 1.0, 0.0])
    dv_m_s = fraction * s.thrust_newton * s.action_interval_s / s.mass_kg
    # The impulse is along +y at the start; the coast that follows changes v by gravity only,
    # so check the mass (rocket equation) and the reward, which is minus the delta-v.
    assert -reward == pytest.approx(dv_m_s, rel=1e-12)
    assert u._state[6] == pytest.approx(math.exp(-dv_m_s / s.exhaust_velocity_m_s), rel=1e-12)
    assert not np.array_equal(u._state[3:6], v0)


def test_subprocess_vector_env_builds_integrated_envs_and_takes_weights():
    """Each worker builds its own integrator (from heyoka's disk cache after the first compile)."""
    net = GCNet.for_rl(6, 3)
    weights = net.initial_parameters(seed=11)
    vector = gym.make_vec(
        "SpaceGC/GTOC11-v0",
        num_envs=2,
        vectorization_mode="async",
        vector_kwargs={"context": "spawn"},
        control_mode="integrated",
    )
    try:
        vector.call("set_network_parameters", weights)
        for flat in vector.call("network_parameters"):
            np.testing.assert_array_equal(flat, weights)
        obs, _ = vector.reset(seed=0)
        means = vector.call("network_action")
        obs, rewards, *_ = vector.step(np.array(means, dtype=np.float32))
        assert obs.shape == (2, 6) and np.all(np.isfinite(rewards))
        # Same seed and weights in both workers: the same step, bit for bit.
        assert obs[0].tobytes() == obs[1].tobytes()
    finally:
        vector.close()


@pytest.mark.parametrize("mode", ["integrated", "impulsive"])
@pytest.mark.parametrize("env_id", INTERPLANETARY)
def test_same_seed_same_actions_same_episode_in_every_mode(env_id, mode):
    rng = np.random.default_rng(2)
    runs = []
    for _ in range(2):
        env = gym.make(env_id, control_mode=mode)
        obs, _ = env.reset(seed=0)
        record = [obs.tobytes()]
        actions = rng.uniform(-1, 1, size=(60, *env.action_space.shape)).astype(np.float32)
        for action in actions:
            obs, reward, terminated, truncated, _ = env.step(action)
            record += [obs.tobytes(), np.float64(reward).tobytes()]
            if terminated or truncated:
                break
        runs.append(b"".join(record))
        rng = np.random.default_rng(2)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("mode", ["integrated", "impulsive", "zoh"])
def test_bad_actions_are_refused_in_every_mode_before_integrating(mode):
    env = gym.make("SpaceGC/Psyche-v0", control_mode=mode)
    env.reset(seed=0)
    state = env.unwrapped._state.copy()
    for bad in ([np.nan, 0.0, 0.0, 1.0], [0.0, 1.5, 0.0, 0.0]):
        with pytest.raises(ValueError, match=r"outside \[-1, 1\] or not finite"):
            env.step(np.array(bad))
    assert np.array_equal(env.unwrapped._state, state)  # nothing was integrated
    env.step(np.array([1.0, 0.0, 0.0, 1.0]))  # and the env is still usable


def test_a_zero_direction_is_a_coast_in_integrated_mode():
    env = gym.make("SpaceGC/EarthMars-v0", control_mode="integrated")
    env.reset(seed=0)
    observation, reward, *_ = env.step(np.array([1.0, 0.0, 0.0, 0.0]))
    # Held at zero at the step's start, the direction output moves off it only as far as the
    # network's output moves within the step: the thrust there is (abs(d) / eps)^5 of full.
    # Measured: 5e-7 of the step's full delta-v.
    s = env.unwrapped.scenario
    full_delta_v_m_s = s.thrust_newton * s.action_interval_s / s.mass_kg
    assert -1e-6 * full_delta_v_m_s < reward <= 0.0
    assert observation[6] == pytest.approx(1.0, abs=1e-8)
    coast = gym.make("SpaceGC/EarthMars-v0", control_mode="zoh")
    coast.reset(seed=0)
    expected, *_ = coast.step(np.array([1.0, 0.0, 0.0, 0.0]))
    assert np.allclose(observation, expected, rtol=1e-6)
