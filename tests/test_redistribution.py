"""Reward redistribution: the causal wrapper, the paper's N + D form, and its SB3/TorchRL adapters."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs  # noqa: F401
from spacegc_envs.scenarios import DAY_S, GTOC11
from spacegc_envs.wrappers import (
    CausalRewardRedistribution,
    RedistributionRecorder,
    redistribute_episode,
    redistribute_rewards,
    returns_to_go,
)
from spacegc_envs.wrappers.redistribution import (
    RECORD_KEYS,
    best_total_reward,
    closest_approach,
    episode_records,
    full_episode,
)


def test_returns_match_the_paper_schematic():
    """A hand-made episode of N + D = 5 steps, N = 3 kept (closest approach at step 3)."""
    durations = np.array([2.0, 1.0, 3.0, 4.0, 5.0])
    r_o_shares = -durations / 10.0  # time objective, t_f = 10
    r_x_if_stopped = np.array([-3.0, -2.0, -0.5, -1.0, -4.0])
    record = {
        "step_duration_s": durations,
        "objective_reward": r_o_shares,
        "terminal_reward_if_stopped": r_x_if_stopped,
        "distance_to_target_m": np.array([9.0, 5.0, 1.0, 2.0, 7.0]),
    }
    result = redistribute_episode(record, "closest_approach")
    assert result.kept_steps == 3 and result.discarded_steps == 2
    t_n, r_o, r_x = 6.0, -0.6, -0.5
    assert result.objective_reward == pytest.approx(r_o)  # r_o = -t_N / t_f
    assert result.terminal_reward == r_x
    # Redistributed reward: r_o dt_i / t_N, and r_x (in addition) at step N; 0 once discarded.
    np.testing.assert_allclose(
        result.rewards, [r_o * 2 / t_n, r_o * 1 / t_n, r_o * 3 / t_n + r_x, 0, 0]
    )
    np.testing.assert_array_equal(result.kept, [True, True, True, False, False])
    returns = returns_to_go(result.rewards[result.kept])
    # Returns: r_x + r_o from the first step, r_x + r_o (t_N - t_i) / t_N from the step at t_i.
    start_times = np.array([0.0, 2.0, 3.0])
    np.testing.assert_allclose(returns, r_x + r_o * (t_n - start_times) / t_n)
    assert returns[0] == pytest.approx(r_x + r_o)
    # ... tending to r_x at t_N: the schematic's "r_x" at step N is the final state's value.
    assert returns[-1] == pytest.approx(r_x + r_o * (t_n - 3.0) / t_n)


def test_rules():
    record = {
        "step_duration_s": np.ones(4),
        "objective_reward": np.full(4, -0.1),
        "terminal_reward_if_stopped": np.array([-5.0, -1.0, -0.05, -0.01]),
        "distance_to_target_m": np.array([4.0, 1.0, 1.0, 3.0]),
    }
    assert closest_approach(record) == 2  # the first of equal minima
    assert full_episode(record) == 4
    assert best_total_reward(record) == 3  # -0.3 - 0.05 beats -0.4 - 0.01
    custom = redistribute_episode(record, rule=lambda r: 1)
    np.testing.assert_allclose(custom.rewards, [-0.1 - 5.0, 0, 0, 0])


def test_pure_function_bad_input():
    with pytest.raises(ValueError, match="kept_steps must be in"):
        redistribute_rewards([1.0, 1.0], -1.0, 0.0, kept_steps=3)
    with pytest.raises(ValueError, match="finite and >= 0"):
        redistribute_rewards([1.0, -1.0], -1.0, 0.0)
    with pytest.raises(ValueError, match="unknown truncation rule 'nearest'"):
        redistribute_episode({k: [1.0] for k in RECORD_KEYS}, rule="nearest")
    with pytest.raises(ValueError, match="lacks"):
        redistribute_episode({"step_duration_s": [1.0]})


def record_episode(interval_s, steps):
    """GTOC11 flown with one constant direction for steps x interval_s, through the recorder."""
    env = RedistributionRecorder(
        gym.make("SpaceGC/GTOC11-v0", action_interval_s=interval_s, episode_step_limit=steps)
    )
    env.reset(seed=0)
    infos, times = [], [0.0]
    while True:
        _, _, terminated, truncated, info = env.step(np.array([0.3, 1.0, 0.2], dtype=np.float32))
        infos.append(info)
        times.append(info["time_of_flight_s"])
        if terminated or truncated:
            return episode_records(infos), np.array(times)


def test_returns_do_not_depend_on_how_the_trajectory_is_cut():
    # The same physical trajectory (a constant direction held for 120 days) cut into 12 steps of
    # 10 days or 4 steps of 30 days: the returns at the shared times are the same.
    fine, fine_times = record_episode(10 * DAY_S, 12)
    coarse, coarse_times = record_episode(30 * DAY_S, 4)
    assert fine["terminal_reward_if_stopped"][-1] == pytest.approx(
        coarse["terminal_reward_if_stopped"][-1], rel=1e-9
    )
    fine_returns = returns_to_go(redistribute_episode(fine, "full_episode").rewards)
    coarse_returns = returns_to_go(redistribute_episode(coarse, "full_episode").rewards)
    np.testing.assert_allclose(fine_returns[::3], coarse_returns, rtol=1e-9)
    np.testing.assert_allclose(fine_times[:-1][::3], coarse_times[:-1])
    # A plain discounted sparse return would not be: gamma^(steps - 1) differs.
    gamma = 0.99
    sparse_fine = np.zeros(12)
    sparse_fine[-1] = 1.0
    sparse_coarse = np.zeros(4)
    sparse_coarse[-1] = 1.0
    assert returns_to_go(sparse_fine, gamma)[0] != pytest.approx(
        returns_to_go(sparse_coarse, gamma)[0]
    )


def test_recorder_matches_the_environment_rewards():
    record, times = record_episode(30 * DAY_S, 6)
    np.testing.assert_allclose(record["step_duration_s"], np.diff(times))
    np.testing.assert_allclose(
        record["objective_reward"], -np.diff(times) / GTOC11.objective_time_scale_s
    )
    assert np.all(record["distance_to_target_m"] > 0)


def test_recorder_terminal_reward_on_mass_objective():
    env = RedistributionRecorder(gym.make("SpaceGC/EarthMars-v0", episode_step_limit=4))
    env.reset(seed=0)
    total = 0.0
    for _ in range(4):
        _, reward, _terminated, truncated, info = env.step(
            np.array([1.0, 1.0, 0.0, 0.0], dtype=np.float32)
        )
        total += reward
        assert (
            np.isfinite(info["terminal_reward_if_stopped"])
            and info["terminal_reward_if_stopped"] < 0
        )
    assert truncated
    assert info["objective_reward"] + info["terminal_reward_if_stopped"] == pytest.approx(reward)


@pytest.mark.parametrize("scale", [None, 4 * 365.25 * DAY_S])
def test_causal_wrapper_time_objective(scale):
    env = CausalRewardRedistribution(
        gym.make("SpaceGC/GTOC11-v0", episode_step_limit=5), time_scale_s=scale
    )
    env.reset(seed=0)
    rewards = []
    for _ in range(5):
        _, reward, _terminated, _truncated, info = env.step(
            np.array([0.0, 1.0, 0.0], dtype=np.float32)
        )
        rewards.append(reward)
    t_f = scale or GTOC11.objective_time_scale_s
    np.testing.assert_allclose(rewards[:-1], -30 * DAY_S / t_f)
    # The episode sum is r_o + r_x with the chosen normaliser.
    assert sum(rewards) == pytest.approx(-info["time_of_flight_s"] / t_f + info["terminal_reward"])


def test_causal_wrapper_mass_objective_and_bad_normalisers():
    env = CausalRewardRedistribution(
        gym.make("SpaceGC/EarthMars-v0", episode_step_limit=3), delta_v_scale_m_s=1000.0
    )
    raw = gym.make("SpaceGC/EarthMars-v0", episode_step_limit=3)
    env.reset(seed=0)
    raw.reset(seed=0)
    for _ in range(3):
        action = np.array([0.5, 1.0, 0.0, 0.0], dtype=np.float32)
        assert env.step(action)[1] == pytest.approx(raw.step(action)[1] / 1000.0)
    with pytest.raises(ValueError, match=r"time_scale_s=10.0 given for the mass objective"):
        CausalRewardRedistribution(gym.make("SpaceGC/EarthMars-v0"), time_scale_s=10.0)
    with pytest.raises(ValueError, match="time_scale_s must be a positive number, got -1"):
        CausalRewardRedistribution(gym.make("SpaceGC/GTOC11-v0"), time_scale_s=-1)


def keep_four(record):
    """A truncation rule keeping 4 steps (closest approach is often the last step here)."""
    return 4


class InfoLog(gym.Wrapper):
    """Keeps every step's info, to compare with what the learner saw."""

    def __init__(self, env):
        super().__init__(env)
        self.episodes: list[list[dict]] = [[]]

    def step(self, action):
        out = self.env.step(action)
        self.episodes[-1].append(out[4])
        if out[2] or out[3]:
            self.episodes.append([])
        return out


