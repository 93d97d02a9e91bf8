"""The SB3 PPO baseline's actor is the G&CNET that the environments integrate."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.gcnet import GCNet

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "ppo_sb3.py"


def load_baseline(path=BASELINE):
    spec = importlib.util.spec_from_file_location(path.stem, path)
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


TORCHRL_BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "ppo_torchrl.py"


def load_torchrl_baseline():
    pytest.importorskip("torchrl")
    return load_baseline(TORCHRL_BASELINE)


def test_torchrl_actor_mean_is_the_integrated_network():
    baseline = load_torchrl_baseline()
    env, vector, _ = baseline.make_env("SpaceGC/EarthMars-v0", 2, 0, [], 0.99)
    network = GCNet.for_rl(7, 4)
    mean_network, actor, _ = baseline.make_agent(network, None, 4, env.action_spec, 0.1)
    vector.call("set_network_parameters", baseline.flat_parameters(mean_network))
    td = env.reset()
    with torch.no_grad():
        loc = actor(td)["loc"].numpy()
    # The actor's mean (float32 torch) is the network the lanes integrate (float64 heyoka).
    np.testing.assert_allclose(loc, np.array(vector.call("network_action")), atol=1e-6)
    # SB3's initialisation (the action layer's gain 0.01): the first actions are near 0.
    assert np.abs(loc).max() < 0.05
    rollout = env.rollout(5, actor, break_when_any_done=False)
    assert rollout["action"].shape == (2, 5, 4)
    assert np.isfinite(rollout["next", "reward"].numpy()).all()


def test_torchrl_training_syncs_every_batch_into_the_batched_env(tmp_path):
    baseline = load_torchrl_baseline()
    args = baseline.parse_args(
        ["--env", "SpaceGC/GTOC11-v0", "--n-envs", "2", "--quick", "--out", str(tmp_path)]
    )
    network = GCNet.for_rl(6, 3)
    mean_network, vector, synced, _, curve = baseline.train(args, network, None)
    # One sync before each of the 3 batches and one at the end; the weights changed in between,
    # and the lanes now hold the trained network.
    assert len(synced) == 4 and len(curve) == 3
    assert all(not np.array_equal(a, b) for a, b in itertools.pairwise(synced))
    final = baseline.flat_parameters(mean_network)
    for lane_weights in vector.call("network_parameters"):
        np.testing.assert_array_equal(lane_weights, final)
    assert [p["update"] for p in curve] == [1, 2, 3]
    assert curve[-1]["samples"] == 3 * (curve[0]["samples"])


def test_torchrl_lanes_integrate_the_warm_start_architecture():
    """A warm start from a SIREN BC network (the same 2,500 parameters as the paper's softplus RL
    actor, so a weight vector alone cannot tell them apart): the lanes must integrate the SIREN
    function, the one the actor evaluates."""
    from spacegc_envs import policies

    baseline = load_torchrl_baseline()
    shipped = policies.load("bc", "psyche")
    assert shipped.network.n_parameters == GCNet.for_rl(7, 4).n_parameters
    env, vector, _ = baseline.make_env("SpaceGC/Psyche-v0", 2, 0, [], 0.99, network=shipped.network)
    mean_network, actor, _ = baseline.make_agent(
        shipped.network, shipped.parameters, 4, env.action_spec, 0.1
    )
    vector.call("set_network_parameters", baseline.flat_parameters(mean_network))
    with torch.no_grad():
        loc = actor(env.reset())["loc"].numpy()
    np.testing.assert_allclose(loc, np.array(vector.call("network_action")), atol=1e-5)
    assert np.abs(loc).max() > 0.5  # the BC network's actions, not a fresh actor's near-zero ones


def test_torchrl_baseline_quick_run_with_the_clock(tmp_path):
    from spacegc_envs.gcnet import load_gcnet

    baseline = load_torchrl_baseline()
    baseline.main(["--env", "SpaceGC/EarthMars-v0", "--quick", "--clock", "--out", str(tmp_path)])
    network, _, _ = load_gcnet(tmp_path / "gcnet.npz")
    assert network.time_input and network.n_inputs == 8


class _ScriptedVectorEnv(gym.vector.VectorEnv):
    """Three lanes whose rewards and episode ends are given in advance."""

    def __init__(self, rewards, dones):
        self.num_envs = 3
        self.single_observation_space = gym.spaces.Box(-1, 1, (1,))
        self.single_action_space = gym.spaces.Box(-1, 1, (1,))
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, 3)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, 3)
        self._rewards, self._dones, self._t = rewards, dones, 0

    def step(self, actions):
        reward, done = self._rewards[self._t], self._dones[self._t]
        self._t += 1
        return np.zeros((3, 1)), reward, done, np.zeros(3, dtype=bool), {}


def test_torchrl_reward_scaling_is_sb3_vecnormalize():
    """ReturnScaledReward gives the rewards that SB3's VecNormalize(norm_obs=False) gives, on a
    stream with large terminal rewards and episode ends, clipping included."""
    from stable_baselines3.common.vec_env import VecNormalize

    baseline = load_torchrl_baseline()
    rng = np.random.default_rng(3)
    steps = 200
    dones = rng.random((steps, 3)) < 0.05
    dones[:100] = False  # a first terminal reward long after the start: it is clipped
    dones[100, 0] = True
    rewards = -0.01 * rng.random((steps, 3)) - np.where(dones, 1e4 * rng.random((steps, 3)), 0.0)
    ours = baseline.ReturnScaledReward(_ScriptedVectorEnv(rewards, dones), gamma=0.99)
    reference = VecNormalize.__new__(VecNormalize)  # only its reward statistics are used
    reference.gamma, reference.epsilon, reference.clip_reward = 0.99, 1e-8, 10.0
    reference.norm_reward, reference.returns = True, np.zeros(3)
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    reference.ret_rms = RunningMeanStd(shape=())
    clipped = 0
    for t in range(steps):
        _, scaled, *_ = ours.step(np.zeros((3, 1)))
        reference._update_reward(rewards[t])
        expected = reference.normalize_reward(rewards[t])
        reference.returns[dones[t]] = 0.0
        np.testing.assert_allclose(scaled, expected, rtol=1e-6)
        clipped += int(np.sum(np.abs(expected) == 10.0))
    assert clipped > 0  # the stream reached the clip


def test_sb3_baseline_quick_run_with_n_plus_d_on_the_batched_env(tmp_path):
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, str(BASELINE), "--quick", "--reward", "n+d", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "nominal episode" in result.stdout
    assert (tmp_path / "gcnet.npz").exists()


def test_sb3_warm_start_from_the_shipped_bc_network_flies_it_until_the_critic_warmup_ends():
    """--init bc puts the shipped BC G&CNET (SIREN layers) in as the actor, weights exact; the
    critic warm-up keeps it there, so the environments fly exactly that network."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from spacegc_envs import policies

    baseline = load_baseline()
    shipped = policies.load("bc", "psyche")
    actor = baseline.load_actor("bc", "SpaceGC/Psyche-v0", 7, 4)
    assert actor[0] == shipped.network
    env = DummyVecEnv(
        [lambda: gym.make("SpaceGC/Psyche-v0", control_mode="integrated", network=actor[0])]
    )
    model = PPO(
        baseline.GCNetActorCriticPolicy,
        env,
        n_steps=16,
        batch_size=16,
        n_epochs=2,
        device="cpu",
        policy_kwargs={"actor": actor},
    )
    np.testing.assert_allclose(model.policy.actor_parameters(), shipped.parameters, atol=1e-7)
    observations = np.random.default_rng(1).normal(1.0, 0.1, size=(8, 7)).astype(np.float32)
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(observations)).distribution.mean
    expected = shipped.network.numpy_forward(observations, shipped.parameters)
    # SB3's actor runs in float32: the SIREN's folded first layer (weights / std, times
    # omega_0 = 30) turns float32 rounding into output differences of a few 1e-4.
    np.testing.assert_allclose(mean.numpy(), expected, atol=1e-3)
    before = model.policy.actor_parameters()
    critic_before = [p.detach().clone() for p in model.policy.value_net.parameters()]
    model.learn(32, callback=baseline.CriticWarmup(updates=2))
    np.testing.assert_array_equal(model.policy.actor_parameters(), before)
    assert any(
        not torch.equal(a, b)
        for a, b in zip(critic_before, model.policy.value_net.parameters(), strict=True)
    )
    with pytest.raises(SystemExit, match="does not fit"):
        baseline.load_actor("bc", "SpaceGC/Psyche-v0", 6, 3)


