"""The batched vector env behind stable-baselines3's VecEnv API behaves as a DummyVecEnv."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from spacegc_envs.dynamics import integrator_build_count
from spacegc_envs.integrations.sb3_vec_env import batched_sb3_vec_env


@pytest.mark.parametrize(
    ("env_id", "mode", "limit_s"),
    [("SpaceGC/Psyche-v0", "zoh", 900.0), ("SpaceGC/EarthMars-v0", "integrated", 60 * 86400.0)],
)
def test_batched_sb3_vec_env_steps_as_a_dummy_vec_env(env_id, mode, limit_s):
    kwargs = {"control_mode": mode, "time_of_flight_limit_s": limit_s}
    batched = batched_sb3_vec_env(env_id, n_envs=3, seed=4, **kwargs)
    dummy = make_vec_env(env_id, n_envs=3, seed=4, env_kwargs=kwargs)
    assert np.array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(40):
        actions = rng.uniform(-1, 1, (3, *batched.action_space.shape)).astype(np.float32)
        for env in (batched, dummy):
            env.step_async(actions)
        (obs_b, rew_b, done_b, info_b), (obs_d, rew_d, done_d, info_d) = (
            batched.step_wait(),
            dummy.step_wait(),
        )
        assert np.allclose(obs_b, obs_d, rtol=1e-6, atol=1e-9)
        assert np.allclose(rew_b, rew_d, rtol=1e-9, atol=1e-12)
        assert np.array_equal(done_b, done_d)
        for b, d in zip(info_b, info_d, strict=True):
            assert b["TimeLimit.truncated"] == d["TimeLimit.truncated"]
            assert ("terminal_observation" in b) == ("terminal_observation" in d)
            if "terminal_observation" in b:
                ends += 1
                assert b["outcome"] == d["outcome"]
                assert np.allclose(b["terminal_observation"], d["terminal_observation"], rtol=1e-6)
    assert ends >= 3
    assert batched.get_attr("control_mode") == [mode] * 3
    assert batched.env_is_wrapped(object) == [False] * 3


def test_ppo_trains_on_the_batched_sb3_vec_env_with_weights_synced_without_recompiling():
    env = batched_sb3_vec_env("SpaceGC/GTOC11-v0", n_envs=4, seed=0, control_mode="integrated")
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    weights = env.get_attr("_control")[0].network.initial_parameters(seed=5)
    builds = integrator_build_count()
    env.env_method("set_network_parameters", weights)
    model.learn(total_timesteps=64)
    assert integrator_build_count() == builds
    assert all(np.array_equal(w, weights) for w in env.env_method("network_parameters"))


def test_lane_wrappers_through_the_sb3_adapter():
    from spacegc_envs.wrappers import MissedThrust, get_preset, wrap_uncertainty

    env = batched_sb3_vec_env(
        "SpaceGC/EarthMars-v0",
        n_envs=2,
        seed=0,
        lane_wrappers=[lambda e: wrap_uncertainty(e, "ZOH")],
    )
    assert env.env_is_wrapped(MissedThrust) == [True, True]
    env.reset()
    env.step_async(np.tile([1.0, 0.0, 1.0, 0.0], (2, 1)).astype(np.float32))
    _, _, _, infos = env.step_wait()
    assert all("missed_thrust" in info for info in infos)
    expected = get_preset("earth_mars", "ZOH").probability_per_step
    assert env.get_attr("probability_per_step") == [expected, expected]  # reached through wrappers


def test_the_ppo_baselines_lanes_take_the_array_path():
    """As baselines/ppo_sb3.py builds its env (integrated mode, the IC preset, N + D's recorder):
    the array path serves every lane, the IC wrapper costs nothing per step, and only the
    recorder's step_after runs per lane."""
    from spacegc_envs.wrappers import RedistributionRecorder, get_preset

    for wrappers, after in (
        ([get_preset("psyche", "IC").wrap], False),
        (
            [get_preset("psyche", "IC").wrap, RedistributionRecorder],
            True,
        ),
    ):
        env = batched_sb3_vec_env(
            "SpaceGC/Psyche-v0",
            n_envs=2,
            seed=0,
            control_mode="integrated",
            lane_wrappers=wrappers,
        )
        vector = env.vector
        assert vector._array_path and vector._before_lanes == []
        assert vector._any_after == after
        env.reset()
        env.step_async(np.zeros((2, 4), dtype=np.float32))
        _, rewards, _, infos = env.step_wait()
        assert np.isfinite(rewards).all() and all("mass_kg" in info for info in infos)