def test_sb3_adapter_changes_what_the_learner_sees():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from spacegc_envs.integrations.sb3_n_plus_d import sb3_n_plus_d

    log = InfoLog(
        RedistributionRecorder(
            gym.make("SpaceGC/GTOC11-v0", action_interval_s=60 * DAY_S, episode_step_limit=6)
        )
    )
    kwargs, callback = sb3_n_plus_d(keep_four)
    model = PPO(
        "MlpPolicy", log, n_steps=15, batch_size=5, n_epochs=1, seed=0, device="cpu", **kwargs
    )
    model.learn(15, callback=callback)
    buffer = model.rollout_buffer
    rewards, kept = buffer.rewards[:, 0], buffer.kept[:, 0]
    finished = [e for e in log.episodes if e and (e[-1].get("outcome") is not None)]
    assert len(finished) == 2  # 2 whole episodes of 6 steps, 3 steps of a running one
    expected_rewards, expected_kept = [], []
    for infos in finished:
        result = redistribute_episode(episode_records(infos), keep_four)
        expected_rewards += result.rewards.tolist()
        expected_kept += result.kept.tolist()
    np.testing.assert_allclose(rewards[:12], expected_rewards, rtol=1e-6)
    np.testing.assert_array_equal(kept[:12], expected_kept)
    assert not kept[12:].any()  # the running episode is held back
    raw = np.array(
        [
            i["objective_reward"] + (i["terminal_reward"] if "outcome" in i else 0.0)
            for e in finished
            for i in e
        ]
    )
    assert not np.allclose(rewards[:12], raw)
    # GAE does not bootstrap across the cut: the step after N is marked as an episode start.
    assert buffer.episode_starts[4, 0] == 1.0 and buffer.episode_starts[10, 0] == 1.0
    # Only kept steps reach the minibatches.
    served = sum(len(batch.actions) for batch in buffer.get(batch_size=4))
    assert served == int(kept.sum())