def test_the_arc_grid_and_tolerance_options_reach_every_training_lane():
    from spacegc_envs.integrations.sb3_vec_env import batched_sb3_vec_env

    baseline = load_baseline()
    parser = __import__("argparse").ArgumentParser()
    baseline.add_recipe_arguments(parser)
    assert baseline.training_env_options(parser.parse_args([])) == {}
    options = baseline.training_env_options(
        parser.parse_args(["--lambert-alpha-grid", "0.5", "1", "--integrator-tolerance", "1e-10"])
    )
    assert options == {"lambert_alpha_grid": (0.5, 1.0), "integrator_tolerance": 1e-10}
    env = batched_sb3_vec_env("SpaceGC/Psyche-v0", n_envs=2, seed=0, **options)
    grids = {lane.unwrapped.scenario.lambert_alpha_grid for lane in env.vector.envs}
    assert grids == {(0.5, 1.0)}
    assert {lane.unwrapped._integrator_tolerance for lane in env.vector.envs} == {1e-10}
    with pytest.raises(ValueError, match="lambert_alpha_grid"):
        batched_sb3_vec_env("SpaceGC/Psyche-v0", n_envs=1, lambert_alpha_grid=(0.0,))
    options = baseline.training_env_options(
        parser.parse_args(["--reward-velocity-fraction", "0.9"])
    )
    env = batched_sb3_vec_env("SpaceGC/GTOC11-v0", n_envs=2, seed=0, **options)
    assert {lane.unwrapped.scenario.reward_velocity_fraction for lane in env.vector.envs} == {0.9}


