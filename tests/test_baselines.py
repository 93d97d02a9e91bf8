"""The SB3 PPO baseline's actor is the G&CNET that the environments integrate."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.gcnet import GCNet

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "ppo_sb3.py"


def load_baseline():
    spec = importlib.util.spec_from_file_location("ppo_sb3", BASELINE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sb3_actor_mean_is_the_integrated_network():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    baseline = load_baseline()
    env = DummyVecEnv([lambda: gym.make("SpaceGC/EarthMars-v0", control_mode="integrated")])
    model = PPO(baseline.GCNetActorCriticPolicy, env, n_steps=8, batch_size=8, device="cpu")
    flat = model.policy.actor_parameters()
    net = GCNet.for_rl(7, 4)
    assert flat.shape == (net.n_parameters,)

    observations = np.random.default_rng(0).normal(size=(16, 7)).astype(np.float32)
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(observations)).distribution.mean
    np.testing.assert_allclose(mean.numpy(), net.numpy_forward(observations, flat), atol=1e-6)

    # The callback puts exactly these weights into the environments' integrators.
    callback = baseline.SyncNetworkIntoEnvs()
    callback.init_callback(model)
    callback.on_rollout_start()
    np.testing.assert_array_equal(env.env_method("network_parameters")[0], flat)
