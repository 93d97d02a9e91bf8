"""The RLlib PPO baseline: env runners fly the module's G&CNET, and the saved network is it.

Needs the ``rllib`` extra (``pip install -e ".[test,rllib]"``); skipped without it.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.gcnet import GCNet, load_gcnet

pytest.importorskip("ray.rllib")
torch = pytest.importorskip("torch")

BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "ppo_rllib.py"


def load_baseline():
    spec = importlib.util.spec_from_file_location("ppo_rllib_baseline", BASELINE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def ray_local():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_two_env_runners_fly_the_modules_network_and_save_it(ray_local, tmp_path):
    from spacegc_envs.integrations.rllib_module import envs_network_parameters

    baseline = load_baseline()
    args = baseline.parse_args(["--quick", "--out", str(tmp_path), "--seed", "3"])
    assert args.num_env_runners == 2 and args.iterations == 2
    algorithm, module, stats, batch = baseline.train(args)
    try:
        assert len(stats) == 2 and all(s["env_steps_sampled"] > 0 for s in stats)
        weights = module.gcnet_parameters()
        network = module.network
        assert network == GCNet.for_rl(network.n_inputs, network.n_outputs)
        assert weights.shape == (network.n_parameters,)
        # The module handed back is the learner's (after its last update) ...
        learned = algorithm.learner_group.foreach_learner(
            lambda learner: learner.module["default_policy"].gcnet_parameters()
        )
        np.testing.assert_array_equal(next(iter(learned)).get(), weights)
        # ... training moved its weights away from the initial ones ...
        assert not np.array_equal(weights, network.initial_parameters(3))
        # ... and every env runner's environments (and its module) carry the learner's weights.
        per_runner = algorithm.env_runner_group.foreach_env_runner(
            lambda runner: (envs_network_parameters(runner), runner.module.gcnet_parameters()),
            local_env_runner=False,
        )
        assert len(per_runner) == 2
        for envs, runner_module in per_runner:
            assert len(envs) == args.num_envs_per_env_runner
            np.testing.assert_array_equal(runner_module, weights)
            for flown in envs:
                np.testing.assert_array_equal(flown, weights)
        loads = algorithm.env_runner_group.foreach_env_runner(
            lambda runner: runner.network_load_stats(), local_env_runner=False
        )
        # at least one load per weight broadcast (one per iteration) besides the initial one
        assert all(count >= 1 + args.iterations for count, _ in loads)

        path = baseline.write_outputs(args, algorithm, module, stats, batch)
    finally:
        algorithm.stop()

    # The saved network is the module's action mean.
    saved_network, saved, metadata = load_gcnet(path)
    assert saved_network == module.network and metadata["trained_with"] == "Ray RLlib PPO"
    observations = np.random.default_rng(0).normal(size=(32, saved_network.n_inputs))
    with torch.no_grad():
        from ray.rllib.core.columns import Columns

        out = module.forward_inference({Columns.OBS: torch.as_tensor(observations)})
        mean = out[Columns.ACTION_DIST_INPUTS][:, : saved_network.n_outputs].numpy()
        reloaded = saved_network.torch_module(saved)(torch.as_tensor(observations)).numpy()
    np.testing.assert_allclose(reloaded, mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        saved_network.numpy_forward(observations, saved), mean, rtol=0, atol=1e-12
    )
    assert (tmp_path / "stats.json").is_file()


def test_n_plus_d_cuts_episodes_on_the_env_runner(ray_local, tmp_path):
    """With ``--reward n+d`` the sampled episodes end at the closest approach (N), terminated,
    with rewards summing to r_o + r_x there, times the reward scale."""
    from spacegc_envs.integrations.rllib_module import register_spacegc_env
    from spacegc_envs.wrappers.redistribution import RECORD_KEYS

    baseline = load_baseline()
    args = baseline.parse_args(
        ["--reward", "n+d", "--num-env-runners", "0", "--num-envs-per-env-runner", "2"]
    )
    register_spacegc_env()
    # Psyche is mass-optimal: rewards are scaled by 1e-3 by default
    config, _ = baseline.build_config(args, steps_per_episode=8, mass_optimal=True)
    assert config.env_config["reward_scale"] == 1e-3
    algorithm = config.build_algo()
    try:
        episodes = algorithm.env_runner.sample(num_episodes=2)
    finally:
        algorithm.stop()
    assert len(episodes) >= 2
    for episode in episodes:
        assert episode.is_terminated and not episode.is_truncated
        infos = episode.get_infos()[1:]
        assert len(infos) == len(episode)
        record = {k: np.array([info[k] for info in infos]) for k in RECORD_KEYS}
        expected = record["objective_reward"].sum() + record["terminal_reward_if_stopped"][-1]
        # N is the closest approach of the whole episode, so the last kept step is the closest
        assert record["distance_to_target_m"].argmin() == len(episode) - 1
        assert np.sum(episode.get_rewards()) == pytest.approx(1e-3 * expected, rel=1e-5)


def test_reward_scale_applies_to_sampled_episodes():
    from types import SimpleNamespace

    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    from spacegc_envs.integrations.rllib_module import scale_rewards_on_sample_end

    def episode():
        return SingleAgentEpisode(
            observations=[np.zeros(2)] * 3,
            actions=[np.zeros(1)] * 2,
            rewards=[1.0, -500.0],
            len_lookback_buffer=0,
        )

    running, finished = episode(), episode()
    finished.to_numpy()
    runner = SimpleNamespace(config=SimpleNamespace(env_config={"reward_scale": 1e-3}))
    scale_rewards_on_sample_end(env_runner=runner, samples=[running, finished])
    for sampled in (running, finished):
        np.testing.assert_allclose(sampled.get_rewards(), [1e-3, -0.5], rtol=1e-6)