def test_sb3_adapter_says_so_when_no_episode_ended_in_the_rollout():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from spacegc_envs.integrations.sb3_n_plus_d import sb3_n_plus_d

    env = RedistributionRecorder(gym.make("SpaceGC/GTOC11-v0", episode_step_limit=50))
    kwargs, callback = sb3_n_plus_d()
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=4, n_epochs=1, device="cpu", **kwargs)
    with pytest.raises(RuntimeError, match=r"no step of this rollout is kept.*n_steps \(8\)"):
        model.learn(8, callback=callback)


def test_torchrl_adapter_changes_what_the_learner_sees():
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymWrapper

    from spacegc_envs.integrations.torchrl_n_plus_d import TorchRLNPlusD, torchrl_info_reader

    base = InfoLog(
        RedistributionRecorder(
            gym.make("SpaceGC/GTOC11-v0", action_interval_s=60 * DAY_S, episode_step_limit=5)
        )
    )
    env = GymWrapper(base)
    env.set_info_dict_reader(torchrl_info_reader())
    torch.manual_seed(0)
    batch = env.rollout(13, break_when_any_done=False)  # 2 episodes of 5, then 3 steps
    redistribute = TorchRLNPlusD(keep_four)
    out = redistribute(batch)
    finished = [e for e in base.episodes if e and "outcome" in e[-1]]
    results = [redistribute_episode(episode_records(e), keep_four) for e in finished]
    assert len(results) == 2 and out.shape[0] == 8  # 4 kept of 5, twice; the running 3 held
    expected = np.concatenate([r.rewards[r.kept] for r in results])
    np.testing.assert_allclose(out["next", "reward"].squeeze(-1).numpy(), expected, rtol=1e-6)
    raw = batch["next", "reward"].squeeze(-1).numpy()
    assert not np.allclose(
        out["next", "reward"].squeeze(-1).numpy(), np.concatenate([raw[:4], raw[5:9]])
    )
    done = out["next", "done"].squeeze(-1).numpy()
    np.testing.assert_array_equal(np.flatnonzero(done), [3, 7])
    assert out["next", "terminated"].squeeze(-1).numpy()[[3, 7]].all()
    assert not out["next", "truncated"].any()
    # Split batches: the episode spanning the split is completed in the second batch, and only its
    # steps in that batch are returned, with the rewards of the whole-batch result.
    split = TorchRLNPlusD(keep_four)
    first, second = split(batch[:7]), split(batch[7:])
    assert first.shape[0] == 4  # episode 1 kept; episode 2's steps 5, 6 held back
    assert second.shape[0] == 2  # episode 2's steps 7, 8 (its N = 4 is step 8)
    np.testing.assert_allclose(
        second["next", "reward"].squeeze(-1).numpy(), results[1].rewards[2:4], rtol=1e-6
    )


def test_core_package_does_not_import_learning_libraries():
    import subprocess
    import sys

    code = (
        "import sys, spacegc_envs.wrappers, spacegc_envs.evaluation, "
        "spacegc_envs.integrations.sb3_n_plus_d, spacegc_envs.integrations.torchrl_n_plus_d; "
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'torchrl') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
