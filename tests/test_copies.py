"""Copies of environments (``copy.deepcopy``, ``pickle``) step exactly as the original would.

The environments keep numpy views of their integrators' buffers; a copy must rebind them to its
own integrator, or it would silently never move.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs

IDS = spacegc_envs.env_ids()
MODES = ("zoh", "integrated", "impulsive")
COPIERS = {"deepcopy": copy.deepcopy, "pickle": lambda env: pickle.loads(pickle.dumps(env))}


def _actions(space, count, seed=0):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (count, *space.shape))


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("env_id", IDS)
def test_a_copy_steps_bit_for_bit_as_the_original(env_id, mode, how):
    env = gym.make(env_id, control_mode=mode)
    env.reset(seed=3)
    actions = _actions(env.action_space, 6)
    for action in actions[:3]:
        env.step(action)
    copied = COPIERS[how](env)
    start = copied.unwrapped._observation()
    for action in actions[3:]:
        original_result, copy_result = env.step(action), copied.step(action)
        np.testing.assert_array_equal(copy_result[0], original_result[0])
        assert copy_result[1:4] == original_result[1:4]
        assert copy_result[4] == original_result[4]
    # It moved (the fault was a copy frozen at the copied state with reward 0).
    assert not np.array_equal(copied.unwrapped._observation(), start)
    assert copy_result[1] != 0.0


def test_a_copy_is_independent_of_the_original():
    env = gym.make("SpaceGC/Psyche-v0", control_mode="integrated")
    env.reset(seed=0)
    copied = copy.deepcopy(env)
    before = env.unwrapped._observation()
    for action in _actions(env.action_space, 3):
        copied.step(action)
    np.testing.assert_array_equal(env.unwrapped._observation(), before)


def test_a_copied_env_keeps_its_network_weights_and_takes_new_ones():
    env = gym.make("SpaceGC/GTOC11-v0", control_mode="integrated")
    env.reset(seed=0)
    weights = env.unwrapped.network_parameters() * 0.5
    env.unwrapped.set_network_parameters(weights)
    copied = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(copied.unwrapped.network_parameters(), weights)
    copied.unwrapped.set_network_parameters(weights * 2.0)
    np.testing.assert_array_equal(env.unwrapped.network_parameters(), weights)
    np.testing.assert_array_equal(copied.unwrapped.network_parameters(), weights * 2.0)


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("env_id", IDS)
def test_a_copied_batched_vector_env_steps_bit_for_bit_as_the_original(env_id, mode, how):
    envs = gym.make_vec(env_id, num_envs=3, control_mode=mode)
    envs.reset(seed=5)
    actions = _actions(envs.action_space, 6)
    for action in actions[:3]:
        envs.step(action)
    copied = COPIERS[how](envs)
    start = copied.observations.copy()
    for action in actions[3:]:
        original_result, copy_result = envs.step(action), copied.step(action)
        for original_part, copy_part in zip(original_result[:4], copy_result[:4], strict=True):
            np.testing.assert_array_equal(copy_part, original_part)
        assert copy_result[4].keys() == original_result[4].keys()
        for key, value in original_result[4].items():
            np.testing.assert_array_equal(copy_result[4][key], value)
    assert not np.array_equal(copied.observations, start)
