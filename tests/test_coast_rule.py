"""The coast rule (spacegc_envs.control): one smooth thrust law for every control mode, and an
integrated mode that neither stalls nor fails where the direction passes through zero."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs
from spacegc_envs.control import DIRECTION_FADE_NORM, action_to_control, thrust_of_direction

DIRECTION_NORMS = [0.0, 1e-9, 1e-7, 1e-3, 0.01, 0.03, 0.05, 0.1, 0.3, 1.0, math.sqrt(3.0)]


@pytest.mark.parametrize("norm", DIRECTION_NORMS)
def test_the_coast_rule_never_gives_more_thrust_than_the_mass_flow_pays_for(norm):
    d = np.array([1.0, -2.0, 2.0]) / 3.0 * norm
    fraction, n = thrust_of_direction(*d)
    assert 0.0 <= fraction < 1.0
    # thrust / (mass flow c) = abs(n) <= 1, and abs(n)^4 = fraction.
    assert np.linalg.norm(n) <= 1.0
    assert np.linalg.norm(n) ** 4 == pytest.approx(fraction, rel=1e-12, abs=1e-300)
    if norm > 0:
        np.testing.assert_allclose(n / np.linalg.norm(n), d / norm, rtol=1e-12)


def test_the_coast_rule_is_full_thrust_away_from_zero_and_fades_out_below_eps():
    eps = DIRECTION_FADE_NORM
    # Thrust as a fraction of the commanded one: fraction * abs(n) = fraction^(5/4).
    thrust = {norm: thrust_of_direction(norm, 0.0, 0.0)[0] ** 1.25 for norm in DIRECTION_NORMS}
    assert 1.0 - thrust[1.0] == pytest.approx(1.25 * eps**4, rel=1e-3)  # 7.8e-6
    assert 1.0 - thrust[0.3] < 1e-3
    assert thrust[0.0] == 0.0
    assert thrust[1e-3] == pytest.approx((1e-3 / eps) ** 5, rel=1e-6)
    # Monotone in the norm.
    values = [thrust[norm] for norm in DIRECTION_NORMS]
    assert values == sorted(values)


def test_zero_order_hold_applies_the_rule_to_the_action():
    throttle, direction = action_to_control([0.0, 1e-3, 0.0, 0.0], fuel_optimal=True)
    fraction, n = thrust_of_direction(1e-3, 0.0, 0.0)
    assert throttle == 0.5 * fraction and direction == n


@pytest.mark.parametrize("norm", [0.0, 1e-7, 1e-3, 0.02, 0.05, 0.2, 1.0])
@pytest.mark.parametrize("env_id", ["SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0"])
def test_integrated_and_zero_order_hold_modes_agree_near_the_coast(env_id, norm):
    # A network with zero weights outputs 0 everywhere, so the integrated mode holds exactly the
    # action's control over the step, as zero-order hold does: the same rule must give the same
    # trajectory, near and away from a zero direction.
    zoh = gym.make(env_id, control_mode="zoh")
    integrated = gym.make(env_id, control_mode="integrated", integrator_tolerance=2.2e-16)
    integrated.unwrapped.set_network_parameters(
        np.zeros_like(integrated.unwrapped.network_parameters())
    )
    action = np.array([0.4, *(np.array([2.0, -1.0, 2.0]) / 3.0 * norm)])
    zoh.reset(seed=0)
    integrated.reset(seed=0)
    for _ in range(3):
        _, zoh_reward, *_ = zoh.step(action)
        _, reward, *_ = integrated.step(action)
    scale = np.abs(zoh.unwrapped._state).max()
    np.testing.assert_allclose(
        integrated.unwrapped._state / scale, zoh.unwrapped._state / scale, rtol=0, atol=1e-12
    )
    assert reward == pytest.approx(zoh_reward, rel=1e-9, abs=1e-12)


def _extreme_actions(space, rng):
    """Valid actions at the edges: +-1 components, uniform, tiny directions, zeros."""
    kinds = (
        lambda: rng.choice([-1.0, 1.0], size=space.shape),
        lambda: rng.uniform(space.low, space.high),
        lambda: np.full(space.shape, 1e-7),
        lambda: rng.choice([-1e-7, 1e-7], size=space.shape),
        lambda: np.zeros(space.shape),
        lambda: np.eye(space.shape[0])[rng.integers(space.shape[0])] * rng.choice([-1.0, 1.0]),
    )
    k = 0
    while True:
        yield kinds[k % len(kinds)]()
        k += 1


def test_the_psyche_sequence_that_hung_now_finishes():
    # Reported: step 860 (a 1e-7 action ~170 km from the body) did not return within 4 minutes.
    env = gym.make("SpaceGC/Psyche-v0", control_mode="integrated")
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    env.reset(seed=1)
    for step in range(1000):
        k = step % 3
        if k == 0:
            action = rng.choice([-1.0, 1.0], size=low.shape)
        elif k == 1:
            action = rng.uniform(low, high)
        else:
            action = np.full(low.shape, 1e-7)
        observation, reward, terminated, truncated, _ = env.step(action)
        assert np.all(np.isfinite(observation)) and math.isfinite(reward)
        if terminated or truncated:
            env.reset(seed=int(rng.integers(2**31)))


@pytest.mark.parametrize("env_id", spacegc_envs.env_ids())
def test_ten_thousand_extreme_valid_actions_in_integrated_mode(env_id):
    env = gym.make(env_id, control_mode="integrated")
    rng = np.random.default_rng(7)
    actions = _extreme_actions(env.action_space, rng)
    env.reset(seed=0)
    outcomes = set()
    for _ in range(10_000):
        observation, reward, terminated, truncated, info = env.step(next(actions))
        assert np.all(np.isfinite(observation)) and math.isfinite(reward)
        if terminated or truncated:
            assert math.isfinite(info["terminal_reward"])
            outcomes.add(info["outcome"])
            env.reset(seed=int(rng.integers(2**31)))
    assert outcomes  # episodes did end (the fuzz is not stuck in one)


def test_the_near_zero_direction_benchmark_runs(capsys, tmp_path):
    import importlib.util
    from pathlib import Path

    from spacegc_envs.gcnet import GCNet, save_gcnet

    path = Path(__file__).parents[1] / "benchmarks" / "near_zero_direction.py"
    spec = importlib.util.spec_from_file_location("near_zero_direction", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    network = GCNet.for_rl(7, 4)
    save_gcnet(tmp_path / "net.npz", network, network.initial_parameters())
    network_options = ["--network", str(tmp_path / "net.npz"), "--network-env", "SpaceGC/Psyche-v0"]
    module.main(
        ["--steps", "2", "--fuzz-steps", "40", "--envs", "SpaceGC/Psyche-v0", *network_options]
    )
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| SpaceGC/Psyche-v0"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert all(float(c) > 0 for c in cells[1:8])
    assert 1 <= int(cells[8]) < 100  # Taylor steps of the costliest step
    assert "What the coast rule changes" in out and "| outcome |" in out
