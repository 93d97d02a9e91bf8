"""Clock networks (``GCNet(time_input=True)``): the time of flight as the network's last input, the
same function in heyoka (integrated mode, scalar and vector env), numpy (zero-order hold, the
evaluation runner) and torch (behavioural cloning: tests/test_bc.py)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import spacegc_envs  # noqa: F401
from spacegc_envs.evaluation.policies import GCNetPolicy, network_policy
from spacegc_envs.evaluation.runner import evaluate
from spacegc_envs.gcnet import GCNet, load_gcnet, save_gcnet
from spacegc_envs.scenarios import get_scenario

EM = "SpaceGC/EarthMars-v0"
COAST_EPS = 0.05  # spacegc_envs.control's documented coast rule


def documented_coast_rule(d):
    q = float(np.dot(d, d))
    return q**2 / (q**2 + COAST_EPS**4), np.asarray(d) / (q**2 + COAST_EPS**4) ** 0.25


def deterministic_episode(env):
    """Times and states after each step flown by the network's mean."""
    env.reset(seed=0)
    states, times = [env.unwrapped._state.copy()], [0.0]
    while True:
        *_, terminated, truncated, info = env.step(env.unwrapped.network_action())
        states.append(env.unwrapped._state.copy())
        times.append(env.unwrapped._integrator.time)
        if terminated or truncated:
            return np.array(times), np.array(states), info


def clock_net() -> tuple[GCNet, np.ndarray]:
    net = GCNet(8, 4, (16, 16), "softplus", "tanh", time_input=True)
    return net, net.initial_parameters(seed=7)


def integrated_env(**kwargs):
    net, flat = clock_net()
    return gym.make(EM, control_mode="integrated", network=net, network_parameters=flat, **kwargs)