def test_sb3_clock_actor_reads_the_clock_that_the_integrated_network_reads(tmp_path):
    """--clock: the observation's last component is the time of flight, the actor a clock network
    (GCNet(time_input=True)) whose mean on the observation is the network the lanes integrate."""
    import dataclasses

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from spacegc_envs.gcnet import save_gcnet

    baseline = load_baseline()
    net = dataclasses.replace(GCNet.for_rl(8, 4), time_input=True)
    save_gcnet(tmp_path / "clock.npz", net, net.initial_parameters(seed=3))
    init = f"gcnet:{tmp_path / 'clock.npz'}"
    actor = baseline.load_actor(init, "SpaceGC/EarthMars-v0", 8, 4, clock=True)
    with pytest.raises(SystemExit, match="fine-tune it with --clock"):
        baseline.load_actor(init, "SpaceGC/EarthMars-v0", 8, 4)
    with pytest.raises(SystemExit, match="leave out --clock"):
        baseline.load_actor("bc", "SpaceGC/Psyche-v0", 8, 4, clock=True)
    env = DummyVecEnv(
        [
            lambda: gym.make(
                "SpaceGC/EarthMars-v0",
                control_mode="integrated",
                network=net,
                observation_clock=True,
            )
        ]
    )
    model = PPO(
        baseline.GCNetActorCriticPolicy,
        env,
        n_steps=8,
        batch_size=8,
        device="cpu",
        policy_kwargs={"actor": actor},
    )
    callback = baseline.SyncNetworkIntoEnvs()
    callback.init_callback(model)
    callback.on_rollout_start()
    observation = env.reset()
    for _ in range(4):
        means = np.array(env.env_method("network_action"))
        with torch.no_grad():
            mean = model.policy.get_distribution(torch.as_tensor(observation)).distribution.mean
        np.testing.assert_allclose(mean.numpy(), means, atol=1e-5)
        observation, *_ = env.step(means)
    assert observation[0, 7] > 0


def test_sb3_baseline_quick_run_with_the_clock(tmp_path):
    import subprocess
    import sys

    from spacegc_envs.gcnet import load_gcnet

    command = [sys.executable, str(BASELINE), "--env", "SpaceGC/EarthMars-v0", "--quick"]
    result = subprocess.run(
        [*command, "--clock", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-2000:]
    network, _, _ = load_gcnet(tmp_path / "gcnet.npz")
    assert network.time_input and network.n_inputs == 8