def test_inputs_append_the_clock_and_refuse_a_missing_or_stray_one():
    net, _ = clock_net()
    assert net.n_state_inputs == 7
    state = np.arange(7.0)
    np.testing.assert_array_equal(net.inputs(state, 2.5), [*range(7), 2.5])
    batch = net.inputs(np.ones((3, 7)), np.array([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(batch[:, -1], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="needs the time of flight"):
        net.inputs(state)
    with pytest.raises(ValueError, match="must be finite, got nan"):
        net.inputs(state, float("nan"))
    with pytest.raises(ValueError, match="7 components"):
        net.inputs(np.ones(8), 1.0)
    plain = GCNet(7, 4)
    with pytest.raises(ValueError, match="no clock input"):
        plain.inputs(state, 1.0)
    with pytest.raises(ValueError, match="time_input must be a bool"):
        GCNet(8, 4, time_input=1)
    with pytest.raises(ValueError, match="besides the clock"):
        GCNet(1, 4, time_input=True)


def test_file_keeps_the_clock_and_old_files_load_without_one(tmp_path):
    net, flat = clock_net()
    save_gcnet(tmp_path / "clock.npz", net, flat)
    loaded, loaded_flat, _ = load_gcnet(tmp_path / "clock.npz")
    assert loaded == net and loaded.time_input
    np.testing.assert_array_equal(loaded_flat, flat)
    # A file written before the clock existed has no "time_input" key.
    plain = GCNet(7, 4, (8,))
    architecture = {k: v for k, v in json.loads(json.dumps(plain.__dict__)).items()}
    architecture.pop("time_input")
    np.savez(
        tmp_path / "old.npz",
        format=np.array("spacegc-envs gcnet"),
        format_version=np.array(1),
        architecture_json=np.array(json.dumps(architecture)),
        parameters=plain.initial_parameters(),
        metadata_json=np.array("{}"),
    )
    assert load_gcnet(tmp_path / "old.npz")[0] == plain


def test_integrated_clock_network_matches_scipy_with_a_numpy_network():
    env = integrated_env(episode_step_limit=12)
    times, states, _ = deterministic_episode(env)
    u = env.unwrapped
    net, flat, c = u._control.network, u.network_parameters(), u.constants
    w = np.array([0.0, 0.0, c.omega])

    def rhs(t, s):
        out = net.numpy_forward(net.inputs(s[:7], t), flat)
        throttle = (out[0] + 1) / 2
        fraction, direction = documented_coast_rule(out[1:])
        r, v, mass = s[:3], s[3:6], s[6]
        a = -r / np.linalg.norm(r) ** 3 - 2 * np.cross(w, v) - np.cross(w, np.cross(w, r))
        a = a + c.thrust_acceleration * throttle * fraction / mass * direction
        return [*v, *a, -c.mass_flow * throttle * fraction]

    solution = solve_ivp(
        rhs, (0.0, times[-1]), states[0], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=times
    )
    scale = np.abs(states).max(axis=0)
    np.testing.assert_allclose(solution.y.T / scale, states / scale, rtol=0, atol=1e-8)
    # The clock is used: the same network without its time column flies elsewhere.
    blind = flat.copy()
    blind[7 : 8 * 16 : 8] = 0.0  # W_0[:, 7], row-major (16 x 8)
    u.set_network_parameters(blind)
    _, blind_states, _ = deterministic_episode(env)
    assert np.abs(blind_states[-1][:3] - states[-1][:3]).max() > 1e-3 * scale[:3].max()


def test_network_action_reads_the_clock_now_or_as_given():
    env = integrated_env()
    observation, info = env.reset(seed=0)
    for _ in range(3):
        observation, *_, info = env.step(env.unwrapped.network_action())
    u = env.unwrapped
    now = u.network_action()
    given = u.network_action(observation, info["time_of_flight_s"])
    np.testing.assert_allclose(given, now, rtol=0, atol=1e-6)  # a float32 observation
    exact = u.network_action(u._state[:7].copy(), info["time_of_flight_s"])
    np.testing.assert_allclose(exact, now, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="needs the time of flight"):
        u.network_action(observation)
    plain = gym.make(EM, control_mode="integrated").unwrapped
    plain.reset(seed=0)
    with pytest.raises(ValueError, match="no clock"):
        plain.network_action(time_of_flight_s=0.0)


def test_clock_episodes_are_deterministic_and_the_clock_restarts_at_reset():
    env = integrated_env(episode_step_limit=6)
    first = deterministic_episode(env)[1]
    second = deterministic_episode(env)[1]
    np.testing.assert_array_equal(first, second)


def test_vector_env_equals_scalar_envs_with_a_clock_network():
    net, flat = clock_net()
    kwargs = {"control_mode": "integrated", "network": net, "network_parameters": flat}
    vector = gym.make_vec(EM, num_envs=3, **kwargs)
    observations, _ = vector.reset(seed=[0, 1, 2])
    scalars = [gym.make(EM, **kwargs) for _ in range(3)]
    for env, seed in zip(scalars, (0, 1, 2), strict=True):
        env.reset(seed=seed)
    rng = np.random.default_rng(0)
    for _ in range(8):
        means = np.array(vector.call("network_action"))
        actions = np.clip(means + 0.05 * rng.standard_normal(means.shape), -1, 1)
        observations, *_ = vector.step(actions)
        for i, env in enumerate(scalars):
            observation, *_ = env.step(actions[i])
            np.testing.assert_array_equal(observation, observations[i])


def test_zero_order_hold_policy_reads_the_clock_from_info(tmp_path):
    net, flat = clock_net()
    scenario = get_scenario("earth_mars")
    act = network_policy(net, flat, scenario)
    observation = np.arange(7, dtype=np.float32)
    clock = net.numpy_forward(net.inputs(observation, 3.0), flat).astype(np.float32)
    np.testing.assert_array_equal(
        act(observation, {"time_of_flight_s": 3.0 * scenario.units.time_s}), clock
    )
    # The runner's zero-order-hold flight equals a hand-flown one with the clock from info.
    save_gcnet(tmp_path / "clock.npz", net, flat)
    result = evaluate(
        GCNetPolicy(str(tmp_path / "clock.npz")),
        EM,
        kinds=("nominal",),
        processes=1,
        progress=False,
        env_kwargs={"episode_step_limit": 5},
        action_interval_s=86400.0,
    )
    env = gym.make(EM, episode_step_limit=5, action_interval_s=86400.0)
    observation, info = env.reset(seed=result.results[0].seed)
    while True:
        observation, _, terminated, truncated, info = env.step(act(observation, info))
        if terminated or truncated:
            break
    assert result.results[0].position_error_m == info["position_error_m"]


def test_observation_clock_is_the_clock_networks_input():
    from spacegc_envs.wrappers import OrbitDeterminationError

    net, flat = clock_net()
    scenario = get_scenario("earth_mars")
    act = network_policy(net, flat, scenario)
    clocked, plain = gym.make(EM, observation_clock=True), gym.make(EM)
    assert clocked.observation_space.shape == (8,)
    observation, info = clocked.reset(seed=3)
    plain_observation, plain_info = plain.reset(seed=3)
    for _ in range(4):
        assert clocked.observation_space.contains(observation)
        np.testing.assert_array_equal(observation[:7], plain_observation)
        assert observation[7] == np.float32(info["time_of_flight_s"] / scenario.units.time_s)
        action = act(plain_observation, plain_info)
        np.testing.assert_allclose(net.numpy_forward(observation, flat), action, rtol=0, atol=1e-6)
        observation, *_, info = clocked.step(action)
        plain_observation, *_, plain_info = plain.step(action)
    assert observation[7] > 0
    # Orbit-determination errors move the observed position and velocity, never the clock.
    noisy = OrbitDeterminationError(gym.make(EM, observation_clock=True), 1e7, 5.0, None)
    seen = noisy.reset(seed=5)[0]
    assert np.abs(seen[:6] - plain.reset(seed=5)[0][:6]).max() > 0 and seen[7] == 0.0
    with pytest.raises(ValueError, match="observation_clock must be True or False"):
        gym.make(EM, observation_clock=1)


def test_observation_clock_in_the_vector_env_and_network_action():
    net, flat = clock_net()
    kwargs = {"control_mode": "integrated", "network": net, "network_parameters": flat}
    vector = gym.make_vec(EM, num_envs=2, observation_clock=True, **kwargs)
    observations, _ = vector.reset(seed=[0, 1])
    scalars = [gym.make(EM, observation_clock=True, **kwargs) for _ in range(2)]
    for env, seed in zip(scalars, (0, 1), strict=True):
        env.reset(seed=seed)
    for _ in range(5):
        actions = np.array(vector.call("network_action"))
        observations, *_, infos = vector.step(actions)
        np.testing.assert_array_equal(
            observations[:, 7],
            (infos["time_of_flight_s"] / vector.envs[0].units.time_s).astype(np.float32),
        )
        for i, env in enumerate(scalars):
            observation, *_ = env.step(actions[i])
            np.testing.assert_array_equal(observation, observations[i])
            # The clock read from the observation (float32) or from the integrator (float64).
            np.testing.assert_allclose(
                env.unwrapped.network_action(observation),
                env.unwrapped.network_action(),
                rtol=0,
                atol=1e-5,
            )
